"""The sim service: a `hitchview.sim.scenario.Scenario` run in real time, on the live keys.

    services/sim/main.py --settings services/sim/settings.example.yaml

What it publishes, under `hitchview/<vehicle>/`, exactly as the vehicle's sensors and agents would:
- `camera/<cam_id>/image`: foxglove.CompressedImage, JPEG (`jpeg_quality`), frame_id `<cam_id>_optical`,
  stamped with the simulated capture time of the frame;
- `camera/<cam_id>/calibration` and `tf` (body -> `<cam_id>_optical` mountings): at start, then at 1 Hz;
- `can/<bus>/frames`: the IMUs' raw J1939 frames (VDS, VDS2) as CanFrameBatch in `CAN_BATCH_PERIOD_NS`
  windows, the remote bus a can-gateway (`input: {kind: remote, bus: can0}`) decodes;
- `truth/tf` (world->bev, bev->tractor, tractor->trailer) at every camera frame time, and
  `truth/bev/image` (PNG, alpha = ground mask) at `truth_bev_hz` (0: never; it costs ~50 ms a frame).

`cameras: false` leaves the cameras to camera agents (e.g. reading frames rendered beforehand): no
images, calibrations or mountings, no ray caster; the IMUs' CAN frames and the truth go on as before.

Time: the drive's t = 0 is the wall clock when the service starts running; every stamp is that
start plus the simulated time, and every message goes out when the wall clock reaches its stamp
(an image once rendered: its latency is the render time).

Two threads keep time apart. The clock thread (`<service>-clock`) wakes every CAN batch period and
publishes the IMUs' frames (simulated live, 20 Hz each, seeded phase), calibrations and truth tf:
their timing does not depend on rendering. The service's own thread renders the cameras: when it is
behind, it skips to the newest frame that is due (counted in `frames_skipped`), so there is never a
backlog.

Duration: `duration_s` > 0 drives once and then the service stops (its input ended). 0 drives until
stopped, in laps: the manoeuvre is integrated for `lap_s` (None: one closed figure-8 for `figure8`,
one 8-and-sweep cycle for `figure8_articulate`, one sweep for `articulate`, else `DEFAULT_LAP_S`)
and starts again from the site at each lap, while time, stamps and the IMUs' drift run on. At a lap
boundary the true pose jumps back to the start (small for the closed manoeuvres).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Mapping
from typing import TypeVar

import can
import numpy as np
from google.protobuf.message import Message
from pydantic import Field, field_validator

from hitchview.adapters.calibration import camera_calibration, camera_frame_id
from hitchview.adapters.images import DEFAULT_JPEG_QUALITY, compressed_image, encode_compressed_image
from hitchview.adapters.transforms import camera_transforms
from hitchview.can.j1939 import frame_stamp_ns
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.vocabulary import (
    CAN_BATCH_PERIOD_NS,
    DEFAULT_CAN_BUS,
    FRAME_BEV,
    NS_PER_MS,
    NS_PER_S,
    now_ns,
)
from hitchview.errors import ConfigError
from hitchview.msgs import CameraCalibration, CanFrameBatch, CompressedImage, FrameTransforms, ServiceHealth
from hitchview.service import HealthStatus, Service, ServiceContext, ServiceSettings
from hitchview.sim.imu import CPAC_RATE_HZ, SimulatedImu
from hitchview.sim.motion import (
    ARTICULATE_PERIOD_S,
    DRIVE_SPEED_M_S,
    FIGURE8_LOOPS_PER_SEGMENT,
    FIGURE8_RADIUS_M,
    MANOEUVRES,
    VehiclePose,
    pose_on_terrain,
)
from hitchview.sim.raycast import ground_truth_bev
from hitchview.sim.recording import CALIBRATION_PERIOD_NS, can_batches, encode_truth_png, truth_transforms_at
from hitchview.sim.scenario import IMU_SALT, Scenario, ScenarioConfig
from hitchview.sim.worlds import WORLD_NAMES
from hitchview.transport import Publisher, keys

__all__ = ["DEFAULT_LAP_S", "SERVICE_NAME", "SimService", "SimSettings", "natural_lap_s"]

_log = logging.getLogger(__name__)

M = TypeVar("M", bound=Message)

SERVICE_NAME = "sim"
# A lap of a manoeuvre that does not close on itself (still, straight, reverse_park), s.
DEFAULT_LAP_S = 60.0
# The clock thread generates IMU samples this far ahead, so that a VDS sent before its sample's
# stamp (the VDS2 delay) is ready in time, ns.
IMU_LOOKAHEAD_NS = 50 * NS_PER_MS
# Without a rendered frame for this long the service is DEGRADED, s.
RENDER_STALE_S = 2.0
# The longest the render loop sleeps before looking at its stop again, s.
POLL_S = 0.1
# On shutdown, how long to wait for the clock thread, s.
CLOCK_JOIN_TIMEOUT_S = 1.0
# Log the first publish error and then one in this many.
LOG_EVERY_N = 100
_SIZE_MAX_PX = 8192

_FIGURE8_LOOP_S = 2.0 * math.pi * FIGURE8_RADIUS_M / DRIVE_SPEED_M_S


def natural_lap_s(manoeuvre: str) -> float:
    """The length of one cycle of a manoeuvre that returns to its start, else DEFAULT_LAP_S."""
    if manoeuvre == "figure8":
        return 2.0 * _FIGURE8_LOOP_S  # a left and a right circle
    if manoeuvre == "figure8_articulate":
        return FIGURE8_LOOPS_PER_SEGMENT * _FIGURE8_LOOP_S + ARTICULATE_PERIOD_S
    if manoeuvre == "articulate":
        return ARTICULATE_PERIOD_S
    return DEFAULT_LAP_S


class SimSettings(ServiceSettings):
    """The sim service's settings (see the module docstring)."""

    world: str = "parking"
    manoeuvre: str = "figure8"
    site: str = "start"
    fps: float = Field(default=10.0, gt=0.0)
    duration_s: float = Field(default=0.0, ge=0.0)
    lap_s: float | None = Field(default=None, gt=0.0)
    seed: int = 0
    size: tuple[int, int] | None = None
    jpeg_quality: int = Field(default=DEFAULT_JPEG_QUALITY, ge=1, le=100)
    bus: str = Field(default=DEFAULT_CAN_BUS, pattern=r"^[A-Za-z0-9_.\-]+$")
    truth_bev_hz: float = Field(default=1.0, ge=0.0)
    imu_dropout_probability: float = Field(default=0.0, ge=0.0, le=1.0)
    render_threads: int = Field(default=2, ge=1)
    cameras: bool = True

    @field_validator("world")
    @classmethod
    def _a_world(cls, world: str) -> str:
        if world not in WORLD_NAMES:
            raise ValueError(f"expected one of {', '.join(WORLD_NAMES)}, got {world!r}")
        return world

    @field_validator("manoeuvre")
    @classmethod
    def _a_manoeuvre(cls, manoeuvre: str) -> str:
        if manoeuvre not in MANOEUVRES:
            raise ValueError(f"expected one of {', '.join(MANOEUVRES)}, got {manoeuvre!r}")
        return manoeuvre

    @field_validator("size")
    @classmethod
    def _a_size(cls, size: tuple[int, int] | None) -> tuple[int, int] | None:
        if size is not None and not all(0 < n <= _SIZE_MAX_PX for n in size):
            raise ValueError(f"expected [width, height], each 1..{_SIZE_MAX_PX} px, got {list(size)}")
        return size

    @property
    def drive_s(self) -> float:
        """The length of the integrated drive: the whole drive, or one lap when running until stopped."""
        if self.duration_s > 0.0:
            return self.duration_s
        return self.lap_s if self.lap_s is not None else natural_lap_s(self.manoeuvre)


