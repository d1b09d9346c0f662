"""Synthetic scenes and fixtures for tests and benchmarks, in one place.

Everything here is ground truth made independently of the BEV code: images are ray-cast (each
pixel's ray intersected with a plane), never produced through the BEV projection or its tables.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cv2
import numpy as np
import zenoh
from numpy.typing import NDArray

from hitchview.config.vehicle import (
    SIM_VEHICLE_NAME,
    WHEEL_LOADER_NAME,
    VehicleConfig,
    load_vehicle,
    resolve_vehicle,
    shipped_vehicles_dir,
)
from hitchview.core.vocabulary import now_ns
from hitchview.geometry.camera import make_camera
from hitchview.msgs import codec

# Re-exported (the `name as name` imports): the tests' reference poses, and the simulator's plane
# scenes the benchmarks share.
from hitchview.seed import SEED_ORIENTATIONS_DEG as SEED_ORIENTATIONS_DEG
from hitchview.service.runtime import stop_on_signals
from hitchview.sim.plane_scenes import BACKGROUND_GREY as BACKGROUND_GREY
from hitchview.sim.plane_scenes import MARKER_GREY as MARKER_GREY
from hitchview.sim.plane_scenes import MarkerScene as MarkerScene
from hitchview.sim.plane_scenes import RaycastImage as RaycastImage
from hitchview.sim.plane_scenes import marker_grid as marker_grid
from hitchview.sim.plane_scenes import raycast_plane_image as raycast_plane_image
from hitchview.sim.plane_scenes import true_body_transforms as true_body_transforms
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.transport import Received, Subscriber, client_config, keys, open_session

# The shipped vehicles' files, resolved on first use (module __getattr__) as the CLI resolves them.
_SHIPPED_FILES = {"SIM_VEHICLE": SIM_VEHICLE_NAME, "WHEEL_LOADER": WHEEL_LOADER_NAME}
SIM_VEHICLE: Path
WHEEL_LOADER: Path
VEHICLES_DIR: Path


def __getattr__(name: str) -> Path:
    if name in _SHIPPED_FILES:
        return resolve_vehicle(_SHIPPED_FILES[name])
    if name == "VEHICLES_DIR":
        return shipped_vehicles_dir()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load_shipped(name: str) -> VehicleConfig:
    """'sim' (the sim tractor-trailer) or a shipped vehicle's name, e.g. 'wheel-loader'."""
    return load_vehicle(SIM_VEHICLE_NAME if name == "sim" else name)


def find_marker_centroids(
    bev_image: NDArray[np.uint8], threshold: int = (BACKGROUND_GREY + MARKER_GREY) // 2
) -> NDArray[np.float64]:
    """(M, 2) intensity-weighted centroids (column, row) of bright blobs in a BEV image."""
    grey = cv2.cvtColor(bev_image, cv2.COLOR_BGR2GRAY)
    count, labels, stats, _ = cv2.connectedComponentsWithStats((grey > threshold).astype(np.uint8))
    weights = np.clip(grey.astype(np.float64) - BACKGROUND_GREY, 0.0, None)
    centroids = []
    for k in range(1, count):
        x, y, w, h, _ = stats[k]
        pad = 2
        x0, y0 = max(x - pad, 0), max(y - pad, 0)
        x1, y1 = min(x + w + pad, grey.shape[1]), min(y + h + pad, grey.shape[0])
        wk = weights[y0:y1, x0:x1] * (cv2.dilate((labels[y0:y1, x0:x1] == k).astype(np.uint8), None) > 0)  # type: ignore[call-overload]  # cv2 takes kernel=None (3x3), its stubs do not
        total = wk.sum()
        if total <= 0:
            continue
        rr, cc = np.mgrid[y0:y1, x0:x1]
        centroids.append(((wk * cc).sum() / total, (wk * rr).sum() / total))
    return np.array(centroids).reshape(-1, 2)


