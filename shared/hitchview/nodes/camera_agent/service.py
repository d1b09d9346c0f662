"""The camera-agent as a service of the runtime: one camera's frames in, its images out.

    services/camera-agent/main.py --settings services/camera-agent/settings.example.yaml
    HITCHVIEW_CAMERA=cam2 services/camera-agent/main.py --settings ...   # one agent per camera

One folder, one image, run once per camera: `camera` names the vehicle file's camera, and
`{camera}` in the source's URL, device or path is replaced by it, so six agents share one settings
file. The health and alive name is `camera-agent-<camera>` unless `service_name` is set.

The capture thread (`capture.Capture`) reads the source and keeps only the newest frame; the
service's own thread takes it, checks it has the calibrated size (a frame of another size is
dropped, counted and recorded as an error: the calibration must match the images, nothing is
resized), encodes it as JPEG at `jpeg_quality` (or, with `jpeg_passthrough`, publishes a JPEG
source's own bytes as they came: `sources`) and publishes `foxglove.CompressedImage` on
`camera/<camera>/image` with the capture stamp and the camera's optical frame (`<camera>_optical`).
At `static_rate_hz` it publishes the camera's `foxglove.CameraCalibration` on
`camera/<camera>/calibration` and its mounting (its body -> `<camera>_optical`) on `tf`, both from
the vehicle file, stamped when sent.

Settings (`CameraAgentSettings`, each overridable by `HITCHVIEW_<FIELD>`): the base fields (vehicle,
router, connect_timeout_s, service_name), `camera`, `source` (`sources.SourceSettings`: stream,
device, video, folder), `jpeg_quality`, `jpeg_passthrough`, `static_rate_hz`, `open_timeout_s`,
`read_timeout_s`, `reconnect_min_s`, `reconnect_max_s`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
from pydantic import Field, model_validator

from hitchview.adapters.calibration import camera_calibration, camera_frame_id
from hitchview.adapters.images import (
    DEFAULT_JPEG_QUALITY,
    JPEG_QUALITY_MAX,
    compressed_image,
    encode_compressed_image,
)
from hitchview.adapters.transforms import camera_transforms
from hitchview.config.vehicle import CameraConfig, CameraId, VehicleConfig
from hitchview.core.vocabulary import now_ns
from hitchview.errors import ConfigError
from hitchview.msgs import CameraCalibration, CompressedImage, FrameTransforms, ServiceHealth
from hitchview.nodes.camera_agent.capture import Backoff, Capture, LatestFrame
from hitchview.nodes.camera_agent.sources import (
    CapturedFrame,
    FolderSource,
    FrameReader,
    SourceSettings,
    Timeouts,
    VideoFileSource,
    open_source,
)
from hitchview.service import HealthStatus, Service, ServiceContext, ServiceSettings
from hitchview.transport import Publisher, keys

__all__ = ["SERVICE_NAME", "CameraAgentService", "CameraAgentSettings"]

_log = logging.getLogger(__name__)

SERVICE_NAME = "camera-agent"
# The calibration and the mounting transform: static, sent often enough for a late subscriber.
DEFAULT_STATIC_RATE_HZ = 1.0
# A live source: how long opening and one frame may take before it counts as lost, s.
DEFAULT_OPEN_TIMEOUT_S = 5.0
DEFAULT_READ_TIMEOUT_S = 2.0
# Reconnect backoff: the first wait, doubling up to the longest, s.
DEFAULT_RECONNECT_MIN_S = 0.5
DEFAULT_RECONNECT_MAX_S = 10.0
# The publishing thread waits this long for a frame before looking at the stop again, s.
PUBLISH_POLL_S = 0.1
# Log the first wrong-size frame and then one in this many.
LOG_EVERY_N = 100


class CameraAgentSettings(ServiceSettings):
    """The camera agent's settings (see the module docstring)."""

    camera: CameraId
    source: SourceSettings
    jpeg_quality: int = Field(default=DEFAULT_JPEG_QUALITY, ge=1, le=JPEG_QUALITY_MAX)
    # A source's own JPEG frames are published as they came (their quality is the camera's);
    # jpeg_quality applies to the frames that are encoded here.
    jpeg_passthrough: bool = True
    static_rate_hz: float = Field(default=DEFAULT_STATIC_RATE_HZ, gt=0.0)
    open_timeout_s: float = Field(default=DEFAULT_OPEN_TIMEOUT_S, gt=0.0)
    read_timeout_s: float = Field(default=DEFAULT_READ_TIMEOUT_S, gt=0.0)
    reconnect_min_s: float = Field(default=DEFAULT_RECONNECT_MIN_S, gt=0.0)
    reconnect_max_s: float = Field(default=DEFAULT_RECONNECT_MAX_S, gt=0.0)

    @model_validator(mode="before")
    @classmethod
    def _named_after_the_camera(cls, data: Any) -> Any:
        # Six agents of one service: each its own health / alive name unless one is set.
        if (
            isinstance(data, dict)
            and data.get("service_name") is None
            and isinstance(data.get("camera"), str)
        ):
            return {**data, "service_name": f"{SERVICE_NAME}-{data['camera']}"}
        return data

    @model_validator(mode="after")
    def _backoff_ordered(self) -> CameraAgentSettings:
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ValueError(
                f"reconnect_max_s ({self.reconnect_max_s:g}) must be >= "
                f"reconnect_min_s ({self.reconnect_min_s:g})"
            )
        return self


