"""What the launcher watches on the bus while the stack runs, for its summary.

A Zenoh client of the stack's router subscribes to the BEV metadata (frame rate, latency from the
cameras' capture to its arrival here: the capture-to-publish latency plus one hop on this host), the
fused orientation (status, articulation), the simulator's truth (the articulation it really had)
and every service's health. The articulation error pairs each fused output with the truth nearest
in time (within TRUTH_MATCH_NS); the simulator publishes its truth at every camera frame.
"""

from __future__ import annotations

import bisect
import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hitchview.adapters.transforms import matrix_from_rotation
from hitchview.core.vocabulary import FRAME_TRACTOR, FRAME_TRAILER, NS_PER_MS
from hitchview.geometry.rotations import matrix_from_quaternion_xyzw, rpy_deg_from_matrix, wrap_deg
from hitchview.msgs import codec
from hitchview.transport import keys
from hitchview.transport.config import client_config, open_session
from hitchview.transport.pubsub import Received, Subscriber

__all__ = ["BevRecord", "StackMonitor"]

# A fused output is compared with the truth within this of its stamp (the sim's frames are 0.1 s apart).
TRUTH_MATCH_NS = 60 * NS_PER_MS
PERCENTILES = (50.0, 99.0)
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


class StackMonitor:
    """Subscribes at construction; `summary()` any time; `close()` at the end."""

    def __init__(self, router: str, vehicle: str) -> None:
        self._lock = threading.Lock()
        self._state = _State()
        self._session = open_session(client_config(router))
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
        with self._lock:
            self._state.health[service] = status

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
            }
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

    def bev_records(self, since_ns: int = 0) -> list[BevRecord]:
        """The BEV metadata received at or after `since_ns` (wall clock), in arrival order."""
        with self._lock:
            return [record for record in self._state.bev_records if record.received_ns >= since_ns]

    def bev_frames_since(self, since_ns: int) -> int:
        with self._lock:
            return sum(1 for t in self._state.bev_received_ns if t >= since_ns)

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.close()
        self._session.close()


def _rate(stamps_ns: list[int]) -> float | None:
    if len(stamps_ns) < 2:
        return None
    return round((len(stamps_ns) - 1) * 1e9 / (stamps_ns[-1] - stamps_ns[0]), 2)


def _percentile(values: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(values, q)), 1) if len(values) else None


def _rms(values: np.ndarray) -> float | None:
    return round(float(math.sqrt(np.mean(values**2))), 3) if len(values) else None
