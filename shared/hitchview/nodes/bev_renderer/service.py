"""The bev-renderer as a service of the runtime: every camera's image and the fused orientation in,
the bird's-eye view and its metadata out.

    services/bev-renderer/main.py --settings services/bev-renderer/settings.example.yaml

Inputs: `camera/<cam_id>/image` (foxglove.CompressedImage, latest wins) of every camera of the
vehicle, and `orientation/fused` (hitchview.v1.FusedOrientation). One intake thread per camera
keeps the newest frame as it came, encoded, after checking its stamp and header (format, size,
whole: `encoded_frame`, microseconds); an image that fails is dropped and counted
(`dropped_malformed`), never raised. Frames are decoded only when a render uses them, the new ones
of a render side by side, each at the decode scale the renderer chose for its camera: a renderer
slower than the cameras decodes no frame it skips (six 1080p JPEGs cost more CPU than the render).
Each orientation is kept for `orientation_history_s` behind the newest
(`orientation.OrientationHistory`); one that does not decode is dropped and counted, one of a
filter still INITIALISING is skipped (the schema: not for rendering).

A render is due when every camera of the last render has brought a newer frame (no sooner than
RATE_SLACK of a period after the last render, so at most about `rate_hz`), or when a period has
passed, some camera brought one and no frame came for SETTLE_S (a camera that stopped does not
hold the others back; the rest of a set on its way does not miss the render); it uses the newest
frame of each camera. A frame older than the renderer's `max_age_ms` behind the newest
is stale, as the renderer defines it, and left out. The bodies'
orientation is interpolated on SO(3) to the mean capture stamp of the frames used, extrapolated at
most `max_extrapolation_ms`, else the nearest output is used (counted, DEGRADED). With no
orientation yet the BEV is still rendered, level and straight (plane mode `flat`,
`orientation_stamp_ns` 0, DEGRADED): a driver would rather see a flat BEV than none.

Outputs: `bev/image` (JPEG by default) and `bev/metadata`, both stamped with the capture time of
the oldest frame used (the schema's rule). The render runs on the service's own thread (the
renderer's own worker threads inside) and its decode pool, apart from the health thread and the
intakes; OpenCV releases the GIL while it works. A stop waits for the render in flight (tens of
milliseconds).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
import zenoh
from numpy.typing import NDArray
from pydantic import Field, model_validator

from hitchview.adapters.bev import bev_messages
from hitchview.adapters.fusion import fusion_output
from hitchview.adapters.images import (
    DEFAULT_JPEG_QUALITY,
    JPEG_QUALITY_MAX,
    EncodedFrame,
    ImageFormat,
    decode_image,
    encoded_frame,
    scaled_size,
)
from hitchview.bev.poses import PlaneMode
from hitchview.bev.renderer import BevRenderer, BevSettings
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.poses import BodyPoses
from hitchview.core.vocabulary import NS_PER_MS, NS_PER_S, NS_PER_US
from hitchview.errors import DecodeError
from hitchview.msgs import (
    BevFrameMetadata,
    CompressedImage,
    FusedOrientation,
    ServiceHealth,
)
from hitchview.nodes.bev_renderer.orientation import Orientation, OrientationHistory, OrientationSample
from hitchview.service import HealthStatus, LatestSubscriber, Service, ServiceContext, ServiceSettings
from hitchview.transport import Publisher, Received, keys

__all__ = [
    "DEFAULT_MAX_EXTRAPOLATION_MS",
    "DEFAULT_ORIENTATION_HISTORY_S",
    "DEFAULT_RATE_HZ",
    "SERVICE_NAME",
    "BevRendererService",
    "BevRendererServiceSettings",
    "Frame",
]

_log = logging.getLogger(__name__)

SERVICE_NAME = "bev-renderer"
# The key layout's rate of bev/image: the cameras' 15 Hz.
DEFAULT_RATE_HZ = 15.0
# Orientation outputs kept behind the newest, s: frames are never older than the renderer's
# max_age_ms plus a camera's latency, well inside this.
DEFAULT_ORIENTATION_HISTORY_S = 2.0
# How far the orientation may be carried past the outputs at their rate, ms: two periods of the
# 20 Hz filter; at the articulation's 30 deg/s an error in the rate grows by little over that.
DEFAULT_MAX_EXTRAPOLATION_MS = 100.0
# Intake threads and the render loop wait this long for a frame before looking at the stop again, s.
DECODE_POLL_S = 0.1
# A render waits for every camera's next frame, but comes no sooner than this share of a period
# after the last: cameras faster than rate_hz are rendered at rate_hz, and a frame that arrives a
# little early (the cameras' own jitter) does not wait for the next tick.
RATE_SLACK = 0.8
# Without every camera's next frame, a render a period on still waits until no frame came for this
# long, s: the rest of a set on its way (a sender puts its cameras' frames one after the other)
# joins it, rather than a render of one new frame and five old ones.
SETTLE_S = 0.015
# After images arrived, this long without a rendered frame is DEGRADED, s.
STALE_S = 2.0
# Log the first malformed input or failed render and then one in this many.
LOG_EVERY_N = 100
# The plane mode the metadata names when the BEV was rendered level and straight (no orientation).
FLAT: PlaneMode = "flat"

_D = BevSettings()


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded (BGR, at the renderer's scale) camera frame and its capture stamp."""

    stamp_ns: int
    image: NDArray[np.uint8]


