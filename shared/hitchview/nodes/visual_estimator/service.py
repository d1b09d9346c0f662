"""The visual-estimator as a service of the runtime: images of the paired cameras in, estimates out.

    services/visual-estimator/main.py --settings services/visual-estimator/settings.example.yaml

Inputs: `camera/<cam_id>/image` (foxglove.CompressedImage, latest wins) of the cameras in the
vehicle file's `visual_pairs` only. One intake thread per camera checks each frame's stamp and
header (format, size, whole: `encoded_frame`, microseconds) and keeps the newest few as they came
(`frames.FrameStore`); an image that fails, or whose pixels do not decode when its set is chosen,
is dropped and counted (`dropped_malformed`), never raised. At `rate_hz` the service takes the
newest frame set whose capture stamps lie within `max_skew_ms` of each other (the most complete
pairs first, never the same set twice), decodes only those frames (grey, at the estimator's decode
scale, side by side: at 5 Hz against 15 Hz cameras two frames in three are never decoded),
estimates, and publishes `ArticulationEstimate` on `articulation/visual` when
some pair gave a measurement. Its stamp is the mean capture stamp of the frames used (within
`max_skew_ms / 2` of each of them), as the filter applies it at capture time.

The estimate runs on the service's own thread (`run`) and its decode pool, apart from the health
thread and the intakes; OpenCV releases the GIL while it works. A stop waits for the estimate in
flight (tens of milliseconds at the vehicles' sizes).

Settings (`VisualEstimatorServiceSettings`, each overridable by `HITCHVIEW_<FIELD>`): the base fields
(vehicle, router, connect_timeout_s, service_name), `rate_hz`, `max_skew_ms`, and every field of
`hitchview.visual.estimator.VisualEstimatorSettings` under its own name (method, features,
thresholds, ...), with the same defaults.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor

import cv2
from pydantic import Field, field_validator, model_validator

from hitchview.adapters.images import EncodedFrame, decode_image, encoded_frame, scaled_size
from hitchview.adapters.visual import articulation_estimate
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.vocabulary import DECODE_SCALES, NS_PER_MS
from hitchview.errors import ConfigError
from hitchview.msgs import (
    ArticulationEstimate,
    CompressedImage,
    PairEstimate,
    ServiceHealth,
)
from hitchview.nodes.visual_estimator.frames import Frame, FrameSet, FrameStore
from hitchview.service import HealthStatus, LatestSubscriber, Service, ServiceContext, ServiceSettings
from hitchview.transport import Publisher, keys
from hitchview.visual.estimator import VisualEstimate, VisualEstimator, VisualEstimatorSettings
from hitchview.visual.features import FeatureKind
from hitchview.visual.pairs import Method

__all__ = [
    "DEFAULT_MAX_SKEW_MS",
    "DEFAULT_RATE_HZ",
    "SERVICE_NAME",
    "VisualEstimatorService",
    "VisualEstimatorServiceSettings",
]

_log = logging.getLogger(__name__)

SERVICE_NAME = "visual-estimator"
# The key layout's rate of articulation/visual.
DEFAULT_RATE_HZ = 5.0
# Two frames further apart than this are not one view of the vehicle: at the articulation rate the
# estimator allows (30 deg/s) 50 ms is 1.5 deg, and 15 Hz cameras are at most 33 ms out of phase.
DEFAULT_MAX_SKEW_MS = 50.0
# Intake threads wait this long for a frame before looking at the stop again, s.
DECODE_POLL_S = 0.1
# After images arrived, this long without a published estimate is DEGRADED, s.
STALE_S = 2.0
# Log the first malformed image or failed estimate and then one in this many.
LOG_EVERY_N = 100

_D = VisualEstimatorSettings()


class VisualEstimatorServiceSettings(ServiceSettings):
    """The visual-estimator's settings: the runtime's, its own, and the estimator's (same names and
    defaults as `VisualEstimatorSettings`, whose checks run here too)."""

    rate_hz: float = Field(default=DEFAULT_RATE_HZ, gt=0.0)
    max_skew_ms: float = Field(default=DEFAULT_MAX_SKEW_MS, ge=0.0)
    # --- VisualEstimatorSettings ---
    method: Method = _D.method
    features: FeatureKind = _D.features
    max_features: int = Field(default=_D.max_features, gt=0)
    ratio_test: float = Field(default=_D.ratio_test, gt=0.0, le=1.0)
    cross_check: bool = _D.cross_check
    min_matches: int = Field(default=_D.min_matches, ge=0)
    min_inliers: int = Field(default=_D.min_inliers, ge=0)
    min_inlier_ratio: float = Field(default=_D.min_inlier_ratio, ge=0.0, le=1.0)
    ransac_threshold_px: float = Field(default=_D.ransac_threshold_px, gt=0.0)
    topdown_m_per_px: float = Field(default=_D.topdown_m_per_px, gt=0.0)
    topdown_threshold_cells: float = Field(default=_D.topdown_threshold_cells, gt=0.0)
    topdown_half_length_m: float = Field(default=_D.topdown_half_length_m, gt=0.0)
    topdown_lateral_m: tuple[float, float] = _D.topdown_lateral_m
    decode_scale: int | None = _D.decode_scale
    huber_threshold_sigmas: float = Field(default=_D.huber_threshold_sigmas, gt=0.0)
    pair_sigma_floor_deg: float = Field(default=_D.pair_sigma_floor_deg, ge=0.0)
    prior_max_age_s: float = Field(default=_D.prior_max_age_s, ge=0.0)
    articulation_rate_max_deg_s: float = Field(default=_D.articulation_rate_max_deg_s, ge=0.0)
    prior_gate_sigmas: float = Field(default=_D.prior_gate_sigmas, gt=0.0)
    max_disagreement_sigmas: float = Field(default=_D.max_disagreement_sigmas, gt=0.0)
    min_disagreement_deg: float = Field(default=_D.min_disagreement_deg, ge=0.0)
    full_confidence_sigma_deg: float = Field(default=_D.full_confidence_sigma_deg, gt=0.0)
    confident_max_sigma_deg: float = Field(default=_D.confident_max_sigma_deg, gt=0.0)

    # Field validators, so that an error names the field (and its variable) rather than the top level.
    @field_validator("decode_scale")
    @classmethod
    def _a_decode_scale(cls, scale: int | None) -> int | None:
        if scale is not None and scale not in DECODE_SCALES:
            raise ValueError(f"expected one of {', '.join(map(str, DECODE_SCALES))} or null, got {scale}")
        return scale

    @field_validator("topdown_lateral_m")
    @classmethod
    def _near_before_far(cls, lateral_m: tuple[float, float]) -> tuple[float, float]:
        near_m, far_m = lateral_m
        if not 0.0 <= near_m < far_m:
            raise ValueError(f"expected [near, far] with 0 <= near < far, got [{near_m:g}, {far_m:g}]")
        return lateral_m

    @model_validator(mode="after")
    def _estimator_accepts(self) -> VisualEstimatorServiceSettings:
        try:
            self.estimator_settings()
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return self

    def estimator_settings(self) -> VisualEstimatorSettings:
        """The library's settings from the fields of the same names."""
        names = [f.name for f in dataclasses.fields(VisualEstimatorSettings)]
        return VisualEstimatorSettings(**{name: getattr(self, name) for name in names})

    @property
    def max_skew_ns(self) -> int:
        return round(self.max_skew_ms * NS_PER_MS)


