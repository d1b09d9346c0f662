"""The orientation-fusion as a service of the runtime: IMU orientations and visual estimates in, the
fused articulation out.

    services/orientation-fusion/main.py --settings services/orientation-fusion/settings.example.yaml

Inputs: `imu/tractor/orientation`, `imu/trailer/orientation` (ImuOrientation) and
`articulation/visual` (ArticulationEstimate), every sample (no latest-wins: the filter pairs every
IMU sample, and a visual estimate is applied at its own stamp). The zenoh callbacks only append
to one bounded inbox; the service's own thread (`run`) drains it, merges the two IMUs' samples
into stamp order (`hitchview.fusion.merge.ImuMerge`: the two keys' samples may arrive interleaved
in any order, a sample waits at most `imu_reorder_window_s` for the other body's), feeds them to
`hitchview.fusion.filter.ArticulationFilter` and, at `rate_hz`, publishes `FusedOrientation` on
`orientation/fused` and the bodies' tf tree on `tf`.

Time: the filter runs on the inputs' capture stamps, never on this host's clock. The status needs a
"now" on that timeline: the newest IMU stamp received plus the wall time elapsed since it arrived
(so a silent IMU goes degraded, then stale, while a replay on its original timeline behaves as live).
An IMU sample stamped more than `restart_gap_s` before or after the newest one (a replay or
simulator started again, a long outage) restarts the filter: its motion model is not meant to
bridge such gaps, and it cannot go back in time beyond its history.

Before the filter has a state (waiting for a confident visual estimate with
`init_yaw_from_visual`), `orientation/fused` carries STATUS_INITIALISING with the tractor IMU's roll
and pitch, an identity articulation and no covariance (do not use it), and `tf` is not published.

Malformed input is dropped and counted (`dropped_malformed`), never raised: payloads that do not
decode (the subscriber), an orientation whose `frame_id` is not its key's body, a stamp <= 0 or a
non-finite angle, an estimate with an unusable rotation or covariance. An orientation without valid
roll, pitch and yaw is dropped as `imu_invalid`.

Settings (`OrientationFusionServiceSettings`, each overridable by `HITCHVIEW_<FIELD>`): the base
fields (vehicle, router, connect_timeout_s, service_name), `rate_hz`, `restart_gap_s`,
`visual_max_lead_s`, `imu_reorder_window_s`, and every field of
`hitchview.fusion.filter.FusionConfig` under its own name with the same default, except
`init_yaw_from_visual`, True here.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from pydantic import Field, model_validator

from hitchview.adapters.fusion import fused_orientation, poses_from_fusion_output
from hitchview.adapters.imu import sample_from_orientation
from hitchview.adapters.transforms import frame_transforms_from_poses, rotation_message
from hitchview.adapters.visual import visual_measurement
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.samples import ImuSample, VisualMeasurement
from hitchview.core.vocabulary import BODIES, FRAME_TRACTOR, FRAME_TRAILER, NS_PER_S
from hitchview.errors import ConfigError, DecodeError
from hitchview.fusion.filter import ArticulationFilter, FusionConfig, FusionOutput
from hitchview.fusion.merge import ImuMerge
from hitchview.geometry.rotations import matrix_from_rpy_deg
from hitchview.msgs import (
    ArticulationEstimate,
    FrameTransforms,
    FusedOrientation,
    ImuOrientation,
    ServiceHealth,
)
from hitchview.service import HealthStatus, Service, ServiceContext, ServiceSettings
from hitchview.transport import Publisher, Received, keys

__all__ = [
    "DEFAULT_RATE_HZ",
    "SERVICE_NAME",
    "OrientationFusionService",
    "OrientationFusionServiceSettings",
]

_log = logging.getLogger(__name__)

SERVICE_NAME = "orientation-fusion"
# The key layout's rate of orientation/fused and tf.
DEFAULT_RATE_HZ = 50.0
# Beyond the filter's history (2 s) a jump of the IMU stamps cannot be applied in order, and its
# Euler-discretised motion model is unstable for steps longer than 1 / damping (0.5 s).
DEFAULT_RESTART_GAP_S = 2.0
# A visual estimate stamped further ahead of the IMUs' timeline than this is from a wrong clock: the
# filter would predict its state that far forward.
DEFAULT_VISUAL_MAX_LEAD_S = 0.5
# An IMU sample waits at most this far behind the newest sample for the other body's of its time:
# two periods of a 10 Hz IMU, and no wait at all while both IMUs' samples flow.
DEFAULT_IMU_REORDER_WINDOW_S = 0.2
# Inputs waiting for the service's thread: about 2 s of two 100 Hz IMUs and the visual estimates.
INBOX_DEPTH = 500
# Log the first malformed input and then one in this many.
LOG_EVERY_N = 100

# The filter's own counters (IMU pair steps, what became of the visual estimates), for health.
_FILTER_COUNTERS = (
    "imu_steps",
    "visual_accepted",
    "visual_rejected",
    "visual_too_old",
    "visual_low_confidence",
    "visual_invalid_covariance",
)

_D = FusionConfig()


@dataclass(frozen=True, slots=True)
class _ImuInput:
    body: str
    received: Received[ImuOrientation]


@dataclass(frozen=True, slots=True)
class _VisualInput:
    received: Received[ArticulationEstimate]


class OrientationFusionServiceSettings(ServiceSettings):
    """The orientation-fusion's settings: the runtime's, its own, and the filter's (same names and
    defaults as `FusionConfig`, whose checks run here too; `init_yaw_from_visual` defaults to True)."""

    rate_hz: float = Field(default=DEFAULT_RATE_HZ, gt=0.0)
    restart_gap_s: float = Field(default=DEFAULT_RESTART_GAP_S, gt=0.0)
    visual_max_lead_s: float = Field(default=DEFAULT_VISUAL_MAX_LEAD_S, ge=0.0)
    imu_reorder_window_s: float = Field(default=DEFAULT_IMU_REORDER_WINDOW_S, ge=0.0)
    # --- FusionConfig ---
    roll_pitch_stiffness_per_s2: float = Field(default=_D.roll_pitch_stiffness_per_s2, ge=0.0)
    roll_pitch_damping_per_s: float = Field(default=_D.roll_pitch_damping_per_s, ge=0.0)
    yaw_damping_per_s: float = Field(default=_D.yaw_damping_per_s, ge=0.0)
    angle_noise_deg_per_sqrt_s: float = Field(default=_D.angle_noise_deg_per_sqrt_s, gt=0.0)
    rate_noise_deg_s_per_sqrt_s: float = Field(default=_D.rate_noise_deg_s_per_sqrt_s, gt=0.0)
    bias_noise_deg_per_sqrt_s: float = Field(default=_D.bias_noise_deg_per_sqrt_s, gt=0.0)
    imu_sigma_deg: tuple[float, float, float] = _D.imu_sigma_deg
    visual_sigma_at_full_confidence_deg: float = Field(default=_D.visual_sigma_at_full_confidence_deg, gt=0.0)
    visual_min_confidence: float = Field(default=_D.visual_min_confidence, gt=0.0, le=1.0)
    visual_gate_chi2: float = Field(default=_D.visual_gate_chi2, gt=0.0)
    visual_gate_reset_count: int = Field(default=_D.visual_gate_reset_count, ge=0)
    imu_pair_max_skew_s: float = Field(default=_D.imu_pair_max_skew_s, ge=0.0)
    imu_rate_max_gap_s: float = Field(default=_D.imu_rate_max_gap_s, ge=0.0)
    history_length_s: float = Field(default=_D.history_length_s, gt=0.0)
    visual_timeout_s: float = Field(default=_D.visual_timeout_s, gt=0.0)
    imu_degraded_after_s: float = Field(default=_D.imu_degraded_after_s, gt=0.0)
    imu_stale_after_s: float = Field(default=_D.imu_stale_after_s, gt=0.0)
    straight_start_yaw_sigma_deg: float = Field(default=_D.straight_start_yaw_sigma_deg, gt=0.0)
    initial_rate_sigma_deg_s: float = Field(default=_D.initial_rate_sigma_deg_s, gt=0.0)
    init_yaw_from_visual: bool = True
    visual_init_min_confidence: float = Field(default=_D.visual_init_min_confidence, gt=0.0, le=1.0)
    visual_init_timeout_s: float = Field(default=_D.visual_init_timeout_s, ge=0.0)

    @model_validator(mode="after")
    def _filter_accepts(self) -> OrientationFusionServiceSettings:
        if min(self.imu_sigma_deg) <= 0.0:
            raise ValueError(f"imu_sigma_deg: expected 3 positive sigmas, got {list(self.imu_sigma_deg)}")
        try:
            self.fusion_config()
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return self

    def fusion_config(self) -> FusionConfig:
        """The filter's config from the fields of the same names."""
        names = [f.name for f in dataclasses.fields(FusionConfig)]
        return FusionConfig(**{name: getattr(self, name) for name in names})

    @property
    def restart_gap_ns(self) -> int:
        return round(self.restart_gap_s * NS_PER_S)

    @property
    def imu_reorder_window_ns(self) -> int:
        return round(self.imu_reorder_window_s * NS_PER_S)

    @property
    def visual_max_lead_ns(self) -> int:
        return round(self.visual_max_lead_s * NS_PER_S)


