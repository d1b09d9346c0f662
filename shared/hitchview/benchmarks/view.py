"""`hitchview bench view`: a long drive, replayed faster than real time, into `hitchview view --save`.

Not a test: it prints the viewer's peak memory against RSS_BOUND_MB. The bench generates the
recording as it plays it (`synthetic_messages`): what a drive of `minutes` (default 60) puts on the
keys the view subscribes to, stamped on the drive's own timeline from START_STAMP_NS: six camera
JPEGs at 15 Hz at the vehicle's camera size (one textured frame per camera, restamped), the BEV
at 15 Hz at the vehicle's BEV size, both IMUs at 100 Hz, the fused orientation at 50 Hz and the
visual estimate at 5 Hz, a figure-8 articulation (+-30 deg yaw, 40 s period) with the trailer IMU
drifting. An hour of the wheel loader's 1080p frames as MCAP would be some 60 GB; generating them
keeps the bench's disk use to the `.rrd`. The messages go out from a Zenoh peer on 127.0.0.1
`rate` times faster than real time (0: as fast as the publisher can) to `hitchview view --save`,
run as a child process as a user runs it, with its default settings. The publishers keep zenoh's
default congestion control (drop), as the stack's do: a viewer that cannot keep up loses samples
on the way (published - received) and drops queued images (its `*_dropped_queue` counters).

Figures (the last line of --json is one JSON object): peak_rss_mb (the viewer's ru_maxrss over its
whole life, from wait4), rss_mb_by_quarter (the highest RSS sampled in each quarter of the run: a
bounded process is flat), rss_bound_mb and within_bound, rrd_mb, the viewer's counters, wall_s and
the achieved replay rate.

The bound, RSS_BOUND_MB = 512 MB: the viewer's process is Python with zenoh, numpy, OpenCV, pyarrow
and the rerun SDK, about 260-280 MB resident once it logs (measured: flat at 263-268 MB over 4
minutes of the sim vehicle's 480x480 cameras); on top of that what is in flight, which the queues
bound and the drive's length does not: zenoh's receive buffers and the decoded protobufs of 1080p
frames arriving at up to 900 a second at 10x, the image queue (`queue_depth` frames of about 0.3
MB), the time-series buffers (SCALAR_BUFFER_MAX_ROWS rows each) and rerun's chunk batcher (flushed
every 200 ms or 1 MiB); and allocator slack. Nothing grows with the drive: the `.rrd` footer (a
manifest that rerun keeps in memory until the file closes, measured at about 0.2 MB per second of
wall time) is off by default. Measured on a loaded 2-core host, an hour of the wheel loader at 10x:
peak 370 MB, the quarters' highest 315-348 MB with no trend. A run above the bound has a leak.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
from google.protobuf.message import Message
from numpy.typing import NDArray

from hitchview.adapters.images import encode_jpeg
from hitchview.adapters.transforms import rotation_message
from hitchview.config.vehicle import WHEEL_LOADER_NAME, VehicleConfig, load_vehicle
from hitchview.core.vocabulary import FRAME_BEV, FRAME_TRACTOR, FRAME_TRAILER, NS_PER_S
from hitchview.geometry.rotations import matrix_from_rpy_deg, wrap_deg
from hitchview.msgs import (
    ArticulationEstimate,
    CompressedImage,
    FusedOrientation,
    ImuOrientation,
    timestamp_from_ns,
)
from hitchview.transport import Publisher, keys
from hitchview.transport.config import ZenohConfig, open_session
from hitchview.transport.testing import loopback_endpoint

__all__ = [
    "RSS_BOUND_MB",
    "DriveRates",
    "ViewBenchOptions",
    "by_quarter",
    "fused_message",
    "imu_message",
    "run_bench",
    "stop_child",
    "synthetic_messages",
    "visual_message",
]

RSS_BOUND_MB = 512.0
START_STAMP_NS = 1_767_000_000 * NS_PER_S
S_PER_MIN = 60.0
DEFAULT_MINUTES = 60.0
DEFAULT_RATE = 10.0
JPEG_QUALITY = 90
# The drive: articulation yaw +-ARTICULATION_DEG over ARTICULATION_PERIOD_S; the trailer IMU's yaw
# drifts DRIFT_DEG_PER_MIN (what the filter's bias absorbs, the seed's Fig. 4.1).
ARTICULATION_DEG = 30.0
ARTICULATION_PERIOD_S = 40.0
TRACTOR_ROLL_DEG = 3.0
TRACTOR_ROLL_PERIOD_S = 23.0
DRIFT_DEG_PER_MIN = 0.5
VISUAL_CONFIDENCE = 0.8
TRACTOR_SA = 0x80
TRAILER_SA = 0x81
# The camera frames' texture: noise this many times smaller than the frame, smoothed up.
TEXTURE_CELL_PX = 24
# The viewer's RSS is sampled this often, s; a quarter of the run needs this many samples at least.
RSS_SAMPLE_S = 0.5
QUARTERS = 4
# Waits: the child viewer's subscriptions (it imports numpy, OpenCV, zenoh and rerun first), the
# tail of its queue after the last message, and its exit after SIGTERM.
SUBSCRIBE_TIMEOUT_S = 60.0
DRAIN_S = 2.0
EXIT_TIMEOUT_S = 30.0
POLL_S = 0.05
BYTES_PER_MB = 1024 * 1024
KB_PER_MB = 1024
# `seconds` between progress lines on stderr.
PROGRESS_S = 30.0

_ALL_VALID = ImuOrientation.VALID_ROLL | ImuOrientation.VALID_PITCH | ImuOrientation.VALID_YAW


@dataclass(frozen=True)
class DriveRates:
    """Message rates of the generated drive, Hz (the key table's nominal rates)."""

    camera_hz: float = 15.0
    bev_hz: float = 15.0
    imu_hz: float = 100.0
    fused_hz: float = 50.0
    visual_hz: float = 5.0


@dataclass(frozen=True)
class ViewBenchOptions:
    minutes: float = DEFAULT_MINUTES
    rate: float = DEFAULT_RATE
    vehicle: str = WHEEL_LOADER_NAME
    json: bool = False
    keep: Path | None = None
    settings: Path | None = None


# --- the generated drive -----------------------------------------------------------------------------
def articulation_deg(t_s: float) -> float:
    return ARTICULATION_DEG * math.sin(2.0 * math.pi * t_s / ARTICULATION_PERIOD_S)


def tractor_roll_deg(t_s: float) -> float:
    return TRACTOR_ROLL_DEG * math.sin(2.0 * math.pi * t_s / TRACTOR_ROLL_PERIOD_S)


def imu_message(stamp_ns: int, body: str, rpy_deg: tuple[float, float, float]) -> ImuOrientation:
    """An IMU's world roll, pitch, yaw (deg, FLU) as the can-gateway publishes it."""
    return ImuOrientation(
        stamp_ns=stamp_ns,
        frame_id=body,
        source_address=TRACTOR_SA if body == FRAME_TRACTOR else TRAILER_SA,
        roll_deg=rpy_deg[0],
        pitch_deg=rpy_deg[1],
        yaw_deg=rpy_deg[2],
        valid_mask=_ALL_VALID,
    )


def fused_message(
    stamp_ns: int,
    R_tractor_from_trailer: NDArray[np.float64],
    R_bev_from_tractor: NDArray[np.float64],
    yaw_bias_deg: float = 0.0,
) -> FusedOrientation:
    """A FusedOrientation as the orientation-fusion publishes it (status OK, no covariance)."""
    msg = FusedOrientation(
        stamp_ns=stamp_ns,
        frame_id=FRAME_TRACTOR,
        child_frame_id=FRAME_TRAILER,
        yaw_bias_deg=yaw_bias_deg,
        status=FusedOrientation.STATUS_OK,
    )
    msg.relative.CopyFrom(rotation_message(R_tractor_from_trailer))
    msg.tractor_in_bev.CopyFrom(rotation_message(R_bev_from_tractor))
    msg.trailer_in_bev.CopyFrom(rotation_message(R_bev_from_tractor @ R_tractor_from_trailer))
    return msg


def visual_message(
    stamp_ns: int, R_tractor_from_trailer: NDArray[np.float64], confidence: float = VISUAL_CONFIDENCE
) -> ArticulationEstimate:
    """An ArticulationEstimate as the visual-estimator publishes it."""
    msg = ArticulationEstimate(
        stamp_ns=stamp_ns, frame_id=FRAME_TRACTOR, child_frame_id=FRAME_TRAILER, confidence=confidence
    )
    msg.rotation.CopyFrom(rotation_message(R_tractor_from_trailer))
    return msg


def textured_jpeg(width: int, height: int, seed: int) -> bytes:
    """A JPEG of smooth noise with a grid: entropy between a flat frame and a camera's."""
    rng = np.random.default_rng(seed)
    cells = rng.integers(0, 256, (max(1, height // TEXTURE_CELL_PX), max(1, width // TEXTURE_CELL_PX), 3))
    image: NDArray[np.uint8] = cv2.resize(
        cells.astype(np.uint8), (width, height), interpolation=cv2.INTER_CUBIC
    ).astype(np.uint8)
    image[:: TEXTURE_CELL_PX * 4, :] = 255
    image[:, :: TEXTURE_CELL_PX * 4] = 255
    return encode_jpeg(image, JPEG_QUALITY)


def _image_message(data: bytes, frame_id: str) -> CompressedImage:
    return CompressedImage(frame_id=frame_id, data=data, format="jpeg")


def synthetic_messages(
    vehicle: VehicleConfig,
    duration_s: float,
    rates: DriveRates = DriveRates(),
    start_ns: int = START_STAMP_NS,
) -> Iterator[tuple[int, str, Message]]:
    """(stamp_ns, key, message) of the drive in stamp order (see the module docstring).

    Each source sends at stamps start + round(i * period) for i = 0, 1, ... below the duration. The
    image messages are reused with a new stamp: take what you need from one before the next.
    """
    v = vehicle.name
    end_ns = start_ns + round(duration_s * NS_PER_S)
    cameras = [
        (
            keys.camera_image(v, cam.id),
            _image_message(textured_jpeg(cam.width, cam.height, i), f"{cam.id}_optical"),
        )
        for i, cam in enumerate(vehicle.cameras)
    ]
    bev = _image_message(textured_jpeg(vehicle.bev.width, vehicle.bev.height, len(cameras)), FRAME_BEV)
    sources: list[tuple[str, float]] = [
        ("imu", rates.imu_hz),
        ("fused", rates.fused_hz),
        ("visual", rates.visual_hz),
        ("camera", rates.camera_hz),
        ("bev", rates.bev_hz),
    ]
    counters = dict.fromkeys((name for name, _ in sources), 0)
    next_ns = {name: start_ns for name, _ in sources}
    periods = dict(sources)
    while True:
        name = min(next_ns, key=lambda n: next_ns[n])
        stamp_ns = next_ns[name]
        if stamp_ns >= end_ns:
            return
        counters[name] += 1
        next_ns[name] = start_ns + round(counters[name] * NS_PER_S / periods[name])
        t_s = (stamp_ns - start_ns) / NS_PER_S
        yaw_rel_deg = articulation_deg(t_s)
        R_tractor_from_trailer = matrix_from_rpy_deg(0.0, 0.0, yaw_rel_deg)
        if name == "imu":
            heading_deg = wrap_deg(3.0 * yaw_rel_deg)
            drift_deg = DRIFT_DEG_PER_MIN * t_s / S_PER_MIN
            tractor_rpy = (tractor_roll_deg(t_s), 0.0, heading_deg)
            trailer_rpy = (0.0, 0.0, wrap_deg(heading_deg + yaw_rel_deg + drift_deg))
            yield (
                stamp_ns,
                keys.imu_orientation(v, FRAME_TRACTOR),
                imu_message(stamp_ns, FRAME_TRACTOR, tractor_rpy),
            )
            yield (
                stamp_ns,
                keys.imu_orientation(v, FRAME_TRAILER),
                imu_message(stamp_ns, FRAME_TRAILER, trailer_rpy),
            )
        elif name == "fused":
            R_bev_from_tractor = matrix_from_rpy_deg(tractor_roll_deg(t_s), 0.0, 0.0)
            bias_deg = DRIFT_DEG_PER_MIN * t_s / S_PER_MIN
            yield (
                stamp_ns,
                keys.orientation_fused(v),
                fused_message(stamp_ns, R_tractor_from_trailer, R_bev_from_tractor, bias_deg),
            )
        elif name == "visual":
            yield stamp_ns, keys.articulation_visual(v), visual_message(stamp_ns, R_tractor_from_trailer)
        elif name == "camera":
            for key, msg in cameras:
                msg.timestamp.CopyFrom(timestamp_from_ns(stamp_ns))
                yield stamp_ns, key, msg
        else:
            bev.timestamp.CopyFrom(timestamp_from_ns(stamp_ns))
            yield stamp_ns, keys.bev_image(v), bev


# --- the run -----------------------------------------------------------------------------------------
def _rss_mb(pid: int) -> float | None:
    try:
        text = Path(f"/proc/{pid}/status").read_text(encoding="ascii")
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / KB_PER_MB
    return None


class _RssSampler:
    """Samples a process's RSS every RSS_SAMPLE_S on its own thread: [(seconds since start, MB)]."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.samples: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self.start_s = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="rss-sampler", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(RSS_SAMPLE_S):
            rss = _rss_mb(self.pid)
            if rss is not None:
                self.samples.append((time.monotonic() - self.start_s, rss))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def by_quarter(samples: list[tuple[float, float]], start_s: float, end_s: float) -> list[float | None]:
    """The highest sample in each quarter of [start_s, end_s) (None for a quarter without one)."""
    span = max(end_s - start_s, 1e-9)
    out: list[float | None] = [None] * QUARTERS
    for t, value in samples:
        if start_s <= t < end_s:
            q = min(QUARTERS - 1, int((t - start_s) / span * QUARTERS))
            current = out[q]
            out[q] = value if current is None else max(current, value)
    return [None if v is None else round(v, 1) for v in out]


def _viewer_argv(endpoint: str, vehicle: str, rrd: Path, settings: Path | None) -> list[str]:
    extra = [] if settings is None else ["--settings", str(settings)]
    return [
        sys.executable,
        "-m",
        "hitchview.cli",
        "view",
        "--connect",
        endpoint,
        "--vehicle",
        vehicle,
        "--save",
        str(rrd),
        *extra,
    ]


def stop_child(process: subprocess.Popen[bytes], timeout_s: float) -> tuple[int, float]:
    """SIGTERM a child (unless it has exited), reap it: (exit status, its peak RSS MB over its life).

    wait4 reports the child's ru_maxrss (KiB on Linux); SIGKILL after timeout_s. Never use the
    Popen's own wait or poll on it first: that would reap it without the usage.
    """
    signalled = False
    deadline_s = time.monotonic() + timeout_s
    while True:
        pid, status, usage = os.wait4(process.pid, os.WNOHANG)
        if pid == process.pid:
            process.returncode = os.waitstatus_to_exitcode(status)
            return process.returncode, usage.ru_maxrss / KB_PER_MB
        if not signalled:
            process.send_signal(signal.SIGTERM)
            signalled = True
        elif time.monotonic() > deadline_s:
            process.kill()
            deadline_s = math.inf
        time.sleep(POLL_S)


def _last_json_line(text: str) -> dict[str, Any]:
    for line in reversed(text.splitlines()):
        if line.startswith("{"):
            try:
                loaded = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(loaded, dict):
                return loaded
    return {}


def run_bench(options: ViewBenchOptions, log: IO[str] = sys.stderr) -> dict[str, Any]:
    """Play the drive into a `hitchview view --save` child; its figures (see the module docstring)."""
    vehicle = load_vehicle(options.vehicle)
    duration_s = options.minutes * S_PER_MIN
    endpoint = loopback_endpoint()
    with tempfile.TemporaryDirectory(prefix="hitchview-bench-view-") as tmp:
        rrd = options.keep if options.keep is not None else Path(tmp) / "view.rrd"
        out_path, err_path = Path(tmp) / "viewer.out", Path(tmp) / "viewer.err"
        config = ZenohConfig(mode="peer", listen=[endpoint], connect=[])
        with open_session(config) as session, out_path.open("wb") as out, err_path.open("wb") as err:
            messages = synthetic_messages(vehicle, duration_s)
            publishers: dict[str, Publisher[Any]] = {}
            process = subprocess.Popen(
                _viewer_argv(endpoint, options.vehicle, rrd, options.settings), stdout=out, stderr=err
            )
            sampler = _RssSampler(process.pid)
            try:
                first = Publisher(session, keys.orientation_fused(vehicle.name), FusedOrientation)
                if not first.wait_for_subscribers(SUBSCRIBE_TIMEOUT_S):
                    raise RuntimeError(f"hitchview view did not subscribe within {SUBSCRIBE_TIMEOUT_S:g} s")
                publishers[first.key] = first
                published = 0
                published_bytes = 0
                wall_start_s = time.monotonic()
                play_start_s = wall_start_s - sampler.start_s
                next_progress_s = wall_start_s + PROGRESS_S
                for stamp_ns, key, msg in messages:
                    if options.rate > 0.0:
                        due_s = wall_start_s + (stamp_ns - START_STAMP_NS) / NS_PER_S / options.rate
                        delay_s = due_s - time.monotonic()
                        if delay_s > 0.0:
                            time.sleep(delay_s)
                    publisher = publishers.get(key)
                    if publisher is None:
                        publisher = publishers[key] = Publisher(session, key, type(msg))
                    payload = msg.SerializeToString()
                    publisher.put_encoded(payload)
                    published += 1
                    published_bytes += len(payload)
                    if time.monotonic() >= next_progress_s:
                        next_progress_s += PROGRESS_S
                        drive_min = (stamp_ns - START_STAMP_NS) / NS_PER_S / S_PER_MIN
                        rss = _rss_mb(process.pid)
                        rss_text = "?" if rss is None else f"{rss:.0f}"
                        progress = f"{drive_min:.1f} of {options.minutes:g} min, viewer RSS {rss_text} MB"
                        print(f"bench view: {progress}", file=log, flush=True)
                play_end_s = time.monotonic() - sampler.start_s
                wall_s = time.monotonic() - wall_start_s
                time.sleep(DRAIN_S)
            finally:
                status, peak_rss_mb = stop_child(process, EXIT_TIMEOUT_S)
                sampler.stop()
                for publisher in publishers.values():
                    publisher.close()
        counters = _last_json_line(out_path.read_text(encoding="utf-8", errors="replace"))
        if status != 0:
            tail = err_path.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-5:]
            raise RuntimeError(f"hitchview view exited with {status}: {' | '.join(tail)}")
        figures: dict[str, Any] = {
            "vehicle": vehicle.name,
            "minutes": options.minutes,
            "rate": options.rate,
            "achieved_rate": round(duration_s / wall_s, 2) if wall_s > 0 else None,
            "wall_s": round(wall_s, 1),
            "published": published,
            "published_mb": round(published_bytes / BYTES_PER_MB, 1),
            "peak_rss_mb": round(peak_rss_mb, 1),
            "rss_mb_by_quarter": by_quarter(sampler.samples, play_start_s, play_end_s),
            "rss_bound_mb": RSS_BOUND_MB,
            "within_bound": peak_rss_mb <= RSS_BOUND_MB,
            "rrd_mb": round(rrd.stat().st_size / BYTES_PER_MB, 1) if rrd.exists() else None,
            "viewer": counters,
        }
    for name, value in figures.items():
        print(f"  {name}: {value}", file=log)
    if options.json:
        print(json.dumps(figures))
    return figures