def match_markers(
    expected_px: NDArray[np.float64], found_px: NDArray[np.float64], max_distance_px: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Distance (px) from each expected marker to its nearest found centroid, and whether it matched."""
    if found_px.shape[0] == 0:
        return np.full(expected_px.shape[0], math.inf), np.zeros(expected_px.shape[0], bool)
    d = np.linalg.norm(expected_px[:, None, :] - found_px[None, :, :], axis=-1).min(axis=1)
    return d, d <= max_distance_px


@dataclass(frozen=True)
class MarkerScore:
    """Per visible marker: distance (cm) to the nearest found centroid, matched or not, owner label."""

    error_cm: NDArray[np.float64]
    matched: NDArray[np.bool_]
    owner_labels: NDArray[np.uint8]


def score_markers(
    frame: Any,
    scene: MarkerScene,
    m_per_px: float,
    match_radius_m: float,
    marker_pixels: dict[str, NDArray[np.int64]] | None = None,
    min_marker_pixels: int = 0,
) -> MarkerScore:
    """Compare a rendered BevFrame's bright blobs with where the scene's markers must land.

    A marker is scored where the BEV is valid at its expected pixel and, given `marker_pixels`
    (camera id -> RaycastImage.marker_pixels), where the camera owning that pixel shows it on at
    least `min_marker_pixels` pixels (blend-zone pixels have no single owner and are skipped then).
    """
    xy1 = np.c_[scene.markers_xy, np.ones(len(scene.markers_xy))]
    expected_px = (frame.T_pix_from_bev @ xy1.T).T[:, :2]
    height, width = frame.valid.shape
    rows = np.clip(np.rint(expected_px[:, 1]).astype(int), 0, height - 1)
    cols = np.clip(np.rint(expected_px[:, 0]).astype(int), 0, width - 1)
    owner = frame.labels[rows, cols]
    visible = frame.valid[rows, cols] > 0
    if marker_pixels is not None:
        n_cams = len(frame.camera_ids)
        seen_px = np.zeros(len(owner), np.int64)
        for index, cam_id in enumerate(frame.camera_ids):
            mine = owner == index + 1
            seen_px[mine] = marker_pixels[cam_id][mine]
        visible &= (owner >= 1) & (owner <= n_cams) & (seen_px >= min_marker_pixels)
    found = find_marker_centroids(frame.image)
    distance_px, matched = match_markers(expected_px[visible], found, match_radius_m / m_per_px)
    return MarkerScore(distance_px * m_per_px * 100.0, matched, owner[visible])


# --- command-line and CAN log helpers ----------------------------------------------------------------


def run_command(argv: list[str]) -> int:
    """A `hitchview` command run as `hitchview.cli.main` runs it, but with its errors raised rather
    than printed, for tests that assert on them."""
    # Imported here: the CLI imports modules that import this one.
    from hitchview.cli import build_parser

    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


# "SIGTERM stops it within 2 s" (the services' READMEs): up to its last (STOPPING) health report,
# which comes once the service has stopped (the recorder's file finished).
SERVICE_STOP_BOUND_S = 2.0
# After that report the process closes its session and the interpreter finalises its modules: about
# 0.4 s on a quiet host, up to 3.4 s (orientation-fusion) on 2 cores under three busy loops; the exit
# is bounded by the requirement plus this.
SERVICE_EXIT_SLACK_S = 3.0


def stop_service_process(
    process: subprocess.Popen[str], timeout_s: float, signum: int = signal.SIGTERM
) -> int:
    """Signal a service process and wait for it: asserts that it exits with status 0 (its stderr's
    end as the message) within SERVICE_STOP_BOUND_S + SERVICE_EXIT_SLACK_S; the signal's time (ns,
    now_ns), for the test's check of the STOPPING report's stamp against SERVICE_STOP_BOUND_S."""
    signalled_at, signalled_ns = time.monotonic(), now_ns()
    process.send_signal(signum)
    returncode = process.wait(timeout=timeout_s)
    exit_s = time.monotonic() - signalled_at
    _, stderr = process.communicate(timeout=timeout_s)
    assert returncode == 0, stderr[-2000:]
    assert exit_s < SERVICE_STOP_BOUND_S + SERVICE_EXIT_SLACK_S, f"exited {exit_s:.2f} s after the signal"
    return signalled_ns


def write_candump(path: Path, messages: list[can.Message], channel: str) -> None:
    """CAN frames as a `candump -L` log: `(stamp) channel ID#DATA` per line."""
    lines = [
        f"({m.timestamp:.6f}) {channel} {m.arbitration_id:08X}#{bytes(m.data).hex().upper()}\n"
        for m in messages
    ]
    path.write_text("".join(lines))


# --- ground-truth visibility -------------------------------------------------------------------------


def ground_seen_by(
    vehicle: VehicleConfig,
    camera_ids: tuple[str, ...] | list[str],
    bodies: dict[str, NDArray[np.float64]],
    edge_margin_px: float = 0.0,
) -> NDArray[np.bool_]:
    """(H, W) bool over the vehicle's BEV grid: where one of the cameras sees the ground.

    Each BEV pixel's point on each camera's own body plane (z_body = 0, straight below/above the
    pixel's bev x, y) is projected through the camera's lens model (independently of the BEV
    code): seen where it lies within the field of view (for a pinhole, in front) and at least
    `edge_margin_px` inside the image. bodies: T_bev_from_body by body, as true_body_transforms.
    """
    grid = vehicle.bev
    T_bev_from_pix = np.linalg.inv(grid.T_pix_from_bev)
    rows, cols = np.mgrid[0 : grid.height, 0 : grid.width].astype(np.float64)
    x = T_bev_from_pix[0, 0] * cols + T_bev_from_pix[0, 1] * rows + T_bev_from_pix[0, 2]
    y = T_bev_from_pix[1, 0] * cols + T_bev_from_pix[1, 1] * rows + T_bev_from_pix[1, 2]
    seen = np.zeros((grid.height, grid.width), bool)
    for camera_id in camera_ids:
        cam = vehicle.camera(camera_id)
        model = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height, cam.fov_deg)
        T_bev_from_body = bodies[cam.body]
        n, o = T_bev_from_body[:3, 2], T_bev_from_body[:3, 3]
        z = o[2] - (n[0] * (x - o[0]) + n[1] * (y - o[1])) / n[2]
        T_camera_from_bev = np.linalg.inv(T_bev_from_body @ cam.T_body_from_camera)
        points = np.stack([x, y, z], axis=-1) @ T_camera_from_bev[:3, :3].T + T_camera_from_bev[:3, 3]
        pixels, valid = model.project(points)
        m = edge_margin_px
        with np.errstate(invalid="ignore"):
            inside = (
                (pixels[..., 0] >= m)
                & (pixels[..., 0] <= cam.width - 1 - m)
                & (pixels[..., 1] >= m)
                & (pixels[..., 1] <= cam.height - 1 - m)
            )
        seen |= valid & inside
    return seen


# ---- visual estimator fixtures ------------------------------------------------------------------


def T_tractor_from_trailer_at(
    vehicle: VehicleConfig, R_tractor_from_trailer: NDArray[np.float64]
) -> NDArray[np.float64]:
    """4x4 trailer pose in the tractor for an articulation (the hitch: p = h + R (o + p_trailer))."""
    h = np.array(vehicle.hitch.position_in_tractor_m)
    o = np.array(vehicle.hitch.trailer_origin_in_hitch_m)
    T = np.eye(4)
    T[:3, :3] = R_tractor_from_trailer
    T[:3, 3] = h + R_tractor_from_trailer @ o
    return T


def projected_pair_points(
    vehicle: VehicleConfig,
    tractor_camera: str,
    trailer_camera: str,
    R_tractor_from_trailer: NDArray[np.float64],
    points_in_tractor: NDArray[np.float64],
    image_factor: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact pixels (N', 2) of tractor-frame points (N, 3) in both cameras (kept: seen by both).

    Independent of the estimator: the points go through each camera's lens model directly.
    """
    T_trailer = T_tractor_from_trailer_at(vehicle, R_tractor_from_trailer)
    pixels, seen = [], np.ones(len(points_in_tractor), bool)
    for cam_id, T_tractor_from_body in ((tractor_camera, np.eye(4)), (trailer_camera, T_trailer)):
        cam = vehicle.camera(cam_id)
        model = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height, cam.fov_deg)
        if image_factor != 1.0:
            model = model.scaled(image_factor)
        T_camera_from_tractor = np.linalg.inv(T_tractor_from_body @ cam.T_body_from_camera)
        points = points_in_tractor @ T_camera_from_tractor[:3, :3].T + T_camera_from_tractor[:3, 3]
        px, valid = model.project(points, inside_image_only=True)
        pixels.append(px)
        seen &= valid
    return pixels[0][seen], pixels[1][seen]


