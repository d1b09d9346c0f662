"""`hitchview bench e2e`: the whole stack on this machine, fed six 1080p JPEG streams in real time.

The wheel loader's six 1920x1080 cameras, JPEG quality 90, at `fps` (15): a short clip of a drive
(`clip_s`, rendered once by the simulator and cached on disk under `cache_dir`, keyed by the
scenario's parameters) is looped for `seconds` through the launcher's stack in external-sensors mode
(can-gateway, visual-estimator at its settings' 5 Hz, orientation-fusion, bev-renderer, the recorder
recording every key into a temporary file, deleted after). The bench itself plays the sensors
(`SensorPlayer`): every camera frame and the IMUs' CAN batches at their real timing, restamped to the
wall clock (a frame's stamp is the time it is due, and it goes out then), calibrations and tf at 1 Hz.

Figures, over the measurement window (after the first BEV and a warm-up):
- bev_fps, latency_ms_p50/p99: from the launcher's monitor; the latency is a camera frame's capture
  stamp (the oldest frame a BEV used) to the BEV metadata's arrival at the bench's subscriber on
  the same host (the capture-to-publish latency plus one hop through the router);
- dropped_frames: camera frames sent (every camera) whose stamp no BEV's `camera_stamps_ns` holds;
- recorder_frames_missing: camera frames sent in the window that the recording lacks (no image
  message of that camera with that capture stamp): whether the recorder keeps up under this load;
- cpu_percent: the stack's processes (the router and every service, the supervisor's children)
  utime + stime over the window / wall time * 100 (200 is both cores); the bench's own process (the
  player and the monitor) is left out and reported apart as bench_process_cpu_percent;
- rss_mb: the stack's processes' VmRSS summed at the end of the window;
- renderer_ms_per_bev: the bev-renderer's CPU per BEV (ms; its utime + stime over the window / the
  BEVs in it) and, from its health counters, the wall time per render of its stages (decode,
  render, publish); cores_at_target_estimate: the cores the stack would need at TARGET_BEV_FPS,
  the renderer's CPU per BEV times that rate plus the other services' CPU as measured (what they do
  does not follow the BEV rate). An estimate: it leaves out the contention more load would add;
- host_steal_percent: the share of the machine's CPU time the hypervisor took over the window
  (/proc/stat's steal; None off Linux): a host that loses a quarter of it runs everything slower;
- shm: whether the images travelled through zenoh's shared memory: the bev-renderer's process maps
  a shared-memory segment (/dev/shm/*.zenoh) of the bench's own process, the images' publisher (a
  subscriber maps a publisher's segment only to read buffers it received in it).
  shm_config_enabled: whether the sessions' configuration enables it (hitchview.transport.config
  sets nothing about it: zenoh's default, on for payloads of a few kB and more).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
import zenoh
from mcap.reader import make_reader

from hitchview.adapters.calibration import camera_calibration, camera_frame_id
from hitchview.adapters.images import compressed_image, encode_jpeg
from hitchview.adapters.transforms import camera_transforms
from hitchview.benchmarks.host import cpu_times, steal_share
from hitchview.can.j1939 import frame_stamp_ns
from hitchview.config.vehicle import WHEEL_LOADER_NAME, VehicleConfig, load_vehicle
from hitchview.core.vocabulary import (
    CAN_BATCH_PERIOD_NS,
    DEFAULT_CAN_BUS,
    MS_PER_S,
    NS_PER_MS,
    NS_PER_S,
    now_ns,
)
from hitchview.msgs import (
    CameraCalibration,
    CanFrameBatch,
    CompressedImage,
    FrameTransforms,
    ns_from_timestamp,
)
from hitchview.sim.recording import CALIBRATION_PERIOD_NS, can_batches
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.stack.launcher import Launcher, LaunchOptions
from hitchview.stack.monitor import BEV_RENDERER, BevRecord, renderer_stage_ms
from hitchview.transport import Publisher, keys
from hitchview.transport.config import client_config, open_session
from hitchview.transport.testing import loopback_endpoint

__all__ = [
    "Clip",
    "E2eBenchOptions",
    "SensorPlayer",
    "clip_key",
    "count_dropped",
    "load_or_render_clip",
    "run_bench",
]

DEFAULT_SECONDS = 60.0
DEFAULT_FPS = 15.0
DEFAULT_CLIP_S = 3.0
JPEG_QUALITY = 90
# Bump when the cached clip's layout or content changes: old caches are then simply not found.
CLIP_FORMAT_VERSION = 1
CLIP_META = "clip.json"
CAN_FILE = "can.json"
# The stack imports numpy, OpenCV and Zenoh in every process and builds its tables: the first BEV
# can take a minute on 2 loaded cores.
FIRST_BEV_TIMEOUT_S = 180.0
# After the first BEV, the estimators and the renderer's caches settle before the window opens.
WARMUP_S = 3.0
# After the window the player stops; BEVs of its last frames still arrive during this.
DRAIN_S = 1.5
# The player's camera thread looks at its stop at least this often, s.
POLL_S = 0.05
JOIN_TIMEOUT_S = 2.0
KB_PER_MB = 1024
PERCENTILES = (50.0, 99.0)
# Targets of issue 14, reported beside the figures.
TARGET_BEV_FPS = 15.0
TARGET_LATENCY_MS_P99 = 150.0
TARGET_DROPPED_FRACTION = 0.01
# Where zenoh's POSIX shared-memory provider keeps its segments, and their names' ending.
SHM_FOLDER = "/dev/shm/"
ZENOH_SHM_SUFFIX = ".zenoh"


@dataclass(frozen=True)
class E2eBenchOptions:
    """What `bench e2e` runs: how long, the cameras' rate, the clip, where the clip is cached."""

    seconds: float = DEFAULT_SECONDS
    fps: float = DEFAULT_FPS
    clip_s: float = DEFAULT_CLIP_S
    vehicle: str = WHEEL_LOADER_NAME
    world: str = "parking"
    manoeuvre: str = "figure8"
    seed: int = 0
    jpeg_quality: int = JPEG_QUALITY
    # None: $XDG_CACHE_HOME/hitchview/bench-e2e (default ~/.cache/hitchview/bench-e2e).
    cache_dir: Path | None = None
    # The stack's logs; its router listens on a free loopback port (never a running stack's).
    out: Path = Path("out/bench-e2e")
    json: bool = False

    def __post_init__(self) -> None:
        if self.seconds <= 0.0 or self.fps <= 0.0 or self.clip_s <= 0.0:
            raise ValueError("seconds, fps and clip_s: expected > 0")
        if round(self.clip_s * self.fps) < 1:
            raise ValueError(f"clip_s {self.clip_s} at {self.fps} fps: expected at least one frame")


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hitchview" / "bench-e2e"


