"""What the launcher watches on the bus while the stack runs, for its summary.

A Zenoh client of the stack's router subscribes to the BEV metadata (frame rate, latency from the
cameras' capture to its arrival here: the capture-to-publish latency plus one hop on this host), the
fused orientation (status, articulation), the simulator's truth (the articulation it really had)
and every service's health. The articulation error pairs each fused output with the truth nearest
in time (within TRUTH_MATCH_NS); the simulator publishes its truth at every camera frame.

On the simulator (`marks` given), the monitor also checks the BEV images themselves, cheaply: at most
one BEV per MARKS_PERIOD_S of capture time (by the BEVs' stamps, so a loaded host does not change
which), one whose metadata says every camera is there with a frame of the BEV's own stamp, and for
which the simulator's truth BEV image (1 Hz) and truth pose of that very stamp
have come. On a thread of its own it searches the world's ground marks near the vehicle (the
vehicle at its true pose) in that BEV (`evaluation.bev_quality.find_marks`, ~0.2 s a frame):
`marks_found_share` is the share of candidate marks found, over all BEVs checked, and
`marks_error_cm_median` the median distance of the found ones from where they truly are.

From the bev-renderer's health counters, `renderer_ms_per_bev` is the wall time per render of each
of its stages (decode, render, publish) over the run (`renderer_stage_ms`).
"""

from __future__ import annotations

import bisect
import collections
import contextlib
import logging
import math
import queue
import threading
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import cv2
import numpy as np

from hitchview.adapters.images import decode_image
from hitchview.adapters.transforms import matrix_from_rotation
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.vocabulary import FRAME_TRACTOR, FRAME_TRAILER, NS_PER_MS, NS_PER_S, US_PER_MS
from hitchview.errors import DecodeError
from hitchview.evaluation.bev_quality import MarksFound, find_marks
from hitchview.geometry.rotations import matrix_from_quaternion_xyzw, rpy_deg_from_matrix, wrap_deg
from hitchview.msgs import codec, ns_from_timestamp
from hitchview.nodes.bev_renderer.service import SERVICE_NAME as BEV_RENDERER
from hitchview.sim.motion import VehiclePose
from hitchview.sim.recording import decode_truth_png, pose_from_truth_transforms
from hitchview.sim.worlds import make_world
from hitchview.transport import keys
from hitchview.transport.config import client_config, open_session
from hitchview.transport.pubsub import Received, Subscriber
from hitchview.transport.security import BusCredentials

__all__ = ["BEV_RENDERER", "RENDERER_STAGES", "BevRecord", "MarksTruth", "StackMonitor", "renderer_stage_ms"]

_log = logging.getLogger(__name__)

# A fused output is compared with the truth within this of its stamp (the sim's frames are 0.1 s apart).
TRUTH_MATCH_NS = 60 * NS_PER_MS
PERCENTILES = (50.0, 99.0)
# At most one BEV's ground marks are searched per this period, s (a search takes ~0.2 s of a core).
MARKS_PERIOD_S = 1.0
# Stamps kept per part while the other parts of a BEV / truth pair come. A BEV arrives up to ~1 s
# after its stamp on a loaded machine; the truth pose (tf at ~16 Hz) and the truth BEV (1 Hz, sent
# right after the cameras' images) of its stamp came before it and must still be there; BEV images
# (up to 15 Hz, ~0.2 MB each) wait only for a truth BEV rendered just after their frames.
MARKS_PENDING_POSES = 128
MARKS_PENDING_TRUTH_BEVS = 8
MARKS_PENDING_BEVS = 16
MARKS_PENDING_COMPLETE = 64
# The marks thread (its name), looking at its stop this often while idle, s.
MARKS_THREAD = "monitor-marks"
MARKS_POLL_S = 0.1
# The bev-renderer's stages, timed by its health counters `<stage>_us`.
RENDERER_STAGES = ("decode", "render", "publish")
# The summary's ground-marks figures (None where not on the simulator or none checked yet).
MARKS_FIGURES = ("marks_frames", "marks_found_share", "marks_error_cm_median", "marks_check_failures")
_FUSION_STATUS = {
    codec.FusedOrientation.STATUS_OK: "ok",
    codec.FusedOrientation.STATUS_DEGRADED: "degraded",
    codec.FusedOrientation.STATUS_STALE: "stale",
    codec.FusedOrientation.STATUS_INITIALISING: "initialising",
}