# The frame grid of write_camera_folders (only the stills' spacing in the drive; agents set their own pace).
CAMERA_FOLDER_FPS = 10.0


def write_camera_folders(vehicle: VehicleConfig, folder: Path, world: str, frames: int = 1) -> Path:
    """The simulator's first `frames` frames of the vehicle standing still at the world's start
    (seed 0), one image folder per camera (`<folder>/<cam_id>/000000.jpg`, ...), as camera agents
    with a folder source read them; returns `folder`."""
    if frames < 1:
        raise ValueError(f"frames: expected at least 1, got {frames}")
    fps = CAMERA_FOLDER_FPS
    scenario = Scenario(ScenarioConfig(world=world, vehicle=vehicle, duration_s=(frames - 1) / fps, fps=fps))
    try:
        for frame in scenario.frames():
            for cam_id, image in frame.images.items():
                (folder / cam_id).mkdir(parents=True, exist_ok=True)
                if not cv2.imwrite(str(folder / cam_id / f"{frame.index:06d}.jpg"), image):
                    raise OSError(f"{folder / cam_id}: cannot write a JPEG there")
    finally:
        scenario.close()
    return folder


# ---- network namespaces: a stack split across two hosts on one machine -----------------------------

# The /30 between the two namespaces. It exists only inside them (the host's own network never sees
# it), so concurrent tests may all use it; their namespace and interface names carry their pid.
VETH_ADDRESSES = ("10.200.0.1", "10.200.0.2")
VETH_PREFIX_LENGTH = 30
# How often print_stack_outputs looks at its stop, s.
_STOP_POLL_S = 0.1
# How long one `ip` command may take, s.
IP_COMMAND_TIMEOUT_S = 10.0