class SimService(Service[SimSettings]):
    """Runs the scenario in real time (see the module docstring)."""

    name = SERVICE_NAME
    settings_class = SimSettings

    def __init__(self, settings: SimSettings, vehicle: VehicleConfig) -> None:
        super().__init__(settings, vehicle)
        if settings.cameras and not vehicle.cameras:
            raise ConfigError(f"{settings.vehicle}: cameras: none configured (expected at least one)")
        self._lock = threading.Lock()
        self._counters = dict.fromkeys(
            (
                "frames_rendered",
                "frames_skipped",
                "imu_samples",
                "imu_samples_dropped",
                "can_batches",
                "can_frames",
                "truth_bev_images",
                "laps",
                "render_ms_last",
                "publish_errors",
            ),
            0,
        )
        self._last_render_s: float | None = None
        self._scenario: Scenario | None = None

    # --- runtime hooks ------------------------------------------------------------------------------
    def setup(self, ctx: ServiceContext) -> None:
        vehicle = ctx.vehicle_name
        # Without the cameras (camera agents publish them) nothing of theirs is declared.
        cam_ids = [camera.id for camera in self.vehicle.cameras] if self.settings.cameras else []
        self._images = {
            cam: ctx.publisher(keys.camera_image(vehicle, cam), CompressedImage) for cam in cam_ids
        }
        self._calibrations = {
            cam: ctx.publisher(keys.camera_calibration(vehicle, cam), CameraCalibration) for cam in cam_ids
        }
        self._mounts = ctx.publisher(keys.tf(vehicle), FrameTransforms)
        self._can = ctx.publisher(keys.can_frames(vehicle, self.settings.bus), CanFrameBatch)
        self._truth_tf = ctx.publisher(keys.truth_tf(vehicle), FrameTransforms)
        self._truth_bev = ctx.publisher(keys.truth_bev_image(vehicle), CompressedImage)

    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        s = self.settings
        try:
            scenario = Scenario(
                ScenarioConfig(
                    world=s.world,
                    vehicle=self.vehicle,
                    manoeuvre=s.manoeuvre,
                    duration_s=s.drive_s,
                    fps=s.fps,
                    seed=s.seed,
                    site=s.site,
                    size=s.size,
                    imu_dropout_probability=s.imu_dropout_probability,
                    threads=s.render_threads,
                )
            )
        except ValueError as exc:  # e.g. a site the world does not have
            raise ConfigError(f"{s.world}: {exc}") from None
        self._scenario = scenario
        if s.cameras:
            _ = scenario.raycaster  # built now, before t = 0
        if stop.is_set():
            return
        clock = _Clock(now_ns(), time.monotonic_ns())
        drive = _Drive(scenario, clock, round(s.drive_s * NS_PER_S), looping=s.duration_s == 0.0)
        _log.info(
            "%s: %s in %s, %s fps, %s, publishing under hitchview/%s/",
            ctx.service,
            s.manoeuvre,
            s.world,
            s.fps,
            f"{s.duration_s} s" if s.duration_s > 0 else f"until stopped, laps of {s.drive_s:.1f} s",
            ctx.vehicle_name,
        )
        done = threading.Event()  # the drive (duration_s > 0) is over, or the service stops
        ticker = threading.Thread(
            target=self._clock_loop, args=(ctx, drive, stop, done), name=f"{ctx.service}-clock", daemon=True
        )
        ticker.start()
        try:
            self._render_loop(ctx, drive, stop)
            while ticker.is_alive() and not stop.is_set():  # a drive's end: its last CAN frames and truth
                ticker.join(POLL_S)
        finally:
            done.set()
            ticker.join(CLOCK_JOIN_TIMEOUT_S)

    def counters(self) -> Mapping[str, int]:
        with self._lock:
            return dict(self._counters)

    def status(self) -> HealthStatus | None:
        last_s = self._last_render_s
        if last_s is None:
            return HealthStatus(ServiceHealth.STATUS_STARTING, "building the world / first frame")
        if not self.settings.cameras:
            return None  # nothing is rendered that could go stale
        if time.monotonic() - last_s >= RENDER_STALE_S:
            return HealthStatus(
                ServiceHealth.STATUS_DEGRADED, f"no frame rendered for {RENDER_STALE_S:.0f} s"
            )
        return None

    def close(self) -> None:
        if self._scenario is not None:
            self._scenario.close()
            self._scenario = None

    # --- internals ----------------------------------------------------------------------------------
    def _count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._counters[name] += n

    def _put(self, ctx: ServiceContext, publisher: Publisher[M], msg: M) -> bool:
        try:
            publisher.put(msg)
        except Exception as exc:  # a failed put (zenoh, validation) is counted, never the end
            self._count("publish_errors")
            ctx.record_error(f"cannot publish on {publisher.key}: {exc}")
            n = self._counters["publish_errors"]
            if n == 1 or n % LOG_EVERY_N == 0:
                _log.warning("%s: cannot publish on %s (#%d): %s", ctx.service, publisher.key, n, exc)
            return False
        return True

    def _render_loop(self, ctx: ServiceContext, drive: _Drive, stop: threading.Event) -> None:
        s = self.settings
        cameras = {cam.config.id: cam.config for cam in drive.scenario.raycaster.cameras} if s.cameras else {}
        frame_ns = NS_PER_S / s.fps
        truth_bev_ns = None if s.truth_bev_hz == 0.0 else NS_PER_S / s.truth_bev_hz
        next_truth_bev_ns = 0.0
        index = 0
        while not stop.is_set():
            sim_ns = round(index * frame_ns)
            if drive.ended(sim_ns):
                return
            wait_s = (sim_ns - drive.clock.sim_now_ns()) / NS_PER_S
            if wait_s > 0.0:
                stop.wait(min(wait_s, POLL_S))
                continue
            # Behind: the newest frame that is due, never a backlog (and of a finite drive, none
            # past its last frame: a stall at its end skips only frames it has).
            due = math.floor(drive.clock.sim_now_ns() / frame_ns + 1e-9)
            if not drive.looping:
                due = min(due, math.floor(drive.end_ns / frame_ns + 1e-9) + 1)
            if due > index:
                self._count("frames_skipped", due - index)
                index = due
                continue
            started_s = time.monotonic()
            stamp_ns = drive.clock.stamp_ns(sim_ns)
            pose = drive.pose(sim_ns)
            images = drive.scenario.raycaster.render(pose) if s.cameras else {}
            for cam_id, image in images.items():
                msg = encode_compressed_image(
                    image, "jpeg", stamp_ns, camera_frame_id(cameras[cam_id]), s.jpeg_quality
                )
                if self._put(ctx, self._images[cam_id], msg):
                    ctx.record_latency(stamp_ns)
            if truth_bev_ns is not None and sim_ns >= next_truth_bev_ns:
                bev, mask = ground_truth_bev(drive.scenario.world, self.vehicle, pose)
                png = compressed_image(encode_truth_png(bev, mask), "png", stamp_ns, FRAME_BEV)
                if self._put(ctx, self._truth_bev, png):
                    self._count("truth_bev_images")
                next_truth_bev_ns = sim_ns + truth_bev_ns - frame_ns / 2  # the first frame at or after
            self._last_render_s = time.monotonic()
            with self._lock:
                if images:  # none without the cameras
                    self._counters["frames_rendered"] += 1
                self._counters["render_ms_last"] = round((self._last_render_s - started_s) * 1e3)
            index += 1

    def _clock_loop(
        self, ctx: ServiceContext, drive: _Drive, stop: threading.Event, done: threading.Event
    ) -> None:
        s = self.settings
        cameras = [cam.config for cam in drive.scenario.raycaster.cameras] if s.cameras else []
        frame_ns = NS_PER_S / s.fps
        next_calibration_ns = 0
        truth_index = 0
        tick = 0
        laps = 0
        try:
            while not (stop.is_set() or done.is_set()):
                sim_ns = drive.clock.sim_now_ns()
                finished = drive.ended(sim_ns - CAN_BATCH_PERIOD_NS)
                if finished:
                    sim_ns = drive.end_ns  # the last frames and truth, then nothing
                if cameras and sim_ns >= next_calibration_ns:
                    stamp_ns = drive.clock.stamp_ns(sim_ns)
                    for camera in cameras:
                        self._put(ctx, self._calibrations[camera.id], camera_calibration(camera, stamp_ns))
                    self._put(ctx, self._mounts, camera_transforms(cameras, stamp_ns))
                    next_calibration_ns = sim_ns + CALIBRATION_PERIOD_NS
                while (truth_ns := round(truth_index * frame_ns)) <= sim_ns and not drive.ended(truth_ns):
                    stamp_ns = drive.clock.stamp_ns(truth_ns)
                    self._put(ctx, self._truth_tf, truth_transforms_at(drive.pose(truth_ns), stamp_ns))
                    truth_index += 1
                frames = drive.can_frames_until(sim_ns)
                for batch in can_batches(frames, s.bus, drive.clock.start_ns):
                    if self._put(ctx, self._can, batch):
                        self._count("can_batches")
                        self._count("can_frames", len(batch.frames))
                with self._lock:
                    self._counters["imu_samples"] = drive.imu_samples
                    self._counters["imu_samples_dropped"] = drive.imu_samples_dropped
                    if drive.lap(sim_ns) != laps:
                        laps = drive.lap(sim_ns)
                        self._counters["laps"] = laps
                if finished:
                    return
                tick += 1
                # On the batch grid; a late wake does what fell due meanwhile, in one go.
                wake_ns = drive.clock.monotonic_ns_at(tick * CAN_BATCH_PERIOD_NS)
                delay_s = (wake_ns - time.monotonic_ns()) / NS_PER_S
                if delay_s < 0.0:
                    tick = drive.clock.sim_now_ns() // CAN_BATCH_PERIOD_NS
                    delay_s = 0.0
                stop.wait(delay_s)
        except Exception as exc:  # the clock thread reports, the render thread goes on
            ctx.record_error(f"clock thread stopped: {exc}")
            _log.exception("%s: clock thread stopped", ctx.service)