class _StampClock:
    """ "Now" on the inputs' timeline: the newest IMU stamp plus the wall time since it arrived."""

    def __init__(self) -> None:
        self._anchor: tuple[int, float] | None = None

    @property
    def newest_ns(self) -> int | None:
        return None if self._anchor is None else self._anchor[0]

    def observe(self, stamp_ns: int) -> None:
        if self._anchor is None or stamp_ns > self._anchor[0]:
            self._anchor = (stamp_ns, time.monotonic())

    def reset(self, stamp_ns: int) -> None:
        self._anchor = (stamp_ns, time.monotonic())

    def now_ns(self) -> int | None:
        if self._anchor is None:
            return None
        stamp_ns, at_s = self._anchor
        return stamp_ns + round((time.monotonic() - at_s) * NS_PER_S)


class OrientationFusionService(Service[OrientationFusionServiceSettings]):
    """Fuses the two IMUs and the visual estimate into the articulation (see the module docstring)."""

    name = SERVICE_NAME
    settings_class = OrientationFusionServiceSettings

    def __init__(self, settings: OrientationFusionServiceSettings, vehicle: VehicleConfig) -> None:
        super().__init__(settings, vehicle)
        missing = [body for body in BODIES if vehicle.imu_for(body) is None]
        if missing:  # before connecting: the filter needs an IMU on each body
            raise ConfigError(f"{settings.vehicle}: imus: no IMU on the {' and '.join(missing)}")
        self.config = settings.fusion_config()
        self.filter = ArticulationFilter(self.config)
        self._clock = _StampClock()
        self._merge = ImuMerge(
            settings.imu_reorder_window_ns, round(self.config.imu_pair_max_skew_s * NS_PER_S)
        )
        self._inbox: collections.deque[_ImuInput | _VisualInput] = collections.deque(maxlen=INBOX_DEPTH)
        self._ready = threading.Condition()
        self._lock = threading.Lock()  # counters and status, read by the health thread
        self._counters = dict.fromkeys(
            (
                "imu_samples",
                "imu_invalid",
                "imu_released_by_window",
                "imu_malformed",
                "visual_received",
                "visual_malformed",
                "visual_future",
                "visual_waiting",
                "inbox_overflow",
                "filter_restarts",
                "fused_published",
                "initialising_published",
                "tf_published",
            ),
            0,
        )
        # The filter's own visual counters, summed over the filters a restart retired.
        self._retired = dict.fromkeys(_FILTER_COUNTERS, 0)
        self._newest_imu_ns: int | None = None
        self._newest_input_ns: int | None = None
        self._new_input = False
        self._last_visual_stamp_ns = 0
        self._latest_tractor: ImuSample | None = None
        self._status: str = "waiting"
        self._fused: Publisher[FusedOrientation] | None = None
        self._tf: Publisher[FrameTransforms] | None = None

    def setup(self, ctx: ServiceContext) -> None:
        vehicle = ctx.vehicle_name
        for body in BODIES:
            ctx.subscribe(keys.imu_orientation(vehicle, body), ImuOrientation, self._imu_callback(body))
        ctx.subscribe(
            keys.articulation_visual(vehicle),
            ArticulationEstimate,
            lambda received: self._enqueue(_VisualInput(received)),
        )
        self._fused = ctx.publisher(keys.orientation_fused(vehicle), FusedOrientation)
        self._tf = ctx.publisher(keys.tf(vehicle), FrameTransforms)
        _log.info(
            "%s: vehicle %s, %.0f Hz, start %s",
            ctx.service,
            vehicle,
            self.settings.rate_hz,
            "from a confident visual estimate" if self.config.init_yaw_from_visual else "straight",
        )

    # --- inputs (zenoh threads) ---------------------------------------------------------------------
    def _imu_callback(self, body: str) -> Callable[[Received[ImuOrientation]], None]:
        def on_imu(received: Received[ImuOrientation]) -> None:
            self._enqueue(_ImuInput(body, received))

        return on_imu

    def _enqueue(self, item: _ImuInput | _VisualInput) -> None:
        with self._ready:
            if len(self._inbox) == self._inbox.maxlen:
                self._count("inbox_overflow")
            self._inbox.append(item)
            self._ready.notify()

    # --- the loop -----------------------------------------------------------------------------------
    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        period_s = 1.0 / self.settings.rate_hz
        next_s = time.monotonic() + period_s
        while not stop.is_set():
            with self._ready:
                self._ready.wait_for(lambda: bool(self._inbox), timeout=max(0.0, next_s - time.monotonic()))
                items = list(self._inbox)
                self._inbox.clear()
            for item in items:
                self.feed(ctx, item)
            if time.monotonic() >= next_s:
                # No burst to catch up after a slow step: the next tick is one period on.
                next_s = max(next_s + period_s, time.monotonic())
                self.publish(ctx)

    def feed(self, ctx: ServiceContext, item: _ImuInput | _VisualInput) -> None:
        """One input into the filter; malformed input is counted, never raised."""
        try:
            if isinstance(item, _ImuInput):
                self._feed_imu(ctx, item.received.msg, item.body, item.received.key)
            else:
                self._feed_visual(ctx, item.received.msg, item.received.key)
        except Exception as exc:  # a bug on one input: counted, the service goes on
            ctx.record_error(f"{item.received.key}: {exc}")
            _log.exception("%s: input failed", item.received.key)

    def _malformed(self, ctx: ServiceContext, counter: str, key: str, why: str) -> None:
        ctx.count_malformed()
        n = self._count(counter)
        if n == 1 or n % LOG_EVERY_N == 0:
            _log.warning("%s: dropped malformed sample #%d: %s", key, n, why)

    def _feed_imu(self, ctx: ServiceContext, msg: ImuOrientation, body: str, key: str) -> None:
        angles = (msg.roll_deg, msg.pitch_deg, msg.yaw_deg)
        if msg.frame_id != body:
            return self._malformed(ctx, "imu_malformed", key, f"frame_id {msg.frame_id!r}, expected {body!r}")
        if msg.stamp_ns <= 0 or not all(math.isfinite(a) for a in angles):
            return self._malformed(ctx, "imu_malformed", key, "no capture stamp or a non-finite angle")
        sample = sample_from_orientation(msg)
        if sample is None:
            ctx.count_dropped()
            self._count("imu_invalid")
            return None
        newest_ns = self._newest_imu_ns
        if newest_ns is not None and abs(sample.stamp_ns - newest_ns) > self.settings.restart_gap_ns:
            self._restart(sample.stamp_ns, newest_ns)
        self._clock.observe(sample.stamp_ns)
        self._newest_imu_ns = self._clock.newest_ns
        self._note_input(sample.stamp_ns)
        if body == FRAME_TRACTOR:
            self._latest_tractor = sample
        self._count("imu_samples")
        before = self._merge.released_by_window
        for due in self._merge.push(sample):
            self.filter.process_imu(due)
        if released := self._merge.released_by_window - before:
            self._count("imu_released_by_window", released)
        return None

    def _feed_visual(self, ctx: ServiceContext, msg: ArticulationEstimate, key: str) -> None:
        self._count("visual_received")
        if (msg.frame_id, msg.child_frame_id) != (FRAME_TRACTOR, FRAME_TRAILER) or msg.stamp_ns <= 0:
            return self._malformed(ctx, "visual_malformed", key, "not tractor->trailer or no stamp")
        try:
            measurement = visual_measurement(msg)
        except (DecodeError, ValueError) as exc:
            return self._malformed(ctx, "visual_malformed", key, str(exc))
        if not math.isfinite(measurement.confidence):
            return self._malformed(ctx, "visual_malformed", key, "non-finite confidence")
        clock_ns = self._clock.now_ns()
        if clock_ns is not None and measurement.stamp_ns > clock_ns + self.settings.visual_max_lead_ns:
            ctx.count_dropped()
            self._count("visual_future")
            return None
        self._note_input(measurement.stamp_ns)
        self._apply_visual(measurement)
        return None

    def _apply_visual(self, measurement: VisualMeasurement) -> None:
        before = self._filter_counters()
        self.filter.process_visual(measurement)
        after = self._filter_counters()  # imu_steps too: a visual start replays the buffered pairs
        if after["visual_accepted"] > before["visual_accepted"]:
            self._last_visual_stamp_ns = max(self._last_visual_stamp_ns, measurement.stamp_ns)
        elif after == before:  # not initialised yet, and not the estimate that starts it
            self._count("visual_waiting")

    def _restart(self, stamp_ns: int, newest_ns: int) -> None:
        """A jump of the IMU stamps: a fresh filter (and clock) from this sample on."""
        with self._lock:  # counters() must not see the new filter before the old one's counts
            for name, value in self._filter_counters().items():
                self._retired[name] += value
            self.filter = ArticulationFilter(self.config)
        self._clock.reset(stamp_ns)
        self._merge.clear()  # samples of the old timeline
        self._newest_imu_ns = None
        self._last_visual_stamp_ns = 0
        self._latest_tractor = None
        n = self._count("filter_restarts")
        _log.warning(
            "IMU stamps jumped by %.1f s: filter restarted (#%d)", (stamp_ns - newest_ns) / NS_PER_S, n
        )

    def _note_input(self, stamp_ns: int) -> None:
        with self._lock:
            self._new_input = True
            if self._newest_input_ns is None or stamp_ns > self._newest_input_ns:
                self._newest_input_ns = stamp_ns

    # --- outputs ------------------------------------------------------------------------------------
    def publish(self, ctx: ServiceContext) -> FusedOrientation | None:
        """One tick: the current estimate on orientation/fused and tf; None before any IMU pair."""
        clock_ns = self._clock.now_ns()
        if clock_ns is None:
            return None
        output = self.filter.output(clock_ns)
        if output is None:
            msg = self._initialising_message()
            if msg is None:
                return None
            self._put_fused(ctx, msg, "initialising_published")
            self._set_status("initialising")
            return msg
        msg = fused_orientation(output, self._last_visual_stamp_ns)
        self._put_fused(ctx, msg, "fused_published")
        self._put_tf(output)
        self._set_status(output.status)
        return msg

    def _initialising_message(self) -> FusedOrientation | None:
        """STATUS_INITIALISING with the tractor's tilt and an identity articulation (no covariance)."""
        tractor, stamp_ns = self._latest_tractor, self._newest_imu_ns
        if tractor is None or stamp_ns is None:
            return None
        R_bev_from_tractor = matrix_from_rpy_deg(tractor.roll_deg, tractor.pitch_deg, 0.0)
        msg = FusedOrientation(
            stamp_ns=stamp_ns,
            frame_id=FRAME_TRACTOR,
            child_frame_id=FRAME_TRAILER,
            status=FusedOrientation.STATUS_INITIALISING,
        )
        msg.relative.CopyFrom(rotation_message(np.eye(3)))
        msg.tractor_in_bev.CopyFrom(rotation_message(R_bev_from_tractor))
        msg.trailer_in_bev.CopyFrom(rotation_message(R_bev_from_tractor))
        return msg

    def _put_fused(self, ctx: ServiceContext, msg: FusedOrientation, counter: str) -> None:
        assert self._fused is not None, "setup() runs before run()"
        self._fused.put(msg)
        self._count(counter)
        with self._lock:
            newest_ns, new_input = self._newest_input_ns, self._new_input
            self._new_input = False
        if new_input and newest_ns is not None:  # a repeat of old data says nothing about latency
            ctx.record_latency(newest_ns)

    def _put_tf(self, output: FusionOutput) -> None:
        assert self._tf is not None, "setup() runs before run()"
        poses = poses_from_fusion_output(self.vehicle, output)
        self._tf.put(frame_transforms_from_poses(self.vehicle, poses, output.stamp_ns))
        self._count("tf_published")

    # --- health -------------------------------------------------------------------------------------
    def _count(self, name: str, n: int = 1) -> int:
        with self._lock:
            self._counters[name] += n
            return self._counters[name]

    def _set_status(self, status: str) -> None:
        with self._lock:
            self._status = status

    def _filter_counters(self) -> dict[str, int]:
        return {name: int(getattr(self.filter, name)) for name in _FILTER_COUNTERS}

    def counters(self) -> Mapping[str, int]:
        with self._lock:  # the filter's ints are read as they are (atomic, monotonic)
            out = dict(self._counters)
            for name, value in self._filter_counters().items():
                out[name] = self._retired[name] + value
        return out

    def status(self) -> HealthStatus | None:
        """STARTING until the filter has a state, then the filter's status (stale is DEGRADED)."""
        with self._lock:
            status = self._status
        if status == "waiting":
            return HealthStatus(ServiceHealth.STATUS_STARTING, "waiting for both IMUs")
        if status == "initialising":
            why = "a confident visual estimate" if self.config.init_yaw_from_visual else "an IMU pair"
            return HealthStatus(ServiceHealth.STATUS_STARTING, f"initialising: waiting for {why}")
        if status == "stale":
            return HealthStatus(ServiceHealth.STATUS_DEGRADED, "stale: an IMU is silent")
        if status == "degraded":
            return HealthStatus(
                ServiceHealth.STATUS_DEGRADED, "degraded: an IMU late or no accepted visual estimate"
            )
        return HealthStatus(ServiceHealth.STATUS_OK)