class NetnsError(RuntimeError):
    """An `ip` command failed (its argv and stderr in the text)."""


def _ip(*args: str) -> None:
    argv = ["ip", *args]
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=IP_COMMAND_TIMEOUT_S, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NetnsError(f"{' '.join(argv)}: {exc}") from None
    if done.returncode != 0:
        raise NetnsError(f"{' '.join(argv)}: {done.stderr.strip() or f'exit status {done.returncode}'}")


def netns_unavailable() -> str | None:
    """Why this process cannot make network namespaces (not root, no `ip`), or None when it may try."""
    if os.geteuid() != 0:
        return f"needs root to create network namespaces (uid {os.geteuid()})"
    if shutil.which("ip") is None:
        return "needs iproute2's `ip` command for network namespaces"
    return None


@dataclass(frozen=True)
class VethPair:
    """Two network namespaces joined by a veth pair: side 0 and side 1, each its end and address."""

    namespaces: tuple[str, str]
    interfaces: tuple[str, str]
    addresses: tuple[str, str] = VETH_ADDRESSES

    def exec_argv(self, side: int, argv: Sequence[str]) -> tuple[str, ...]:
        """`argv` run inside side's namespace (`ip netns exec` execs it: the pid is the command's)."""
        return ("ip", "netns", "exec", self.namespaces[side], *argv)

    def set_link(self, side: int, up: bool) -> None:
        """Bring side's end of the pair up or down (down: the cable is cut; the other end loses carrier)."""
        _ip("-n", self.namespaces[side], "link", "set", self.interfaces[side], "up" if up else "down")