@dataclass(frozen=True)
class BevRecord:
    """One BEV's metadata as it arrived: when, its stamp (oldest frame used), each used camera's stamp."""

    received_ns: int
    stamp_ns: int
    camera_stamps_ns: dict[str, int]


@dataclass
class _State:
    bev_records: list[BevRecord] = field(default_factory=list)
    bev_received_ns: list[int] = field(default_factory=list)
    bev_latency_ms: list[float] = field(default_factory=list)
    bev_cameras_missing: dict[str, int] = field(default_factory=dict)
    fused: list[tuple[int, float]] = field(default_factory=list)  # (stamp, yaw)
    fusion_status: dict[str, int] = field(default_factory=dict)
    last_fusion_status: str = "none"
    truth_stamps_ns: list[int] = field(default_factory=list)
    truth_yaw_deg: list[float] = field(default_factory=list)
    health: dict[str, str] = field(default_factory=dict)
    # Each service's counters in its newest health report.
    health_counters: dict[str, dict[str, int]] = field(default_factory=dict)


@dataclass(frozen=True)
class MarksTruth:
    """What the ground-marks check knows besides the bus: the simulator's world (`make_world(world,
    seed)`, built on the check's own thread: seconds) and the vehicle."""

    world: str
    vehicle: VehicleConfig
    seed: int = 0


T = TypeVar("T")


class _Recent(Generic[T]):
    """The `size` newest values by stamp (the oldest go first)."""

    def __init__(self, size: int) -> None:
        self._size = size
        self._items: collections.OrderedDict[int, T] = collections.OrderedDict()

    def put(self, stamp_ns: int, value: T) -> None:
        self._items[stamp_ns] = value
        self._items.move_to_end(stamp_ns)
        while len(self._items) > self._size:
            self._items.popitem(last=False)

    def get(self, stamp_ns: int) -> T | None:
        return self._items.get(stamp_ns)

    def drop_until(self, stamp_ns: int) -> None:
        """Forget `stamp_ns` and every older stamp."""
        for stamp in [s for s in self._items if s <= stamp_ns]:
            del self._items[stamp]


@dataclass(frozen=True)
class _MarksJob:
    stamp_ns: int
    pose: VehiclePose
    bev: codec.CompressedImage
    truth: codec.CompressedImage


