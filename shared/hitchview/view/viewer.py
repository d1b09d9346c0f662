"""The live view: the stack's keys, subscribed over Zenoh, logged to Rerun (saved as `.rrd` or served).

    viewer = Viewer(session, vehicle, settings, SaveTarget(Path("drive.rrd")))
    ...
    viewer.close()  # flushes and closes the file

The only module of the project that imports rerun (the `view` extra); `hitchview.view.require_rerun`
turns its absence into a one-line error. What it logs where: `hitchview.view.layout`.

Threads: zenoh's callbacks decode the protobuf, apply the rate limits (`ViewSettings`, in stamp time)
and hand on what passes: time-series samples into per-entity buffers, images into one bounded
queue, poses and status changes into another that goes first (when one is full its oldest item
is dropped and counted: a slow viewer skips frames, it never queues them). One logging thread
decodes the images at their reduced scale, re-encodes them as small JPEGs, logs them and the
poses, and sends the buffered series as columns every
`scalar_flush_s` (one call per entity instead of one per sample). Memory is bounded by the
queues (`queue_depth` each), the buffers (SCALAR_BUFFER_MAX_ROWS each), rerun's batcher and, when
serving, the gRPC server's `server_memory_limit`; with `--save` the file grows, the process does
not (see `rrd_footer`).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import zenoh

from hitchview.adapters.fusion import poses_from_fused_orientation
from hitchview.adapters.images import decode_image, encode_jpeg
from hitchview.adapters.imu import sample_from_orientation
from hitchview.adapters.transforms import matrix_from_rotation
from hitchview.config.vehicle import CameraConfig, VehicleConfig
from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import BODIES, NS_PER_MS, BodyName
from hitchview.errors import DecodeError
from hitchview.geometry.rotations import (
    matrix_from_rpy_deg,
    quaternion_xyzw_from_matrix,
    relative_rotation,
    rpy_deg_from_matrix,
)
from hitchview.msgs import (
    ArticulationEstimate,
    CompressedImage,
    FusedOrientation,
    ImuOrientation,
    ns_from_timestamp,
)
from hitchview.transport import keys
from hitchview.transport.pubsub import Received, Subscriber
from hitchview.view import layout
from hitchview.view.limits import StampRateLimiter, period_ns
from hitchview.view.settings import ViewSettings

__all__ = ["APPLICATION_ID", "SaveTarget", "ServeTarget", "Viewer", "blueprint"]

_log = logging.getLogger(__name__)

APPLICATION_ID: Final = "hitchview"
JPEG_MEDIA_TYPE: Final = "image/jpeg"
# The rate limiter's entity for both bodies' poses (one FusedOrientation gives both).
POSES_ENTITY: Final = "world/poses"
# A time series holds at most this many samples between two sends (the oldest are dropped,
# counted): ten seconds of a 100 Hz IMU replayed at 10x, well above one `scalar_flush_s`.
SCALAR_BUFFER_MAX_ROWS: Final = 10_000
# The IMU articulation pairs a trailer sample with the newest tractor sample within this.
IMU_PAIR_MAX_SKEW_NS: Final = 50 * NS_PER_MS
# How long close() waits for the logging thread, s.
JOIN_TIMEOUT_S: Final = 5.0
# The visible window of the plots in the default layout, s before the time cursor.
PLOT_WINDOW_S: Final = 60.0
VISUAL_COLOR: Final = (230, 30, 30)
FUSED_COLOR: Final = (30, 30, 30)
IMU_COLOR: Final = (120, 170, 240)
BIAS_COLOR: Final = (40, 160, 60)
ANGLE_COLORS: Final = {"roll": (200, 60, 60), "pitch": (60, 160, 60), "yaw": (60, 90, 220)}
VISUAL_MARKER_SIZE: Final = 3.0
_IMAGE_KINDS: Final = ("camera", "bev")
_FUSION_STATUS: Final = {
    FusedOrientation.STATUS_OK: "ok",
    FusedOrientation.STATUS_DEGRADED: "degraded",
    FusedOrientation.STATUS_STALE: "stale",
    FusedOrientation.STATUS_INITIALISING: "initialising",
}


@dataclass(frozen=True)
class SaveTarget:
    """Write the view into an `.rrd` file (overwritten if it exists)."""

    path: Path


@dataclass(frozen=True)
class ServeTarget:
    """Serve the view: rerun's gRPC server (`grpc_port`) and the web viewer of the wheel (`web_port`).

    None: rerun's defaults (9876, 9090). web_port 0 with serve_web False serves gRPC only (a native
    viewer connects with `rerun rerun+http://HOST:PORT/proxy`).
    """

    grpc_port: int | None = None
    web_port: int | None = None
    serve_web: bool = True


def _stamp(ns: int) -> np.datetime64:
    return np.datetime64(int(ns), "ns")


def blueprint(vehicle: VehicleConfig) -> rrb.Blueprint:
    """The default layout: 3D bodies and the BEV, the six cameras, and the seed's plots."""
    window = rrb.VisibleTimeRange(
        layout.TIMELINE,
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-PLOT_WINDOW_S),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )

    def plot(name: str, origin: str, contents: list[str] | None = None) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(
            name=name, origin=origin, contents=contents or "$origin/**", time_ranges=[window]
        )

    cameras = [
        rrb.Spatial2DView(name=cam.id, origin=layout.camera_image_entity(cam)) for cam in vehicle.cameras
    ]
    plots = rrb.Tabs(
        plot(
            "articulation yaw (Fig. 4.7)",
            "plots/articulation/yaw",
        ),
        plot(
            "yaw and bias (Fig. 4.1)",
            "plots",
            ["plots/articulation/yaw/**", layout.YAW_BIAS],
        ),
        plot("articulation roll", "plots/articulation/roll"),
        plot("articulation pitch", "plots/articulation/pitch"),
        *(plot(f"{body} IMU", f"plots/{body}") for body in BODIES),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="bodies", origin=layout.WORLD),
                rrb.Spatial2DView(name="BEV", origin=layout.BEV_IMAGE),
            ),
            rrb.Vertical(rrb.Grid(*cameras), plots, row_shares=[1.0, 1.0]),
            column_shares=[1.0, 1.5],
        ),
        collapse_panels=True,
    )