@contextmanager
def veth_namespaces(tag: str) -> Iterator[VethPair]:
    """Two fresh namespaces `hv-<pid>-<tag>-0/1`, loopback up in each, joined by a veth pair with
    VETH_ADDRESSES in one /30; deleted on exit, also when the body or the setup fails.

    NetnsError when they cannot be made (e.g. no CAP_SYS_ADMIN in a container): the caller skips.
    Stop the processes run inside first: a namespace lives on while a process is in it.
    """
    pid = os.getpid()
    pair = VethPair(
        namespaces=(f"hv-{pid}-{tag}-0", f"hv-{pid}-{tag}-1"),
        interfaces=(f"hv{pid}v0", f"hv{pid}v1"),  # <= 15 characters: the kernel's limit
    )
    made: list[str] = []
    try:
        for namespace in pair.namespaces:
            _ip("netns", "add", namespace)
            made.append(namespace)
        _ip("link", "add", pair.interfaces[0], "type", "veth", "peer", "name", pair.interfaces[1])
        for side, namespace in enumerate(pair.namespaces):
            _ip("link", "set", pair.interfaces[side], "netns", namespace)
            address = f"{pair.addresses[side]}/{VETH_PREFIX_LENGTH}"
            _ip("-n", namespace, "addr", "add", address, "dev", pair.interfaces[side])
            _ip("-n", namespace, "link", "set", "lo", "up")
            pair.set_link(side, up=True)
        yield pair
    finally:
        # Every step is tried, the first failure raised after. An end is still in this namespace
        # when a move failed (deleting one end deletes both).
        steps = [("link", "del", i) for i in pair.interfaces if Path("/sys/class/net", i).exists()]
        steps += [("netns", "del", namespace) for namespace in made]
        failures: list[NetnsError] = []
        for step in steps:
            try:
                _ip(*step)
            except NetnsError as exc:
                failures.append(exc)
        if failures:
            raise failures[0]


def netns_exists(name: str) -> bool:
    """Whether a named network namespace exists (`ip netns add` makes /run/netns/<name>)."""
    return Path("/run/netns", name).exists()


def print_stack_outputs(router: str, vehicle: str) -> None:
    """Print what a stack puts out, one JSON object a line, until SIGTERM or SIGINT: for a test that
    watches a stack from a process of its own (e.g. inside a network namespace it made).

    {"kind": "bev", "received_ns", "stamp_ns", "cameras", "orientation_stamp_ns"} per BEV metadata;
    {"kind": "fused", "received_ns", "stamp_ns", "status"} per fused orientation (status: ok,
    degraded, stale, initialising); {"kind": "alive", "received_ns", "service", "alive"} when a
    service's liveliness token appears or goes (the router dropped or regained its session);
    {"kind": "ready", "received_ns"} once everything is subscribed.
    """
    lock = threading.Lock()

    def emit(record: dict[str, Any]) -> None:
        with lock:
            print(json.dumps({"received_ns": now_ns(), **record}), flush=True)

    statuses = {
        value: name.removeprefix("STATUS_").lower() for name, value in codec.FusedOrientation.Status.items()
    }
    alive_prefix = keys.alive(vehicle, keys.WILDCARD).removesuffix(keys.WILDCARD)

    def on_bev(received: Received[codec.BevFrameMetadata]) -> None:
        msg = received.msg
        record = {"stamp_ns": msg.stamp_ns, "cameras": sorted(msg.cameras_used)}
        emit({"kind": "bev", **record, "orientation_stamp_ns": msg.orientation_stamp_ns})

    def on_fused(received: Received[codec.FusedOrientation]) -> None:
        emit({"kind": "fused", "stamp_ns": received.msg.stamp_ns, "status": statuses[received.msg.status]})

    def on_alive(sample: zenoh.Sample) -> None:
        service = str(sample.key_expr).removeprefix(alive_prefix)
        emit({"kind": "alive", "service": service, "alive": sample.kind == zenoh.SampleKind.PUT})

    stop = threading.Event()
    with (
        stop_on_signals(stop),
        open_session(client_config(router, connect_timeout_ms=-1)) as session,
        Subscriber(session, keys.bev_metadata(vehicle), codec.BevFrameMetadata, on_bev),
        Subscriber(session, keys.orientation_fused(vehicle), codec.FusedOrientation, on_fused),
    ):
        token_key = keys.alive(vehicle, keys.WILDCARD)
        tokens = session.liveliness().declare_subscriber(token_key, on_alive, history=True)
        emit({"kind": "ready"})
        while not stop.wait(_STOP_POLL_S):
            pass
        tokens.undeclare()


# --- what a service subscribes to ---------------------------------------------------------------------
class RecordingSession:
    """A zenoh session that notes the key expression of every subscriber declared on it (whatever
    declares it: the service context, a library class, the service's own code); everything else is
    the session's own."""

    def __init__(self, session: Any, subscribed: list[str]) -> None:
        self._session = session
        self.subscribed = subscribed

    def declare_subscriber(self, key_expr: Any, *args: Any, **kwargs: Any) -> Any:
        self.subscribed.append(str(key_expr))
        return self._session.declare_subscriber(key_expr, *args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._session, name)