class _MarksCheck:
    """Pairs BEVs with the simulator's truth of the same stamp and searches their ground marks."""

    def __init__(self, truth: MarksTruth) -> None:
        self._truth = truth
        self._lock = threading.Lock()
        self._bev: _Recent[codec.CompressedImage] = _Recent(MARKS_PENDING_BEVS)
        self._complete: _Recent[bool] = _Recent(MARKS_PENDING_COMPLETE)
        self._truth_bev: _Recent[codec.CompressedImage] = _Recent(MARKS_PENDING_TRUTH_BEVS)
        self._poses: _Recent[VehiclePose] = _Recent(MARKS_PENDING_POSES)
        self._next_stamp_ns = 0
        self._jobs: queue.Queue[_MarksJob] = queue.Queue(maxsize=1)
        self._results: list[MarksFound] = []
        self._checked_ns: list[int] = []
        self._failures = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=MARKS_THREAD, daemon=True)
        self._thread.start()

    # --- the parts, from zenoh's threads ---
    def bev_image(self, msg: codec.CompressedImage) -> None:
        stamp_ns = ns_from_timestamp(msg.timestamp)
        with self._lock:
            self._bev.put(stamp_ns, msg)
            self._offer(stamp_ns)

    def bev_metadata(self, msg: codec.BevFrameMetadata) -> None:
        every_camera_at_stamp = (
            not msg.cameras_missing
            and not msg.cameras_stale
            and all(stamp_ns == msg.stamp_ns for stamp_ns in msg.camera_stamps_ns.values())
        )
        if every_camera_at_stamp:
            with self._lock:
                self._complete.put(msg.stamp_ns, True)
                self._offer(msg.stamp_ns)

    def truth_bev(self, msg: codec.CompressedImage) -> None:
        stamp_ns = ns_from_timestamp(msg.timestamp)
        with self._lock:
            self._truth_bev.put(stamp_ns, msg)
            self._offer(stamp_ns)

    def truth_pose(self, stamp_ns: int, pose: VehiclePose) -> None:
        with self._lock:
            self._poses.put(stamp_ns, pose)
            self._offer(stamp_ns)

    def _offer(self, stamp_ns: int) -> None:
        """Under the lock: queue the stamp's job when every part is there and one is due."""
        bev, truth, pose = self._bev.get(stamp_ns), self._truth_bev.get(stamp_ns), self._poses.get(stamp_ns)
        if bev is None or truth is None or pose is None or not self._complete.get(stamp_ns):
            return
        if stamp_ns < self._next_stamp_ns:
            return
        try:
            self._jobs.put_nowait(_MarksJob(stamp_ns, pose, bev, truth))
        except queue.Full:  # the last search is still running: this BEV is skipped
            return
        self._next_stamp_ns = stamp_ns + round(MARKS_PERIOD_S * NS_PER_S)
        for recent in (self._bev, self._complete, self._truth_bev, self._poses):
            recent.drop_until(stamp_ns)

    # --- the search, on the thread of its own ---
    def _loop(self) -> None:
        world = make_world(self._truth.world, self._truth.seed)
        while not self._stop.is_set():
            try:
                job = self._jobs.get(timeout=MARKS_POLL_S)
            except queue.Empty:
                continue
            try:
                truth_image, truth_mask = decode_truth_png(job.truth.data)
                rendered = decode_image(job.bev.data)
                found = find_marks(world, self._truth.vehicle, job.pose, rendered, truth_image, truth_mask)
            except (DecodeError, ValueError, cv2.error) as exc:  # a bad image: counted, never raised
                with self._lock:
                    self._failures += 1
                    failures = self._failures
                if failures == 1:
                    _log.warning("ground marks: cannot check a BEV: %s", exc)
                continue
            with self._lock:
                self._results.append(found)
                self._checked_ns.append(job.stamp_ns)

    def checked_ns(self) -> list[int]:
        """The stamps of the BEVs checked so far, in order."""
        with self._lock:
            return list(self._checked_ns)

    def summary(self) -> dict[str, Any]:
        with self._lock:
            results = list(self._results)
            failures = self._failures
        candidates = sum(r.candidates for r in results)
        errors = np.concatenate([r.errors_cm for r in results]) if results else np.array([])
        return {
            "marks_frames": len(results),
            "marks_found_share": round(len(errors) / candidates, 3) if candidates else None,
            "marks_error_cm_median": round(float(np.median(errors)), 2) if len(errors) else None,
            "marks_check_failures": failures,
        }

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