def clip_parameters(options: E2eBenchOptions) -> dict[str, Any]:
    """Everything the clip's bytes depend on (the cache key's input)."""
    return {
        "version": CLIP_FORMAT_VERSION,
        "vehicle": options.vehicle,
        "world": options.world,
        "manoeuvre": options.manoeuvre,
        "seed": options.seed,
        "fps": options.fps,
        "clip_s": options.clip_s,
        "jpeg_quality": options.jpeg_quality,
    }


def clip_key(options: E2eBenchOptions) -> str:
    """The cache folder's name: a digest of `clip_parameters` (same parameters, same clip)."""
    text = json.dumps(clip_parameters(options), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class CanRecord:
    """One IMU CAN frame of the clip: its time since the clip's start and its content."""

    offset_ns: int
    arbitration_id: int
    data: bytes


@dataclass(frozen=True)
class Clip:
    """JPEG frames (one dict camera -> bytes per frame) at `fps`, and the IMUs' CAN frames, looped."""

    fps: float
    frames: list[dict[str, bytes]]
    can: list[CanRecord]

    @property
    def frame_ns(self) -> float:
        return NS_PER_S / self.fps

    @property
    def period_ns(self) -> int:
        """One loop: the frames' length (the next loop's first frame follows the last one's period)."""
        return round(len(self.frames) * self.frame_ns)


def render_clip(options: E2eBenchOptions, vehicle: VehicleConfig) -> Clip:
    n_frames = round(options.clip_s * options.fps)
    scenario = Scenario(
        ScenarioConfig(
            world=options.world,
            vehicle=vehicle,
            manoeuvre=options.manoeuvre,
            duration_s=options.clip_s,
            fps=options.fps,
            seed=options.seed,
        )
    )
    try:
        frames = []
        for index in range(n_frames):
            # Only the cameras: the truth BEV of Scenario.frame is not needed.
            images = scenario.raycaster.render(scenario.pose_at_ns(scenario.stamp_ns(index)))
            frames.append({cam: encode_jpeg(image, options.jpeg_quality) for cam, image in images.items()})
            print(f"bench e2e: rendered frame {index + 1}/{n_frames}", file=sys.stderr)
        start_ns = scenario.config.start_stamp_ns
        period_ns = round(n_frames * NS_PER_S / options.fps)
        records = [
            CanRecord(frame_stamp_ns(f) - start_ns, f.arbitration_id, bytes(f.data))
            for f in scenario.can_frames()
            if 0 <= frame_stamp_ns(f) - start_ns < period_ns
        ]
    finally:
        scenario.close()
    return Clip(options.fps, frames, records)


def save_clip(clip: Clip, folder: Path, parameters: Mapping[str, Any]) -> None:
    """Written into a temporary sibling and renamed, so a cache folder is always whole."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    partial = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=folder.parent))
    cams = list(clip.frames[0])
    for index, frame in enumerate(clip.frames):
        for cam, data in frame.items():
            (partial / f"{index:04d}-{cam}.jpg").write_bytes(data)
    can_rows = [[r.offset_ns, r.arbitration_id, r.data.hex()] for r in clip.can]
    (partial / CAN_FILE).write_text(json.dumps(can_rows), encoding="utf-8")
    meta = {"parameters": dict(parameters), "frames": len(clip.frames), "cameras": cams, "fps": clip.fps}
    (partial / CLIP_META).write_text(json.dumps(meta, indent=2), encoding="utf-8")
    try:
        partial.rename(folder)
    except OSError:  # another bench cached it meanwhile
        shutil.rmtree(partial, ignore_errors=True)


def load_clip(folder: Path) -> Clip | None:
    """The cached clip, or None when the folder is missing or incomplete."""
    try:
        meta = json.loads((folder / CLIP_META).read_text(encoding="utf-8"))
        frames = [
            {cam: (folder / f"{index:04d}-{cam}.jpg").read_bytes() for cam in meta["cameras"]}
            for index in range(meta["frames"])
        ]
        rows = json.loads((folder / CAN_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError, KeyError):
        return None
    return Clip(float(meta["fps"]), frames, [CanRecord(r[0], r[1], bytes.fromhex(r[2])) for r in rows])


def load_or_render_clip(options: E2eBenchOptions, vehicle: VehicleConfig) -> tuple[Clip, Path, bool]:
    """(clip, its cache folder, whether it came from the cache)."""
    folder = (options.cache_dir or default_cache_dir()) / clip_key(options)
    clip = load_clip(folder)
    if clip is not None:
        return clip, folder, True
    clip = render_clip(options, vehicle)
    save_clip(clip, folder, clip_parameters(options))
    return clip, folder, False


def count_dropped(sent_stamps_ns: Mapping[str, Iterable[int]], records: Iterable[BevRecord]) -> int:
    """Frames sent (every camera's stamps) that no BEV used: not in any record's camera_stamps_ns."""
    used: dict[str, set[int]] = {}
    for record in records:
        for cam, stamp_ns in record.camera_stamps_ns.items():
            used.setdefault(cam, set()).add(stamp_ns)
    return _count_missing(sent_stamps_ns, used)


def count_unrecorded(sent_stamps_ns: Mapping[str, Iterable[int]], recording: Path, vehicle_name: str) -> int:
    """Frames sent (every camera's stamps) that the MCAP recording lacks: no message on the camera's
    image key with that capture stamp."""
    cam_of_topic = {keys.camera_image(vehicle_name, cam): cam for cam in sent_stamps_ns}
    recorded: dict[str, set[int]] = {}
    with recording.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(
            topics=list(cam_of_topic), log_time_order=False
        ):
            stamp_ns = ns_from_timestamp(CompressedImage.FromString(message.data).timestamp)
            recorded.setdefault(cam_of_topic[channel.topic], set()).add(stamp_ns)
    return _count_missing(sent_stamps_ns, recorded)


def _count_missing(sent_stamps_ns: Mapping[str, Iterable[int]], found_ns: Mapping[str, set[int]]) -> int:
    return sum(
        1
        for cam, stamps in sent_stamps_ns.items()
        for stamp_ns in stamps
        if stamp_ns not in found_ns.get(cam, ())
    )


@dataclass
class PlayerCounters:
    frames_sent: int = 0  # frame sets (all cameras)
    frames_skipped: int = 0  # due while the player was behind: never sent
    can_batches: int = 0
    calibrations: int = 0
    publish_errors: int = 0
    sent_stamps_ns: list[int] = field(default_factory=list)


class SensorPlayer:
    """Publishes a looped Clip as the vehicle's cameras and IMUs would, stamped with the wall clock.

    Camera frame k (of the unrolled loop) is due at start + k / fps and carries that stamp on every
    camera; when the player is behind it skips to the newest due frame (counted, never sent). The
    clock thread publishes the CAN frames in CAN_BATCH_PERIOD_NS batches once their stamps have
    passed, and the calibrations and tf at 1 Hz.
    """

    def __init__(
        self, session: zenoh.Session, vehicle: VehicleConfig, clip: Clip, bus: str = DEFAULT_CAN_BUS
    ):
        self.vehicle = vehicle
        self.clip = clip
        self.bus = bus
        self.counters = PlayerCounters()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        name = vehicle.name
        self._cameras = {camera.id: camera for camera in vehicle.cameras}
        self._images = {
            cam: Publisher(session, keys.camera_image(name, cam), CompressedImage) for cam in self._cameras
        }
        self._calibrations = {
            cam: Publisher(session, keys.camera_calibration(name, cam), CameraCalibration)
            for cam in self._cameras
        }
        self._mounts = Publisher(session, keys.tf(name), FrameTransforms)
        self._can = Publisher(session, keys.can_frames(name, bus), CanFrameBatch)
        self._start_ns = 0
        self._start_monotonic_ns = 0

    def start(self) -> None:
        self._start_ns, self._start_monotonic_ns = now_ns(), time.monotonic_ns()
        for target, name in ((self._camera_loop, "player-cameras"), (self._clock_loop, "player-clock")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(JOIN_TIMEOUT_S)

    def sent_stamps_ns(self, since_ns: int = 0, until_ns: int | None = None) -> dict[str, list[int]]:
        """Each camera's sent stamps within [since_ns, until_ns)."""
        with self._lock:
            stamps = [
                s
                for s in self.counters.sent_stamps_ns
                if s >= since_ns and (until_ns is None or s < until_ns)
            ]
        return {cam: list(stamps) for cam in self._cameras}

    def _elapsed_ns(self) -> int:
        return time.monotonic_ns() - self._start_monotonic_ns

    def _put(self, publisher: Publisher[Any], msg: Any) -> bool:
        try:
            publisher.put(msg)
        except Exception:  # a failed put is counted; the stream goes on
            with self._lock:
                self.counters.publish_errors += 1
            return False
        return True

    def _camera_loop(self) -> None:
        clip, index = self.clip, 0
        while not self._stop.is_set():
            due_ns = round(index * clip.frame_ns)
            wait_ns = due_ns - self._elapsed_ns()
            if wait_ns > 0:
                self._stop.wait(min(wait_ns / NS_PER_S, POLL_S))
                continue
            newest = math.floor(self._elapsed_ns() / clip.frame_ns + 1e-9)
            if newest > index:  # behind: the newest due frame, never a backlog
                with self._lock:
                    self.counters.frames_skipped += newest - index
                index = newest
                continue
            stamp_ns = self._start_ns + due_ns
            frame = clip.frames[index % len(clip.frames)]
            for cam, data in frame.items():
                if cam in self._images:
                    msg = compressed_image(data, "jpeg", stamp_ns, camera_frame_id(self._cameras[cam]))
                    self._put(self._images[cam], msg)
            with self._lock:
                self.counters.frames_sent += 1
                self.counters.sent_stamps_ns.append(stamp_ns)
            index += 1

    def _clock_loop(self) -> None:
        clip, cameras = self.clip, list(self._cameras.values())
        next_calibration_ns, loop, position, tick = 0, 0, 0, 0
        while not self._stop.is_set():
            elapsed_ns = self._elapsed_ns()
            if elapsed_ns >= next_calibration_ns:
                stamp_ns = self._start_ns + elapsed_ns
                for camera in cameras:
                    self._put(self._calibrations[camera.id], camera_calibration(camera, stamp_ns))
                self._put(self._mounts, camera_transforms(cameras, stamp_ns))
                with self._lock:
                    self.counters.calibrations += 1
                next_calibration_ns = elapsed_ns + CALIBRATION_PERIOD_NS
            due: list[can.Message] = []
            while clip.can:
                record = clip.can[position]
                at_ns = loop * clip.period_ns + record.offset_ns
                if at_ns > elapsed_ns:
                    break
                due.append(
                    can.Message(
                        timestamp=(self._start_ns + at_ns) / NS_PER_S,
                        arbitration_id=record.arbitration_id,
                        is_extended_id=True,
                        data=record.data,
                    )
                )
                position += 1
                if position == len(clip.can):
                    loop, position = loop + 1, 0
            for batch in can_batches(due, self.bus, self._start_ns):
                if self._put(self._can, batch):
                    with self._lock:
                        self.counters.can_batches += 1
            tick += 1
            delay_ns = tick * CAN_BATCH_PERIOD_NS - self._elapsed_ns()
            if delay_ns < 0:  # a late wake: what fell due meanwhile goes out in one go
                tick = self._elapsed_ns() // CAN_BATCH_PERIOD_NS
                delay_ns = 0
            self._stop.wait(delay_ns / NS_PER_S)


def cpu_ms_per_bev(
    ticks0: Mapping[str, int | None],
    ticks1: Mapping[str, int | None],
    pids0: Mapping[str, int],
    pids1: Mapping[str, int],
    hz: int,
    bev_frames: int,
) -> float | None:
    """The bev-renderer's CPU time per BEV over the window (ms); None without BEVs, or when it was
    restarted in the window (another pid)."""
    t0, t1 = ticks0.get(BEV_RENDERER), ticks1.get(BEV_RENDERER)
    if t0 is None or t1 is None or bev_frames == 0 or pids0.get(BEV_RENDERER) != pids1.get(BEV_RENDERER):
        return None
    return round((t1 - t0) / hz * MS_PER_S / bev_frames, 1)


def _cpu_ticks(pid: int) -> int | None:
    """utime + stime of a process, clock ticks (/proc/<pid>/stat fields 14 and 15)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text.rsplit(")", 1)[1].split()  # after the command name, which may hold spaces
    return int(fields[11]) + int(fields[12])


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / KB_PER_MB
    except OSError:
        pass
    return 0.0


def _stack_pids(launcher: Launcher) -> dict[str, int]:
    pids = {name: launcher.supervisor.pid(name) for name in launcher.supervisor.children}
    return {name: pid for name, pid in pids.items() if pid is not None}


def _percentile(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 1) if values else None


def shm_segments(pid: int) -> set[str]:
    """The zenoh shared-memory segments (/dev/shm/<id>.zenoh) a process maps; empty when it is gone."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return set()
    return {
        line.rsplit(None, 1)[-1]
        for line in maps.splitlines()
        if SHM_FOLDER in line and line.endswith(ZENOH_SHM_SUFFIX)
    }


def zenoh_shm_enabled() -> bool:
    """Whether the services' client configuration (with zenoh's defaults) enables shared memory."""
    config = client_config().to_zenoh()
    return bool(json.loads(config.get_json("transport/shared_memory/enabled")))


def run_bench(options: E2eBenchOptions) -> dict[str, Any]:
    """Runs the stack with the player for the window; prints and returns the figures."""
    log = sys.stderr if options.json else sys.stdout
    vehicle = load_vehicle(options.vehicle)
    started_s = time.monotonic()
    clip, folder, cached = load_or_render_clip(options, vehicle)
    print(
        f"bench e2e: clip of {len(clip.frames)} frames x {len(clip.frames[0])} cameras "
        f"({'cached' if cached else 'rendered in %.0f s' % (time.monotonic() - started_s)}) in {folder}",
        file=log,
    )
    tmp = Path(tempfile.mkdtemp(prefix="hitchview-bench-e2e-"))
    recording = tmp / "e2e.mcap"
    endpoint = loopback_endpoint()
    launcher = Launcher(
        LaunchOptions(
            out=options.out,
            vehicle=options.vehicle,
            external_sensors=True,
            record=recording,
            listen=endpoint,
        )
    )
    figures: dict[str, Any] = {}
    session: zenoh.Session | None = None
    player: SensorPlayer | None = None
    try:
        launcher.start()
        session = _wait_session(launcher, endpoint)
        player = SensorPlayer(session, vehicle, clip)
        player.start()
        first_s = time.monotonic()
        while launcher.monitor is None or launcher.monitor.bev_frames_since(0) == 0:
            if time.monotonic() - first_s > FIRST_BEV_TIMEOUT_S:
                raise RuntimeError(
                    f"no BEV within {FIRST_BEV_TIMEOUT_S:.0f} s (logs: {launcher.supervisor.log_dir})"
                )
            launcher.step()
            time.sleep(POLL_S)
        print(f"bench e2e: first BEV after {time.monotonic() - first_s:.1f} s; warming up", file=log)
        _step_for(launcher, WARMUP_S)
        pids = _stack_pids(launcher)
        ticks0 = {name: _cpu_ticks(pid) for name, pid in pids.items()}
        own0 = _cpu_ticks(os.getpid())
        times0 = cpu_times()
        assert launcher.monitor is not None
        stages0 = launcher.monitor.health_counters(BEV_RENDERER)
        window_start_ns, window_s0 = now_ns(), time.monotonic()
        _step_for(launcher, options.seconds)
        window_end_ns, wall_s = now_ns(), time.monotonic() - window_s0
        stages1 = launcher.monitor.health_counters(BEV_RENDERER)
        stolen = steal_share(times0, cpu_times())
        pids_end = _stack_pids(launcher)
        ticks1 = {name: _cpu_ticks(pid) for name, pid in pids_end.items()}
        own1 = _cpu_ticks(os.getpid())
        rss_mb = sum(_rss_mb(pid) for pid in pids_end.values())
        renderer_pid = pids_end.get(BEV_RENDERER)
        shared_segments = shm_segments(os.getpid()) & (
            shm_segments(renderer_pid) if renderer_pid is not None else set()
        )
        # Before the player stops: with the IMUs silent the fusion turns stale within a second.
        # Before the player stops: with the IMUs silent the fusion turns stale within a second.
        summary = launcher.summary()
        player.stop()
        _step_for(launcher, DRAIN_S)
        assert launcher.monitor is not None
        records = launcher.monitor.bev_records(window_start_ns)
        in_window = [r for r in records if r.received_ns < window_end_ns]
        sent = player.sent_stamps_ns(window_start_ns, window_end_ns)
        frames_sent = sum(len(stamps) for stamps in sent.values())
        dropped = count_dropped(sent, records)
        hz = os.sysconf("SC_CLK_TCK")
        # A process restarted during the window (another pid) is left out of the CPU sum.
        cpu_ticks = sum(
            t1 - t0
            for name, t1 in ticks1.items()
            if t1 is not None
            and (t0 := ticks0.get(name)) is not None
            and pids.get(name) == pids_end.get(name)
        )
        cpu_percent_by_service = {
            name: round((t1 - t0) / hz / wall_s * 100.0, 1)
            for name, t1 in ticks1.items()
            if t1 is not None
            and (t0 := ticks0.get(name)) is not None
            and pids.get(name) == pids_end.get(name)
        }
        latencies = [(r.received_ns - r.stamp_ns) / NS_PER_MS for r in in_window]
        received = [r.received_ns for r in in_window]
        bev_fps = (
            round((len(received) - 1) * NS_PER_S / (received[-1] - received[0]), 2)
            if len(received) > 1
            else None
        )
        figures = {
            "bev_fps": bev_fps,
            "latency_ms_p50": _percentile(latencies, PERCENTILES[0]),
            "latency_ms_p99": _percentile(latencies, PERCENTILES[1]),
            "dropped_frames": dropped,
            "cpu_percent": round(cpu_ticks / hz / wall_s * 100.0, 1),
            "rss_mb": round(rss_mb, 1),
            "cpu_percent_by_service": cpu_percent_by_service,
            "cameras": len(sent),
            "input": f"{_size(vehicle)} jpeg q{options.jpeg_quality} x{len(sent)} @ {options.fps:g} fps",
            "shm": bool(shared_segments),
            "frames_sent": frames_sent,
            "dropped_fraction": round(dropped / frames_sent, 4) if frames_sent else None,
            "frames_skipped_by_player": player.counters.frames_skipped,
            "bev_frames": len(in_window),
            "seconds": round(wall_s, 1),
            "bench_process_cpu_percent": round((own1 - own0) / hz / wall_s * 100.0, 1)
            if own0 is not None and own1 is not None
            else None,
            "cpu_count": os.cpu_count(),
            "host_steal_percent": None if stolen is None else round(100.0 * stolen, 1),
            "restarts": summary.get("restarts"),
            "fusion_status": summary.get("fusion_status"),
            "fusion_status_counts": summary.get("fusion_status_counts"),
            "clip_frames": len(clip.frames),
            "shm_config_enabled": zenoh_shm_enabled(),
            "shm_segments_shared_with_renderer": len(shared_segments),
        }
        renderer_cpu_ms = cpu_ms_per_bev(ticks0, ticks1, pids, pids_end, hz, len(in_window))
        figures["renderer_ms_per_bev"] = {
            "cpu": renderer_cpu_ms,
            **renderer_stage_ms(stages0, stages1),
        }
        # The CPU the stack would need at the target rate: the renderer's per BEV, the rest as measured
        # (their work does not follow the BEV rate: cameras, IMUs, the estimator at its own rate).
        others = sum(v for name, v in cpu_percent_by_service.items() if name != BEV_RENDERER) / 100.0
        figures["cores_at_target_estimate"] = (
            round(others + renderer_cpu_ms * TARGET_BEV_FPS / MS_PER_S, 2) if renderer_cpu_ms else None
        )
        figures["meets_target"] = {
            "bev_fps": bev_fps is not None and bev_fps >= TARGET_BEV_FPS,
            "latency_ms_p99": figures["latency_ms_p99"] is not None
            and figures["latency_ms_p99"] <= TARGET_LATENCY_MS_P99,
            "dropped_frames": frames_sent > 0 and dropped <= TARGET_DROPPED_FRACTION * frames_sent,
        }
    finally:
        if player is not None:
            player.stop()
        if session is not None:
            session.close()
        launcher.stop()
        try:
            if figures:  # the window was measured; the recorder has closed the file
                figures["recorder_frames_missing"] = count_unrecorded(sent, recording, vehicle.name)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)  # the recording
    _print(figures, options, log)
    return figures


def _size(vehicle: VehicleConfig) -> str:
    camera = vehicle.cameras[0]
    return f"{camera.width}x{camera.height}"


def _wait_session(launcher: Launcher, endpoint: str) -> zenoh.Session:
    """The player's session, once the router accepts it."""
    deadline_s = time.monotonic() + FIRST_BEV_TIMEOUT_S
    while True:
        try:
            return open_session(client_config(endpoint))
        except zenoh.ZError:
            if time.monotonic() > deadline_s:
                raise
            launcher.step()
            time.sleep(POLL_S * 10)


def _step_for(launcher: Launcher, seconds: float) -> None:
    end_s = time.monotonic() + seconds
    while time.monotonic() < end_s:
        for name in launcher.step():
            print(f"bench e2e: restarted {name}", file=sys.stderr)
        time.sleep(min(POLL_S * 2, max(0.0, end_s - time.monotonic())))


def _print(figures: dict[str, Any], options: E2eBenchOptions, log: Any) -> None:
    targets = (
        f"targets: bev_fps >= {TARGET_BEV_FPS:g}, latency_ms_p99 <= {TARGET_LATENCY_MS_P99:g}, "
        f"dropped <= {TARGET_DROPPED_FRACTION:.0%} of frames sent"
    )
    for name, value in figures.items():
        print(f"  {name}: {value}", file=log)
    print(f"  {targets}", file=log)
    if options.json:
        print(json.dumps(figures))