# The name under which the runtime opens its sessions (`hitchview.service.runtime.connect`).
_RUNTIME_OPENER = "open_zenoh_session"


@contextmanager
def recording_subscriptions() -> Iterator[list[str]]:
    """While inside, every session the service runtime opens (`running_service`, `serve`) records the
    key expressions its service subscribes to into the yielded list, in order of declaration."""
    from hitchview.service import runtime  # here, not at the top: the runtime imports zenoh

    original = getattr(runtime, _RUNTIME_OPENER)
    subscribed: list[str] = []

    def opener(config: Any) -> Any:
        return RecordingSession(original(config), subscribed)

    setattr(runtime, _RUNTIME_OPENER, opener)
    try:
        yield subscribed
    finally:
        setattr(runtime, _RUNTIME_OPENER, original)


# --- a small disk -------------------------------------------------------------------------------------


@contextmanager
def mounted_tmpfs(mount_point: Path, size: str) -> Iterator[str | None]:
    """A tmpfs of `size` (e.g. "2m") mounted on the existing folder `mount_point`, for tests of a
    full disk; yields None, or why it could not be mounted (not root: the caller skips). Unmounted
    (lazily, should a file still be open) on leaving."""
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount_point)],
        capture_output=True,
        text=True,
        check=False,
    )
    if mounted.returncode != 0:
        yield f"cannot mount a tmpfs on {mount_point} (needs root): {mounted.stderr.strip()}"
        return
    try:
        yield None
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], capture_output=True, check=False)


# --- damaged inputs for the readers' fuzz tests --------------------------------------------------------

# The kinds of damage `fuzzed_inputs` makes, in turn.
FUZZ_KINDS = ("random bytes", "truncated", "byte flips")
# Random inputs are up to this long; a damaged file gets 1 to FUZZ_MAX_FLIPS bytes overwritten.
FUZZ_MAX_RANDOM_BYTES = 4096
FUZZ_MAX_FLIPS = 16


def fuzzed_inputs(valid: bytes, count: int, seed: int) -> Iterator[tuple[str, bytes]]:
    """`count` (kind, data) pairs for a reader to reject cleanly, the kinds of FUZZ_KINDS in turn:
    random bytes, the valid file content `valid` cut at a random point (possibly empty), and `valid`
    with random bytes overwritten (which a reader may also accept). Seeded: the same seed gives the
    same inputs."""
    rng = np.random.default_rng(seed)
    for i in range(count):
        kind = FUZZ_KINDS[i % len(FUZZ_KINDS)]
        if kind == "random bytes":
            data = rng.bytes(int(rng.integers(1, FUZZ_MAX_RANDOM_BYTES)))
        elif kind == "truncated":
            data = valid[: int(rng.integers(0, len(valid)))]
        else:
            flipped = bytearray(valid)
            for at in rng.integers(0, len(valid), int(rng.integers(1, FUZZ_MAX_FLIPS + 1))):
                flipped[at] = int(rng.integers(0, 256))
            data = bytes(flipped)
        yield kind, data


@dataclass(frozen=True)
class CliRun:
    """What one in-process `hitchview` command gave: exit status, stdout and stderr."""

    status: int
    out: str
    err: str


def run_cli(argv: list[str]) -> CliRun:
    """`hitchview.cli.main(argv)` in this process, its Python stdout and stderr captured (argparse's
    usage errors, SystemExit, included)."""
    from hitchview.cli import main  # here: the CLI imports modules that import this one

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as exc:
            status = exc.code if isinstance(exc.code, int) else 1
    return CliRun(int(status), out.getvalue(), err.getvalue())


def assert_one_line_error(run: CliRun, *names: str) -> None:
    """`run` failed with one `hitchview: error:` line on stderr naming each of `names`, no traceback."""
    assert run.status != 0, run
    assert "Traceback" not in run.err, run.err
    lines = [line for line in run.err.splitlines() if line.startswith("hitchview: error:")]
    assert len(lines) == 1, run.err
    for name in names:
        assert name in lines[0], (name, lines[0])