class _Clock:
    """Simulated time (ns since the drive's start) <-> wall clock stamps and monotonic time."""

    def __init__(self, start_ns: int, start_monotonic_ns: int) -> None:
        self.start_ns = start_ns
        self.start_monotonic_ns = start_monotonic_ns

    def sim_now_ns(self) -> int:
        return time.monotonic_ns() - self.start_monotonic_ns

    def stamp_ns(self, sim_ns: int) -> int:
        return self.start_ns + sim_ns

    def monotonic_ns_at(self, sim_ns: int) -> int:
        return self.start_monotonic_ns + sim_ns


class _Drive:
    """The scenario's poses on the simulated timeline (laps when looping) and its IMUs, live."""

    def __init__(self, scenario: Scenario, clock: _Clock, drive_ns: int, *, looping: bool) -> None:
        self.scenario = scenario
        self.clock = clock
        self.drive_ns = max(drive_ns, 1)
        self.looping = looping
        self.end_ns = drive_ns
        self._imus: list[SimulatedImu] = scenario.imus()
        self._imu_next: list[int] = [0] * len(self._imus)
        self._imu_phase_ns: list[int] = []
        for i in range(len(self._imus)):
            phase_rng = np.random.default_rng([scenario.config.seed, IMU_SALT + i, 1])  # as Scenario's
            self._imu_phase_ns.append(int(phase_rng.integers(0, round(NS_PER_S / CPAC_RATE_HZ))))
        self._pending: list[can.Message] = []
        self.imu_samples = 0
        self.imu_samples_dropped = 0

    def ended(self, sim_ns: int) -> bool:
        return not self.looping and sim_ns > self.end_ns

    def lap(self, sim_ns: int) -> int:
        return sim_ns // self.drive_ns if self.looping else 0

    def pose(self, sim_ns: int) -> VehiclePose:
        t_ns = sim_ns % self.drive_ns if self.looping else sim_ns
        state = self.scenario.trajectory.at(t_ns / NS_PER_S)
        return pose_on_terrain(self.scenario.world, self.scenario.vehicle, state)

    def can_frames_until(self, sim_ns: int) -> list[can.Message]:
        """The IMUs' frames sent up to `sim_ns`, in time order; samples are measured a little ahead."""
        horizon_ns = sim_ns + IMU_LOOKAHEAD_NS
        for i, imu in enumerate(self._imus):
            period_ns = NS_PER_S / imu.config.rate_hz
            while (at_ns := self._imu_phase_ns[i] + round(self._imu_next[i] * period_ns)) <= horizon_ns:
                self._imu_next[i] += 1
                if self.ended(at_ns):
                    break
                pose = self.pose(at_ns)
                T = pose.T_world_from_tractor if imu.config.body == "tractor" else pose.T_world_from_trailer
                sample = imu.measure(self.clock.stamp_ns(at_ns), T[:3, :3])
                if sample is None:
                    self.imu_samples_dropped += 1
                    continue
                self.imu_samples += 1
                self._pending.extend(imu.frames(sample))
        self._pending.sort(key=lambda f: (f.timestamp, f.arbitration_id))
        due_stamp_ns = self.clock.stamp_ns(sim_ns)
        n = 0
        while n < len(self._pending) and frame_stamp_ns(self._pending[n]) <= due_stamp_ns:
            n += 1
        out, self._pending = self._pending[:n], self._pending[n:]
        return out