class VisualEstimatorService(Service[VisualEstimatorServiceSettings]):
    """Estimates the articulation from the paired cameras' images (see the module docstring)."""

    name = SERVICE_NAME
    settings_class = VisualEstimatorServiceSettings

    def __init__(self, settings: VisualEstimatorServiceSettings, vehicle: VehicleConfig) -> None:
        super().__init__(settings, vehicle)
        # Before connecting: a vehicle without visual_pairs is a ConfigError naming it.
        self.estimator = VisualEstimator(vehicle, settings.estimator_settings())
        self.camera_ids = self.estimator.camera_ids
        self.scales = {cam: self.estimator.decode_scale(cam) for cam in self.camera_ids}
        self.pairs = [(p.tractor_camera, p.trailer_camera) for p in vehicle.visual_pairs]
        self.sizes = {
            cam: scaled_size(vehicle.camera(cam).width, vehicle.camera(cam).height, self.scales[cam])
            for cam in self.camera_ids
        }
        self.store: FrameStore[EncodedFrame] = FrameStore(self.camera_ids)
        self._decoders = ThreadPoolExecutor(max(len(self.camera_ids), 1), thread_name_prefix="decode")
        self._lock = threading.Lock()
        self._counters = dict.fromkeys(
            (
                "images_decoded",
                "images_malformed",
                "frame_sets",
                "ticks_without_frame_set",
                "estimates_published",
                "estimates_confident",
                "estimates_without_measurement",
                "estimate_errors",
            ),
            0,
        )
        self._first_image_s: float | None = None
        self._last_published_s: float | None = None
        self._last_reason = ""
        self._last_newest_ns: int | None = None
        self._images: dict[str, LatestSubscriber[CompressedImage]] = {}
        self._publisher: Publisher[ArticulationEstimate] | None = None

    def setup(self, ctx: ServiceContext) -> None:
        for cam in self.camera_ids:
            self._images[cam] = ctx.latest(keys.camera_image(ctx.vehicle_name, cam), CompressedImage)
        self._publisher = ctx.publisher(keys.articulation_visual(ctx.vehicle_name), ArticulationEstimate)
        _log.info(
            "%s: vehicle %s, cameras %s (decode scales %s), %s at %.1f Hz, max skew %.0f ms",
            ctx.service,
            ctx.vehicle_name,
            ", ".join(self.camera_ids),
            ", ".join(str(self.scales[cam]) for cam in self.camera_ids),
            self.settings.method,
            self.settings.rate_hz,
            self.settings.max_skew_ms,
        )

    # --- the intakes -------------------------------------------------------------------------------
    def _intake_loop(self, ctx: ServiceContext, cam: str, done: threading.Event) -> None:
        subscriber = self._images[cam]
        while not done.is_set():
            received = subscriber.wait_newer(DECODE_POLL_S)
            if received is None:
                continue
            try:
                pending = self.check(cam, received.msg)
            except ValueError as exc:  # input OpenCV could not use: dropped, never raised
                self._drop_malformed(ctx, received.key, exc)
                continue
            self.store.add(cam, pending)

    def _drop_malformed(self, ctx: ServiceContext, key: str, exc: Exception) -> None:
        ctx.count_malformed()
        n = self._count("images_malformed")
        if n == 1 or n % LOG_EVERY_N == 0:
            _log.warning("%s: dropped malformed image #%d: %s", key, n, exc)

    def check(self, cam: str, msg: CompressedImage) -> EncodedFrame:
        """The encoded frame of one received image; ValueError when it is no usable image of `cam`
        by its stamp and header (a frame whose pixels do not decode is caught when it is used)."""
        camera = self.vehicle.camera(cam)
        frame = encoded_frame(msg, camera.width, camera.height, cam)
        with self._lock:
            if self._first_image_s is None:
                self._first_image_s = time.monotonic()
        return frame

    def decode(self, cam: str, pending: EncodedFrame) -> Frame:
        """The frame, grey at the camera's decode scale; ValueError when its pixels do not decode."""
        image = decode_image(pending.data, self.scales[cam], grey=True)
        width, height = self.sizes[cam]
        if image.shape != (height, width):
            raise ValueError(
                f"image of {image.shape[1]}x{image.shape[0]} px at 1/{self.scales[cam]}: "
                f"expected {width}x{height} px (camera {cam})"
            )
        return Frame(pending.stamp_ns, image)

    def _try_decode(self, cam: str, pending: EncodedFrame) -> Frame | Exception:
        try:
            return self.decode(cam, pending)
        except (ValueError, cv2.error) as exc:
            return exc

    # --- the estimator ------------------------------------------------------------------------------
    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        done = threading.Event()
        intakes = [
            threading.Thread(
                target=self._intake_loop, args=(ctx, cam, done), name=f"intake-{cam}", daemon=True
            )
            for cam in self.camera_ids
        ]
        for intake in intakes:
            intake.start()
        try:
            period_s = 1.0 / self.settings.rate_hz
            next_s = time.monotonic()
            while not stop.wait(max(0.0, next_s - time.monotonic())):
                # No burst to catch up after a slow estimate: the next tick is one period on.
                next_s = max(next_s + period_s, time.monotonic())
                self.tick(ctx)
        finally:
            done.set()
            for intake in intakes:
                intake.join()

    def tick(self, ctx: ServiceContext) -> ArticulationEstimate | None:
        """One estimate from the newest usable frame set, published; None when there was none."""
        chosen = self.store.take(self.pairs, self.settings.max_skew_ns, self._last_newest_ns)
        if chosen is None:
            self._count("ticks_without_frame_set")
            with self._lock:
                self._last_reason = f"no new frame set within max_skew_ms {self.settings.max_skew_ms:g}"
            return None
        self._last_newest_ns = max(pending.stamp_ns for pending in chosen.values())
        cams = list(chosen)
        decoded: dict[str, Frame] = {}
        for cam, result in zip(
            cams, self._decoders.map(self._try_decode, cams, [chosen[c] for c in cams]), strict=True
        ):
            if isinstance(result, Frame):
                decoded[cam] = result
                self._count("images_decoded")
            else:
                self._drop_malformed(ctx, keys.camera_image(ctx.vehicle_name, cam), result)
        # Only pairs whose two frames decoded.
        frames = {cam: decoded[cam] for pair in self.pairs if set(pair) <= decoded.keys() for cam in pair}
        if not frames:
            self._count("ticks_without_frame_set")
            return None
        frame_set = FrameSet(frames)
        self._count("frame_sets")
        try:
            estimate = self.estimator.estimate(
                {cam: frame.image for cam, frame in frame_set.frames.items()}, frame_set.stamp_ns
            )
            return self._publish(ctx, estimate, frame_set)
        except Exception as exc:  # a bug or an OpenCV failure on one frame set: counted, not fatal
            n = self._count("estimate_errors")
            ctx.record_error(f"estimate failed: {exc}")
            if n == 1 or n % LOG_EVERY_N == 0:
                _log.exception("estimate #%d failed", n)
            return None

    def _publish(
        self, ctx: ServiceContext, estimate: VisualEstimate, frame_set: FrameSet
    ) -> ArticulationEstimate | None:
        measurement = estimate.measurement()
        if measurement is None:
            self._count("estimates_without_measurement")
            with self._lock:
                self._last_reason = estimate.reason
            return None
        msg = articulation_estimate(measurement, self.pair_estimates(estimate), estimate.covariance_rad2)
        assert self._publisher is not None, "setup() runs before run()"
        self._publisher.put(msg)
        ctx.record_latency(frame_set.stamp_ns)
        self._count("estimates_published")
        if estimate.confident:
            self._count("estimates_confident")
        with self._lock:
            self._last_published_s = time.monotonic()
            self._last_reason = estimate.reason
        return msg

    def pair_estimates(self, estimate: VisualEstimate) -> list[PairEstimate]:
        """One PairEstimate per pair tried, named `<tractor camera>-<trailer camera>`."""
        out = []
        for (tractor, trailer), report in zip(self.pairs, estimate.pairs, strict=True):
            result = report.result
            out.append(
                PairEstimate(
                    pair=f"{tractor}-{trailer}",
                    match_count=result.matches,
                    inlier_count=result.inliers,
                    inlier_ratio=result.inlier_ratio,
                    yaw_deg=result.yaw_deg if math.isfinite(result.yaw_deg) else 0.0,
                    used=report.used,
                )
            )
        return out

    # --- health -------------------------------------------------------------------------------------
    def _count(self, name: str) -> int:
        with self._lock:
            self._counters[name] += 1
            return self._counters[name]

    def counters(self) -> Mapping[str, int]:
        with self._lock:
            return dict(self._counters)

    def status(self) -> HealthStatus | None:
        """STARTING before the first estimate; DEGRADED after `STALE_S` with images but no estimate."""
        with self._lock:
            first_s, last_s, reason = self._first_image_s, self._last_published_s, self._last_reason
        if first_s is None:
            return HealthStatus(ServiceHealth.STATUS_STARTING, "waiting for images of the paired cameras")
        now_s = time.monotonic()
        since_s = now_s - (first_s if last_s is None else last_s)
        if since_s >= STALE_S:
            return HealthStatus(
                ServiceHealth.STATUS_DEGRADED, f"no estimate for {since_s:.1f} s ({reason or 'no pair'})"
            )
        if last_s is None:
            return HealthStatus(ServiceHealth.STATUS_STARTING, "images arriving, no estimate yet")
        return HealthStatus(ServiceHealth.STATUS_OK)

    def close(self) -> None:
        self._decoders.shutdown(wait=True)