class BevRendererServiceSettings(ServiceSettings):
    """The bev-renderer's settings: the runtime's, its own, and the renderer's that a deployment
    tunes (same names and defaults as `BevSettings`, whose checks run here too)."""

    rate_hz: float = Field(default=DEFAULT_RATE_HZ, gt=0.0)
    image_format: ImageFormat = "jpeg"
    jpeg_quality: int = Field(default=DEFAULT_JPEG_QUALITY, ge=1, le=JPEG_QUALITY_MAX)
    orientation_history_s: float = Field(default=DEFAULT_ORIENTATION_HISTORY_S, ge=0.0)
    max_extrapolation_ms: float = Field(default=DEFAULT_MAX_EXTRAPOLATION_MS, ge=0.0)
    # --- BevSettings ---
    plane_mode: PlaneMode = _D.plane_mode
    auto_tilt_threshold_deg: float = Field(default=_D.auto_tilt_threshold_deg, ge=0.0)
    blend_width_m: float = Field(default=_D.blend_width_m, ge=0.0)
    gain_compensation: bool = _D.gain_compensation
    gain_smoothing: float = Field(default=_D.gain_smoothing, gt=0.0, le=1.0)
    draw_vehicle: bool = _D.draw_vehicle
    worker_threads: int = Field(default=_D.worker_threads, ge=1)
    max_age_ms: float = Field(default=_D.max_age_ms, gt=0.0)
    near_field_m: float = Field(default=_D.near_field_m, ge=0.0)
    decode_scale: int | None = _D.decode_scale

    @model_validator(mode="after")
    def _renderer_accepts(self) -> BevRendererServiceSettings:
        self.bev_settings()  # a ValueError names the field
        return self

    def bev_settings(self) -> BevSettings:
        """The renderer's settings: these fields, the library's defaults for the rest."""
        return BevSettings(
            plane_mode=self.plane_mode,
            auto_tilt_threshold_deg=self.auto_tilt_threshold_deg,
            blend_width_m=self.blend_width_m,
            gain_compensation=self.gain_compensation,
            gain_smoothing=self.gain_smoothing,
            draw_vehicle=self.draw_vehicle,
            worker_threads=self.worker_threads,
            max_age_ms=self.max_age_ms,
            near_field_m=self.near_field_m,
            decode_scale=self.decode_scale,
        )

    @property
    def max_extrapolation_ns(self) -> int:
        return round(self.max_extrapolation_ms * NS_PER_MS)

    @property
    def orientation_history_ns(self) -> int:
        return round(self.orientation_history_s * NS_PER_S)


@dataclass(frozen=True, slots=True)
class Rendered:
    """What one render published, for tests and the status."""

    image: CompressedImage
    metadata: BevFrameMetadata
    orientation: Orientation | None