class StackMonitor:
    """Subscribes at construction; `summary()` any time; `close()` at the end.

    marks: on the simulator, the world and vehicle for the ground-marks check (module docstring).
    credentials: a reader's, for a router with access control on.
    """

    def __init__(
        self,
        router: str,
        vehicle: str,
        marks: MarksTruth | None = None,
        credentials: BusCredentials | None = None,
    ) -> None:
        self._lock = threading.Lock()
        self._state = _State()
        # First: ZError while the router starts.
        self._session = open_session(client_config(router, credentials=credentials))
        # Its thread (the world, then the searches) only once connected: the launcher retries.
        self._marks = None if marks is None else _MarksCheck(marks)
        self._subscribers: list[Subscriber[Any]] = [
            Subscriber(self._session, keys.bev_metadata(vehicle), codec.BevFrameMetadata, self._on_bev),
            Subscriber(
                self._session, keys.orientation_fused(vehicle), codec.FusedOrientation, self._on_fused
            ),
            Subscriber(self._session, keys.truth_tf(vehicle), codec.FrameTransforms, self._on_truth),
            Subscriber(
                self._session, keys.health(vehicle, keys.WILDCARD), codec.ServiceHealth, self._on_health
            ),
        ]
        if self._marks is not None:
            self._subscribers += [
                Subscriber(self._session, keys.bev_image(vehicle), codec.CompressedImage, self._on_bev_image),
                Subscriber(
                    self._session, keys.truth_bev_image(vehicle), codec.CompressedImage, self._on_truth_bev
                ),
            ]

    def _on_bev_image(self, received: Received[codec.CompressedImage]) -> None:
        if self._marks is not None:
            self._marks.bev_image(received.msg)

    def _on_truth_bev(self, received: Received[codec.CompressedImage]) -> None:
        if self._marks is not None:
            self._marks.truth_bev(received.msg)

    def _on_bev(self, received: Received[codec.BevFrameMetadata]) -> None:
        msg = received.msg
        with self._lock:
            self._state.bev_received_ns.append(received.received_ns)
            self._state.bev_records.append(
                BevRecord(received.received_ns, msg.stamp_ns, dict(msg.camera_stamps_ns))
            )
            self._state.bev_latency_ms.append((received.received_ns - msg.stamp_ns) / NS_PER_MS)
            for cam in msg.cameras_missing:
                self._state.bev_cameras_missing[cam] = self._state.bev_cameras_missing.get(cam, 0) + 1
        if self._marks is not None:
            self._marks.bev_metadata(msg)

    def _on_fused(self, received: Received[codec.FusedOrientation]) -> None:
        msg = received.msg
        status = _FUSION_STATUS.get(msg.status, "unspecified")
        with self._lock:
            state = self._state
            state.fusion_status[status] = state.fusion_status.get(status, 0) + 1
            state.last_fusion_status = status
            if msg.status != codec.FusedOrientation.STATUS_INITIALISING:
                yaw = rpy_deg_from_matrix(matrix_from_rotation(msg.relative))[2]
                state.fused.append((msg.stamp_ns, yaw))

    def _on_truth(self, received: Received[codec.FrameTransforms]) -> None:
        if self._marks is not None:
            # Not the simulator's whole chain: no pose for the marks, still the articulation below.
            with contextlib.suppress(DecodeError):
                self._marks.truth_pose(*pose_from_truth_transforms(received.msg))
        for transform in received.msg.transforms:
            if transform.parent_frame_id == FRAME_TRACTOR and transform.child_frame_id == FRAME_TRAILER:
                q = transform.rotation
                yaw = rpy_deg_from_matrix(matrix_from_quaternion_xyzw(q.x, q.y, q.z, q.w))[2]
                stamp_ns = transform.timestamp.seconds * 1_000_000_000 + transform.timestamp.nanos
                with self._lock:
                    index = bisect.bisect(self._state.truth_stamps_ns, stamp_ns)
                    self._state.truth_stamps_ns.insert(index, stamp_ns)
                    self._state.truth_yaw_deg.insert(index, yaw)

    def _on_health(self, received: Received[codec.ServiceHealth]) -> None:
        service = received.key.rsplit("/", 1)[-1]
        status = codec.ServiceHealth.Status.Name(received.msg.status).removeprefix("STATUS_").lower()
        counters = dict(received.msg.counters)
        with self._lock:
            self._state.health[service] = status
            self._state.health_counters[service] = counters

    def summary(self, restarts: dict[str, int]) -> dict[str, Any]:
        """The run's figures (see the module docstring); None where nothing arrived."""
        with self._lock:
            state = self._state
            received = list(state.bev_received_ns)
            latencies = np.array(state.bev_latency_ms)
            errors = self._articulation_errors()
            fusion_status = dict(state.fusion_status)
            out: dict[str, Any] = {
                "bev_frames": len(received),
                "bev_fps": _rate(received),
                "latency_ms_p50": _percentile(latencies, PERCENTILES[0]),
                "latency_ms_p99": _percentile(latencies, PERCENTILES[1]),
                "bev_cameras_missing": dict(state.bev_cameras_missing),
                "fusion_status": state.last_fusion_status,
                "fusion_status_counts": fusion_status,
                "articulation_error_rms_deg": _rms(errors),
                "articulation_error_max_deg": round(float(np.max(np.abs(errors))), 3)
                if len(errors)
                else None,
                "articulation_compared": len(errors),
                "health": dict(state.health),
                "restarts": dict(restarts),
                "renderer_ms_per_bev": renderer_stage_ms({}, state.health_counters.get(BEV_RENDERER)),
            }
        marks = self._marks.summary() if self._marks is not None else {}
        out |= {name: marks.get(name) for name in MARKS_FIGURES}
        return out

    def _articulation_errors(self) -> np.ndarray:
        state = self._state
        stamps = state.truth_stamps_ns
        errors = []
        for stamp_ns, yaw in state.fused:
            index = bisect.bisect(stamps, stamp_ns)
            near = [j for j in (index - 1, index) if 0 <= j < len(stamps)]
            best = min(near, key=lambda j: abs(stamps[j] - stamp_ns), default=None)
            if best is not None and abs(stamps[best] - stamp_ns) <= TRUTH_MATCH_NS:
                errors.append(wrap_deg(yaw - state.truth_yaw_deg[best]))
        return np.array(errors)

    def marks_checked_ns(self) -> list[int]:
        """The stamps of the BEVs whose ground marks were searched so far (none off the simulator)."""
        return [] if self._marks is None else self._marks.checked_ns()

    def bev_records(self, since_ns: int = 0) -> list[BevRecord]:
        """The BEV metadata received at or after `since_ns` (wall clock), in arrival order."""
        with self._lock:
            return [record for record in self._state.bev_records if record.received_ns >= since_ns]

    def health_counters(self, service: str) -> dict[str, int] | None:
        """The counters of the service's newest health report (None before its first)."""
        with self._lock:
            counters = self._state.health_counters.get(service)
            return None if counters is None else dict(counters)

    def bev_frames_since(self, since_ns: int) -> int:
        with self._lock:
            return sum(1 for t in self._state.bev_received_ns if t >= since_ns)

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.close()
        self._session.close()
        if self._marks is not None:
            self._marks.close()


def renderer_stage_ms(before: dict[str, int] | None, after: dict[str, int] | None) -> dict[str, float | None]:
    """Per render between two of the bev-renderer's health reports (`before` {}: since its start),
    the wall time (ms) of each stage (its counters `decode_us`, `render_us`, `publish_us`); None
    where a report or a render is missing."""
    out: dict[str, float | None] = dict.fromkeys(RENDERER_STAGES)
    if before is None or after is None:
        return out
    renders = after.get("renders", 0) - before.get("renders", 0)
    if renders <= 0:
        return out
    for stage in RENDERER_STAGES:
        counter = f"{stage}_us"
        if counter in after:
            out[stage] = round((after[counter] - before.get(counter, 0)) / renders / US_PER_MS, 1)
    return out


def _rate(stamps_ns: list[int]) -> float | None:
    if len(stamps_ns) < 2:
        return None
    return round((len(stamps_ns) - 1) * 1e9 / (stamps_ns[-1] - stamps_ns[0]), 2)


def _percentile(values: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(values, q)), 1) if len(values) else None


def _rms(values: np.ndarray) -> float | None:
    return round(float(math.sqrt(np.mean(values**2))), 3) if len(values) else None