@dataclass
class _Item:
    """A message for the logging thread: what it is, its stamp, and the message."""

    kind: str  # "camera", "bev", "pose", "status"
    stamp_ns: int
    msg: Any
    camera: CameraConfig | None = None


class Viewer:
    """Subscribes to `vehicle`'s keys on `session` and logs them to `target` until `close()`."""

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: VehicleConfig,
        settings: ViewSettings,
        target: SaveTarget | ServeTarget,
    ) -> None:
        self.vehicle = vehicle
        self.settings = settings
        self.target = target
        self.server_uri: str | None = None
        self._cameras = {cam.id: cam for cam in vehicle.cameras}
        self._views = {
            cam.id: layout.camera_view(cam, settings.camera_max_width_px) for cam in vehicle.cameras
        }
        self._bev_scale = layout.decode_scale_for(vehicle.bev.width, settings.bev_max_width_px)
        periods = {layout.camera_image_entity(cam): period_ns(settings.camera_hz) for cam in vehicle.cameras}
        periods[layout.BEV_IMAGE] = period_ns(settings.bev_hz)
        periods[POSES_ENTITY] = period_ns(settings.pose_hz)
        self.limiter = StampRateLimiter(periods, default_period_ns=period_ns(settings.scalar_hz))
        self._lock = threading.Lock()
        self._counters: collections.Counter[str] = collections.Counter()
        self._images: collections.deque[_Item] = collections.deque()
        self._events: collections.deque[_Item] = collections.deque()
        self._ready = threading.Condition()
        self._series: dict[str, collections.deque[tuple[int, float]]] = {}
        self._latest_imu: dict[BodyName, ImuSample] = {}
        self._last_status: str | None = None
        self._stop = threading.Event()

        self.recording = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        self._attach(target)
        self._log_static()
        self._thread = threading.Thread(target=self._run, name="viewer-log", daemon=True)
        self._thread.start()
        v = vehicle.name
        self._subscribers: list[Subscriber[Any]] = [
            Subscriber(session, keys.camera_image(v, keys.WILDCARD), CompressedImage, self._on_camera),
            Subscriber(session, keys.bev_image(v), CompressedImage, self._on_bev),
            Subscriber(session, keys.imu_orientation(v, keys.WILDCARD), ImuOrientation, self._on_imu),
            Subscriber(session, keys.orientation_fused(v), FusedOrientation, self._on_fused),
            Subscriber(session, keys.articulation_visual(v), ArticulationEstimate, self._on_visual),
        ]
        self._closed = False

    # --- sinks and static data ----------------------------------------------------------------------
    def _attach(self, target: SaveTarget | ServeTarget) -> None:
        layout_blueprint = blueprint(self.vehicle)
        if isinstance(target, SaveTarget):
            target.path.parent.mkdir(parents=True, exist_ok=True)
            self.recording.save(
                target.path, default_blueprint=layout_blueprint, write_footer=self.settings.rrd_footer
            )
            return
        self.server_uri = self.recording.serve_grpc(
            grpc_port=target.grpc_port,
            default_blueprint=layout_blueprint,
            server_memory_limit=self.settings.server_memory_limit,
        )
        if target.serve_web:
            rr.serve_web_viewer(web_port=target.web_port, open_browser=False, connect_to=self.server_uri)

    def _log_static(self) -> None:
        rec = self.recording
        rec.log(layout.WORLD, rr.ViewCoordinates.FLU, static=True)
        for body in BODIES:
            box = layout.body_box(self.vehicle, body)
            rec.log(
                layout.body_box_entity(body),
                rr.Boxes3D(
                    centers=[box.center_m],
                    sizes=[box.size_m],
                    colors=[layout.BODY_COLORS[body]],
                    labels=[body],
                ),
                static=True,
            )
        for cam in self.vehicle.cameras:
            view = self._views[cam.id]
            rec.log(
                layout.camera_entity(cam),
                rr.Transform3D(translation=cam.position_m, mat3x3=cam.R_body_from_camera),
                static=True,
            )
            rec.log(
                layout.camera_image_entity(cam),
                rr.Pinhole(
                    image_from_camera=view.image_from_camera,
                    resolution=[view.width_px, view.height_px],
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=self.settings.frustum_depth_m,
                ),
                static=True,
            )
        for body in BODIES:
            for angle in layout.ANGLES:
                rec.log(
                    layout.body_series(body, angle),
                    rr.SeriesLines(names=[f"{body} {angle}"], colors=[ANGLE_COLORS[angle]]),
                    static=True,
                )
        for angle in layout.ANGLES:
            rec.log(
                layout.articulation_series(angle, layout.FUSED),
                rr.SeriesLines(names=[f"fused {angle}"], colors=[FUSED_COLOR]),
                static=True,
            )
            rec.log(
                layout.articulation_series(angle, layout.IMU),
                rr.SeriesLines(names=[f"IMU {angle}"], colors=[IMU_COLOR]),
                static=True,
            )
            rec.log(
                layout.articulation_series(angle, layout.VISUAL),
                rr.SeriesPoints(
                    names=[f"visual {angle}"],
                    colors=[VISUAL_COLOR],
                    markers=["circle"],
                    marker_sizes=[VISUAL_MARKER_SIZE],
                ),
                static=True,
            )
        rec.log(layout.YAW_BIAS, rr.SeriesLines(names=["yaw bias"], colors=[BIAS_COLOR]), static=True)
        rec.log(layout.VISUAL_CONFIDENCE, rr.SeriesPoints(names=["visual confidence"]), static=True)

    # --- zenoh callbacks (cheap: rate limit, then buffer or queue) ----------------------------------
    def _count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._counters[name] += n

    def _enqueue(self, item: _Item) -> None:
        # Images wait in one queue, poses and status changes in another that the logging thread
        # empties first: a burst of images it cannot decode in time never holds back the boxes.
        queue = self._images if item.kind in _IMAGE_KINDS else self._events
        with self._ready:
            if len(queue) >= self.settings.queue_depth:
                dropped = queue.popleft()
                self._count(f"{dropped.kind}_dropped_queue")
            queue.append(item)
            self._ready.notify()

    def _scalar(self, entity: str, stamp_ns: int, value: float) -> None:
        if not self.limiter.admit(entity, stamp_ns):
            return
        with self._lock:
            buffer = self._series.get(entity)
            if buffer is None:
                buffer = self._series[entity] = collections.deque(maxlen=SCALAR_BUFFER_MAX_ROWS)
            if len(buffer) == buffer.maxlen:
                self._counters["scalars_dropped_buffer"] += 1
            buffer.append((stamp_ns, float(value)))

    def _on_camera(self, received: Received[CompressedImage]) -> None:
        cam_id = received.key.split("/")[3]  # hitchview/<vehicle>/camera/<cam_id>/image
        camera = self._cameras.get(cam_id)
        if camera is None:
            self._count("camera_unknown")
            return
        stamp_ns = ns_from_timestamp(received.msg.timestamp)
        if self.limiter.admit(layout.camera_image_entity(camera), stamp_ns):
            self._enqueue(_Item("camera", stamp_ns, received.msg, camera))

    def _on_bev(self, received: Received[CompressedImage]) -> None:
        stamp_ns = ns_from_timestamp(received.msg.timestamp)
        if self.limiter.admit(layout.BEV_IMAGE, stamp_ns):
            self._enqueue(_Item("bev", stamp_ns, received.msg))

    def _on_imu(self, received: Received[ImuOrientation]) -> None:
        body = received.key.split("/")[3]  # hitchview/<vehicle>/imu/<body>/orientation
        sample = sample_from_orientation(received.msg)
        if body not in BODIES or sample is None:
            self._count("imu_invalid")
            return
        rpy_deg = (sample.roll_deg, sample.pitch_deg, sample.yaw_deg)
        for angle, value in zip(layout.ANGLES, rpy_deg, strict=True):
            self._scalar(layout.body_series(body, angle), sample.stamp_ns, value)
        with self._lock:
            self._latest_imu[body] = sample
            tractor = self._latest_imu.get("tractor")
        if (
            body == "trailer"
            and tractor is not None
            and abs(sample.stamp_ns - tractor.stamp_ns) <= IMU_PAIR_MAX_SKEW_NS
        ):
            R_tractor_from_trailer = relative_rotation(
                matrix_from_rpy_deg(tractor.roll_deg, tractor.pitch_deg, tractor.yaw_deg),
                matrix_from_rpy_deg(*rpy_deg),
            )
            relative_deg = rpy_deg_from_matrix(R_tractor_from_trailer)
            for angle, value in zip(layout.ANGLES, relative_deg, strict=True):
                self._scalar(layout.articulation_series(angle, layout.IMU), sample.stamp_ns, value)

    def _on_fused(self, received: Received[FusedOrientation]) -> None:
        msg = received.msg
        try:
            relative_deg = rpy_deg_from_matrix(matrix_from_rotation(msg.relative))
        except DecodeError:
            self._count("fused_invalid")
            return
        for angle, value in zip(layout.ANGLES, relative_deg, strict=True):
            self._scalar(layout.articulation_series(angle, layout.FUSED), msg.stamp_ns, value)
        self._scalar(layout.YAW_BIAS, msg.stamp_ns, msg.yaw_bias_deg)
        status = _FUSION_STATUS.get(msg.status, f"unknown ({msg.status})")
        with self._lock:
            changed, self._last_status = status != self._last_status, status
        if changed:
            self._enqueue(_Item("status", msg.stamp_ns, status))
        if self.limiter.admit(POSES_ENTITY, msg.stamp_ns):
            self._enqueue(_Item("pose", msg.stamp_ns, msg))

    def _on_visual(self, received: Received[ArticulationEstimate]) -> None:
        msg = received.msg
        try:
            relative_deg = rpy_deg_from_matrix(matrix_from_rotation(msg.rotation))
        except DecodeError:
            self._count("visual_invalid")
            return
        for angle, value in zip(layout.ANGLES, relative_deg, strict=True):
            self._scalar(layout.articulation_series(angle, layout.VISUAL), msg.stamp_ns, value)
        self._scalar(layout.VISUAL_CONFIDENCE, msg.stamp_ns, msg.confidence)

    # --- the logging thread -------------------------------------------------------------------------
    def _run(self) -> None:
        next_flush_s = time.monotonic() + self.settings.scalar_flush_s
        handlers: dict[str, Callable[[_Item], None]] = {
            "camera": self._log_camera,
            "bev": self._log_bev,
            "pose": self._log_pose,
            "status": self._log_status,
        }
        while True:
            with self._ready:
                timeout_s = max(0.0, next_flush_s - time.monotonic())
                self._ready.wait_for(
                    lambda: bool(self._events or self._images) or self._stop.is_set(), timeout=timeout_s
                )
                queue = self._events or self._images
                item = queue.popleft() if queue else None
            if item is not None:
                try:
                    handlers[item.kind](item)
                except Exception:  # one bad message must not end the view
                    self._count(f"{item.kind}_errors")
                    _log.exception("viewer: cannot log a %s message", item.kind)
            if time.monotonic() >= next_flush_s:
                self._flush_series()
                next_flush_s = time.monotonic() + self.settings.scalar_flush_s
            if item is None and self._stop.is_set():
                break
        self._flush_series()

    def _small_jpeg(self, msg: CompressedImage, scale: int) -> bytes:
        # Re-encoded even at full scale: the cameras' quality-90 frames would make an hour's file
        # several times larger for no difference a viewer shows.
        image = decode_image(msg.data, scale)
        return encode_jpeg(image, self.settings.jpeg_quality)

    def _log_image(self, entity: str, item: _Item, scale: int) -> None:
        try:
            jpeg = self._small_jpeg(item.msg, scale)
        except ValueError:
            self._count(f"{item.kind}_undecodable")
            return
        self.recording.set_time(layout.TIMELINE, timestamp=_stamp(item.stamp_ns))
        self.recording.log(entity, rr.EncodedImage(contents=jpeg, media_type=JPEG_MEDIA_TYPE))
        self._count(f"{item.kind}_logged")

    def _log_camera(self, item: _Item) -> None:
        assert item.camera is not None
        self._log_image(layout.camera_image_entity(item.camera), item, self._views[item.camera.id].scale)

    def _log_bev(self, item: _Item) -> None:
        self._log_image(layout.BEV_IMAGE, item, self._bev_scale)

    def _log_pose(self, item: _Item) -> None:
        try:
            poses = poses_from_fused_orientation(self.vehicle, item.msg)
        except DecodeError:
            self._count("pose_invalid")
            return
        self.recording.set_time(layout.TIMELINE, timestamp=_stamp(item.stamp_ns))
        for body in BODIES:
            T_bev_from_body = poses.T_bev_from(body)
            self.recording.log(
                layout.body_entity(body),
                rr.Transform3D(
                    translation=T_bev_from_body[:3, 3],
                    quaternion=rr.Quaternion(xyzw=quaternion_xyzw_from_matrix(T_bev_from_body[:3, :3])),
                ),
            )
        self._count("pose_logged")

    def _log_status(self, item: _Item) -> None:
        self.recording.set_time(layout.TIMELINE, timestamp=_stamp(item.stamp_ns))
        self.recording.log(layout.FUSION_LOG, rr.TextLog(f"fusion status: {item.msg}"))

    def _flush_series(self) -> None:
        with self._lock:
            batches = {entity: list(rows) for entity, rows in self._series.items() if rows}
            for entity in batches:
                self._series[entity].clear()
        for entity, rows in batches.items():
            stamps_ns = np.fromiter((row[0] for row in rows), np.int64, len(rows))
            values = np.fromiter((row[1] for row in rows), np.float64, len(rows))
            self.recording.send_columns(
                entity,
                indexes=[rr.TimeColumn(layout.TIMELINE, timestamp=stamps_ns.astype("datetime64[ns]"))],
                columns=rr.Scalars.columns(scalars=values),
            )
            self._count("scalars_logged", len(rows))

    # --- results ------------------------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        """Logged / dropped counts: per kind, the rate limits' drops, the subscribers' malformed samples."""
        with self._lock:
            out = dict(self._counters)
        counts = self.limiter.counts()
        out["rate_admitted"] = sum(c.admitted for c in counts.values())
        out["rate_dropped"] = sum(c.dropped for c in counts.values())
        for cam in self.vehicle.cameras:
            entity = layout.camera_image_entity(cam)
            if entity in counts:
                out[f"{cam.id}_rate_dropped"] = counts[entity].dropped
        if layout.BEV_IMAGE in counts:
            out["bev_rate_dropped"] = counts[layout.BEV_IMAGE].dropped
        if POSES_ENTITY in counts:
            out["pose_rate_dropped"] = counts[POSES_ENTITY].dropped
        out["received"] = sum(s.received for s in self._subscribers)
        out["dropped_malformed"] = sum(
            s.dropped_malformed + s.dropped_wrong_schema for s in self._subscribers
        )
        return out

    def close(self) -> None:
        """Stop subscribing, log what is queued, flush, and close the file or the server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for subscriber in self._subscribers:
            subscriber.close()
        self._stop.set()
        with self._ready:
            self._ready.notify_all()
        self._thread.join(JOIN_TIMEOUT_S)
        self.recording.flush()
        self.recording.disconnect()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