class BevRendererService(Service[BevRendererServiceSettings]):
    """Renders the BEV from every camera and the fused orientation (see the module docstring)."""

    name = SERVICE_NAME
    settings_class = BevRendererServiceSettings

    def __init__(self, settings: BevRendererServiceSettings, vehicle: VehicleConfig) -> None:
        super().__init__(settings, vehicle)
        self.renderer = BevRenderer(vehicle, settings.bev_settings())
        self.camera_ids = self.renderer.camera_ids
        self.scales = self.renderer.decode_scales
        self.sizes = {
            cam: scaled_size(vehicle.camera(cam).width, vehicle.camera(cam).height, self.scales[cam])
            for cam in self.camera_ids
        }
        self.flat_poses = BodyPoses.from_relative(vehicle, (0.0, 0.0), np.eye(3))
        self.history = OrientationHistory(settings.orientation_history_ns)
        self._lock = threading.Lock()
        # Intake threads put each camera's newest encoded frame here and notify; a render takes them.
        self._arrived = threading.Condition()
        self._pending: dict[str, EncodedFrame] = {}
        self._keys: dict[str, str] = {}
        self._last_used: set[str] = set()
        self._last_tick_s: float | None = None
        self._last_arrival_s = 0.0
        # The newest decoded frame of each camera (the render loop's own).
        self._frames: dict[str, Frame] = {}
        self._decoders = ThreadPoolExecutor(max(len(self.camera_ids), 1), thread_name_prefix="decode")
        self._counters = dict.fromkeys(
            (
                "images_decoded",
                "images_malformed",
                "orientations_received",
                "orientations_malformed",
                "orientations_initialising",
                "renders",
                "renders_without_orientation",
                "renders_orientation_interpolated",
                "renders_orientation_extrapolated",
                "renders_orientation_nearest",
                "renders_with_cameras_missing",
                "ticks_without_new_frames",
                "render_errors",
                # Wall time of each stage of the renders, summed (us): where a frame's time goes.
                "decode_us",
                "render_us",
                "publish_us",
            ),
            0,
        )
        self._first_image_s: float | None = None
        self._last_render_s: float | None = None
        self._last_note = ""
        self._ctx: ServiceContext | None = None
        self._images: dict[str, LatestSubscriber[CompressedImage]] = {}
        self._image_out: Publisher[CompressedImage] | None = None
        self._metadata_out: Publisher[BevFrameMetadata] | None = None

    def setup(self, ctx: ServiceContext) -> None:
        self._ctx = ctx
        for cam in self.camera_ids:
            self._images[cam] = ctx.latest(keys.camera_image(ctx.vehicle_name, cam), CompressedImage)
        ctx.subscribe(keys.orientation_fused(ctx.vehicle_name), FusedOrientation, self._on_orientation)
        # Declared here rather than through ctx: the two puts of one frame count as one output
        # (`published`, output_rate_hz = frames per second).
        self._image_out = Publisher(ctx.session, keys.bev_image(ctx.vehicle_name), CompressedImage)
        self._metadata_out = Publisher(ctx.session, keys.bev_metadata(ctx.vehicle_name), BevFrameMetadata)
        _log.info(
            "%s: vehicle %s, cameras %s (decode scales %s), %s planes at %.1f Hz, max age %.0f ms",
            ctx.service,
            ctx.vehicle_name,
            ", ".join(self.camera_ids),
            ", ".join(str(self.scales[cam]) for cam in self.camera_ids),
            self.settings.plane_mode,
            self.settings.rate_hz,
            self.settings.max_age_ms,
        )

    # --- inputs -------------------------------------------------------------------------------------
    def _on_orientation(self, received: Received[FusedOrientation]) -> None:
        """On a zenoh thread: one filter output into the history; a bad one dropped and counted."""
        try:
            output = fusion_output(received.msg)
        except DecodeError as exc:
            self._drop_malformed(received.key, "orientation", exc)
            return
        if output.status == "initialising":
            self._count("orientations_initialising")
            return
        self._count("orientations_received")
        self.history.add(OrientationSample.of(output))

    def _drop_malformed(self, key: str, what: str, exc: Exception) -> None:
        assert self._ctx is not None, "inputs arrive after setup()"
        self._ctx.count_malformed()
        n = self._count(f"{what}s_malformed")
        if n == 1 or n % LOG_EVERY_N == 0:
            _log.warning("%s: dropped malformed %s #%d: %s", key, what, n, exc)

    def _intake_loop(self, cam: str, done: threading.Event) -> None:
        """Checks each arriving image's header (cheap) and keeps the newest; decoding waits for a
        render that uses it, so a renderer slower than the cameras decodes no frame it skips."""
        subscriber = self._images[cam]
        while not done.is_set():
            received = subscriber.wait_newer(DECODE_POLL_S)
            if received is None:
                continue
            try:
                pending = self.check(cam, received.msg)
            except ValueError as exc:  # input OpenCV could not use: dropped, never raised
                self._drop_malformed(received.key, "image", exc)
                continue
            with self._arrived:
                self._pending[cam] = pending
                self._keys[cam] = received.key
                self._last_arrival_s = time.monotonic()
                self._arrived.notify_all()
            with self._lock:
                if self._first_image_s is None:
                    self._first_image_s = time.monotonic()

    def check(self, cam: str, msg: CompressedImage) -> EncodedFrame:
        """The encoded frame of one received image; ValueError when it is no usable image of `cam`
        by its stamp and header (a frame whose pixels do not decode is caught at its render)."""
        camera = self.vehicle.camera(cam)
        return encoded_frame(msg, camera.width, camera.height, cam)

    def decode(self, cam: str, pending: EncodedFrame) -> Frame:
        """The frame (BGR at the camera's decode scale); ValueError when its pixels do not decode."""
        image = decode_image(pending.data, self.scales[cam])
        width, height = self.sizes[cam]
        if image.shape != (height, width, 3):
            raise ValueError(
                f"image of {image.shape[1]}x{image.shape[0]} px at 1/{self.scales[cam]}: "
                f"expected {width}x{height} px (camera {cam})"
            )
        return Frame(pending.stamp_ns, image)

    # --- rendering ----------------------------------------------------------------------------------
    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        done = threading.Event()
        intakes = [
            threading.Thread(target=self._intake_loop, args=(cam, done), name=f"intake-{cam}", daemon=True)
            for cam in self.camera_ids
        ]
        for intake in intakes:
            intake.start()
        try:
            while not stop.is_set():
                if self._wait_for_frames(stop):
                    self.tick(ctx)
        finally:
            done.set()
            with self._arrived:
                self._arrived.notify_all()
            for intake in intakes:
                intake.join()

    def _wait_for_frames(self, stop: threading.Event) -> bool:
        """Waits until a render is due: every camera of the last render has a newer frame (at most
        1 / (RATE_SLACK rate_hz) after the last render), or one period passed, some frame is new and
        none came for SETTLE_S (the rest of a set that is on its way is waited for; a camera that
        stopped does not hold the others back). False when stopped meanwhile."""
        period_s = 1.0 / self.settings.rate_hz
        with self._arrived:
            while not stop.is_set():
                now_s = time.monotonic()
                since_s = math.inf if self._last_tick_s is None else now_s - self._last_tick_s
                quiet_s = now_s - self._last_arrival_s
                fresh = set(self._pending)
                complete = fresh >= self._last_used
                if fresh and (
                    (complete and since_s >= RATE_SLACK * period_s)
                    or (since_s >= period_s and quiet_s >= SETTLE_S)
                ):
                    return True
                if not fresh:
                    wait_s = DECODE_POLL_S
                elif complete:
                    wait_s = RATE_SLACK * period_s - since_s
                else:
                    wait_s = max(period_s - since_s, SETTLE_S - quiet_s)
                self._arrived.wait(min(max(wait_s, 0.0), DECODE_POLL_S))
        return False

    def tick(self, ctx: ServiceContext) -> Rendered | None:
        """One BEV from the newest frame of each camera, published; None when nothing new came.

        The frames that arrived since the last render are decoded here, side by side (OpenCV
        releases the GIL); the others are the ones decoded before."""
        with self._arrived:
            pending, self._pending = self._pending, {}
            received_keys = dict(self._keys)
            self._last_tick_s = time.monotonic()
        if not pending:
            self._count("ticks_without_new_frames")
            return None
        cams = list(pending)
        decode_start_ns = time.perf_counter_ns()
        results = list(self._decoders.map(self._try_decode, cams, [pending[cam] for cam in cams]))
        self._count("decode_us", (time.perf_counter_ns() - decode_start_ns) // NS_PER_US)
        for cam, result in zip(cams, results, strict=True):
            if isinstance(result, Frame):
                self._frames[cam] = result
                self._count("images_decoded")
            else:
                self._drop_malformed(received_keys.get(cam, cam), "image", result)
        if not self._frames:
            return None
        try:
            return self._render(ctx, dict(self._frames))
        except Exception as exc:  # a bug or an OpenCV failure on one frame set: counted, not fatal
            n = self._count("render_errors")
            ctx.record_error(f"render failed: {exc}")
            if n == 1 or n % LOG_EVERY_N == 0:
                _log.exception("render #%d failed", n)
            return None

    def _try_decode(self, cam: str, pending: EncodedFrame) -> Frame | Exception:
        try:
            return self.decode(cam, pending)
        except (ValueError, cv2.error) as exc:
            return exc

    def _render(self, ctx: ServiceContext, frames: Mapping[str, Frame]) -> Rendered:
        images = {cam: frame.image for cam, frame in frames.items()}
        stamps = {cam: frame.stamp_ns for cam, frame in frames.items()}
        # The renderer's own rule for which frames count (present / stale): the orientation is
        # wanted at the time of those it will use.
        status, _ = self.renderer.camera_status(images, stamps)
        present = {cam for cam, said in status.items() if said == "present"}
        with self._arrived:
            self._last_used = present
        used = [stamps[cam] for cam in present] or list(stamps.values())
        capture_ns = round(sum(used) / len(used))
        orientation = self.history.at(capture_ns, self.settings.max_extrapolation_ns)
        if orientation is None:
            poses, plane_mode, orientation_stamp_ns = self.flat_poses, FLAT, 0
        else:
            poses = orientation.poses(self.vehicle)
            plane_mode, orientation_stamp_ns = self.settings.plane_mode, orientation.stamp_ns
        render_start_ns = time.perf_counter_ns()
        frame = self.renderer.render(images, poses, plane_mode, stamps)
        publish_start_ns = time.perf_counter_ns()
        self._count("render_us", (publish_start_ns - render_start_ns) // NS_PER_US)
        stamp_ns = min(used)  # the schema: the oldest frame used
        image, metadata = bev_messages(
            frame,
            stamp_ns,
            self.vehicle.bev.m_per_px,
            plane_mode,
            camera_stamps_ns=stamps,
            orientation_stamp_ns=orientation_stamp_ns,
            image_format=self.settings.image_format,
            jpeg_quality=self.settings.jpeg_quality,
        )
        assert self._image_out is not None and self._metadata_out is not None, "setup() runs before run()"
        self._image_out.put(image)
        self._metadata_out.put(metadata)
        self._count("publish_us", (time.perf_counter_ns() - publish_start_ns) // NS_PER_US)
        ctx.count_output()
        ctx.record_latency(stamp_ns)
        self._count("renders")
        self._count(
            "renders_without_orientation"
            if orientation is None
            else f"renders_orientation_{orientation.kind}"
        )
        if metadata.cameras_missing:
            self._count("renders_with_cameras_missing")
        with self._lock:
            self._last_render_s = time.monotonic()
            self._last_note = self._note(orientation, list(metadata.cameras_missing))
        return Rendered(image, metadata, orientation)

    def _note(self, orientation: Orientation | None, missing: list[str]) -> str:
        """Why the last frame is less than whole ('' when it is)."""
        notes = []
        if orientation is None:
            notes.append("no orientation/fused: rendered level and straight (flat)")
        elif orientation.kind == "nearest":
            notes.append(f"orientation {orientation.gap_ns / NS_PER_MS:.0f} ms from the frames: nearest used")
        if missing:
            notes.append(f"cameras missing or stale: {', '.join(missing)}")
        return "; ".join(notes)

    # --- health -------------------------------------------------------------------------------------
    def _count(self, name: str, n: int = 1) -> int:
        with self._lock:
            self._counters[name] += n
            return self._counters[name]

    def counters(self) -> Mapping[str, int]:
        with self._lock:
            return dict(self._counters)

    def status(self) -> HealthStatus | None:
        """STARTING before images; DEGRADED after `STALE_S` with images but no render, or while the
        last frame lacked the orientation, used a distant one or missed cameras; else OK."""
        with self._lock:
            first_s, last_s, note = self._first_image_s, self._last_render_s, self._last_note
        if first_s is None:
            return HealthStatus(ServiceHealth.STATUS_STARTING, "waiting for camera images")
        since_s = time.monotonic() - (first_s if last_s is None else last_s)
        if since_s >= STALE_S:
            return HealthStatus(ServiceHealth.STATUS_DEGRADED, f"no BEV rendered for {since_s:.1f} s")
        if last_s is None:
            return HealthStatus(ServiceHealth.STATUS_STARTING, "images arriving, no BEV yet")
        if note:
            return HealthStatus(ServiceHealth.STATUS_DEGRADED, note)
        return HealthStatus(ServiceHealth.STATUS_OK)

    def close(self) -> None:
        for publisher in (self._image_out, self._metadata_out):
            if publisher is not None:
                with contextlib.suppress(zenoh.ZError):
                    publisher.close()
        self._image_out = self._metadata_out = None
        self._decoders.shutdown(wait=True)
        self.renderer.close()