class CameraAgentService(Service[CameraAgentSettings]):
    """Publishes one camera's frames, calibration and mounting (see the module docstring)."""

    name = SERVICE_NAME
    settings_class = CameraAgentSettings

    def __init__(self, settings: CameraAgentSettings, vehicle: VehicleConfig) -> None:
        super().__init__(settings, vehicle)
        try:
            self.camera: CameraConfig = vehicle.camera(settings.camera)
        except KeyError:
            ids = ", ".join(cam.id for cam in vehicle.cameras)
            raise ConfigError(
                f"{settings.vehicle}: camera: no camera {settings.camera!r} (the vehicle has {ids})"
            ) from None
        source = settings.source
        self.source_name = source.describe(self.camera.id)
        # A recorded file or folder that is not there is a bad setting, not a camera to wait for.
        if isinstance(source, VideoFileSource) and not Path(self.source_name).is_file():
            raise ConfigError(f"source.path: {self.source_name}: no such video file")
        if isinstance(source, FolderSource) and not Path(self.source_name).is_dir():
            raise ConfigError(f"source.path: {self.source_name}: no such image folder")
        self.frame_id = camera_frame_id(self.camera)
        self.slot = LatestFrame()
        self._lock = threading.Lock()
        self._counters = dict.fromkeys(
            (
                "frames_published",
                "frames_passed_through",
                "frames_wrong_size",
                "encode_errors",
                "static_published",
            ),
            0,
        )
        self._last_wrong_size = ""
        self._capture: Capture | None = None
        self._images: Publisher[CompressedImage] | None = None
        self._calibration: Publisher[CameraCalibration] | None = None
        self._tf: Publisher[FrameTransforms] | None = None

    def _open(self) -> FrameReader:
        settings = self.settings
        timeouts = Timeouts(settings.open_timeout_s, settings.read_timeout_s)
        return open_source(
            settings.source,
            self.camera.id,
            timeouts,
            (self.camera.width, self.camera.height),
            settings.jpeg_passthrough,
        )

    def setup(self, ctx: ServiceContext) -> None:
        vehicle, cam = ctx.vehicle_name, self.camera.id
        # Only images go through the context, so that output_rate_hz is the published frame rate.
        self._images = ctx.publisher(keys.camera_image(vehicle, cam), CompressedImage)
        self._calibration = Publisher(ctx.session, keys.camera_calibration(vehicle, cam), CameraCalibration)
        self._tf = Publisher(ctx.session, keys.tf(vehicle), FrameTransforms)
        ctx.health.watch(self.slot)  # received = frames captured, superseded = frames replaced
        settings = self.settings
        self._capture = Capture(
            self._open,
            self.slot,
            Backoff(settings.reconnect_min_s, settings.reconnect_max_s),
            ctx.health,
            self.source_name,
        )
        _log.info(
            "%s: vehicle %s, camera %s (%dx%d), source %s, JPEG quality %d",
            ctx.service,
            vehicle,
            cam,
            self.camera.width,
            self.camera.height,
            self.source_name,
            settings.jpeg_quality,
        )

    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        assert self._capture is not None, "setup first"
        self._capture.start()
        period_s = 1.0 / self.settings.static_rate_hz
        next_static_s = time.monotonic()
        while not stop.is_set():
            now_s = time.monotonic()
            if now_s >= next_static_s:
                self._publish_static()
                next_static_s = max(next_static_s + period_s, now_s)
            frame = self.slot.wait_newer(min(PUBLISH_POLL_S, max(0.0, next_static_s - now_s)))
            if frame is not None:
                self._publish(ctx, frame)
            elif self._capture.ended.is_set():
                break  # a file or folder without loop: its last frame is out

    def _publish_static(self) -> None:
        assert self._calibration is not None and self._tf is not None
        stamp_ns = now_ns()
        self._calibration.put(camera_calibration(self.camera, stamp_ns))
        self._tf.put(camera_transforms([self.camera], stamp_ns))
        self._count("static_published")

    def _publish(self, ctx: ServiceContext, frame: CapturedFrame) -> None:
        assert self._images is not None
        width, height = frame.size_px
        if (width, height) != (self.camera.width, self.camera.height):
            text = (
                f"{self.source_name}: frame {frame.index} is {width}x{height}, the calibration of "
                f"{self.camera.id} is {self.camera.width}x{self.camera.height}: dropped "
                "(the source or the calibration is wrong)"
            )
            ctx.count_malformed()
            ctx.record_error(text)
            n = self._count("frames_wrong_size")
            with self._lock:
                self._last_wrong_size = text
            if n == 1 or n % LOG_EVERY_N == 0:
                _log.warning("wrong-size frame #%d: %s", n, text)
            return
        if frame.jpeg is not None:
            msg = compressed_image(frame.jpeg, "jpeg", frame.stamp_ns, self.frame_id)
        else:
            assert frame.image is not None, "a frame is decoded or passed through"
            try:
                msg = encode_compressed_image(
                    frame.image, "jpeg", frame.stamp_ns, self.frame_id, self.settings.jpeg_quality
                )
            except (ValueError, cv2.error) as exc:
                ctx.record_error(f"{self.source_name}: frame {frame.index} does not encode: {exc}")
                self._count("encode_errors")
                return
        self._images.put(msg)
        ctx.record_latency(frame.stamp_ns)
        with self._lock:
            self._counters["frames_published"] += 1
            self._counters["frames_passed_through"] += frame.jpeg is not None
            self._last_wrong_size = ""

    def _count(self, name: str) -> int:
        with self._lock:
            self._counters[name] += 1
            return self._counters[name]

    def counters(self) -> Mapping[str, int]:
        with self._lock:
            own = dict(self._counters)
        capture = self._capture.counters() if self._capture is not None else {}
        return {**own, **capture}

    def status(self) -> HealthStatus | None:
        """STARTING before the first frame; DEGRADED while the source is lost or its frames are of the
        wrong size; OK otherwise (the runtime adds DEGRADED for 10 s after any error)."""
        if self._capture is None:
            return None
        connected, failure, retry_s = self._capture.state()
        with self._lock:
            published, wrong_size = self._counters["frames_published"], self._last_wrong_size
        if not connected and failure:
            retry = "" if retry_s is None else f", retrying in {retry_s:.1f} s"
            return HealthStatus(ServiceHealth.STATUS_DEGRADED, f"source lost: {failure}{retry}")
        if wrong_size:
            return HealthStatus(ServiceHealth.STATUS_DEGRADED, wrong_size)
        if published == 0:
            return HealthStatus(ServiceHealth.STATUS_STARTING, f"waiting for frames from {self.source_name}")
        return HealthStatus(ServiceHealth.STATUS_OK)

    def close(self) -> None:
        if self._capture is not None:
            self._capture.stop()
        for publisher in (self._calibration, self._tf):
            if publisher is not None:
                publisher.close()
