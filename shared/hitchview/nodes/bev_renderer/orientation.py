"""The fused orientation at the frames' capture time: a short history of FusedOrientation, interpolated.

The renderer's frames were captured some tens of milliseconds before the newest filter output
(camera latency), and the trailer swings up to ~30 deg/s: at 20 Hz the newest output may be 1.5 deg
off the frames' time. So each body's rotation is interpolated on SO(3) between the two outputs that
bracket the frames' stamp; beyond the newest (or before the oldest) output it is extrapolated at the
rate of the last (first) two, at most `max_extrapolation_ns`; further away the nearest output is
used as it is, and the result says so (`kind`, `gap_ns`).
"""

from __future__ import annotations

import bisect
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import VehicleConfig
from hitchview.core.poses import BodyPoses
from hitchview.fusion.filter import FusionOutput
from hitchview.geometry.rotations import rpy_from_matrix, so3_exp, so3_log

__all__ = [
    "MAX_HISTORY_SAMPLES",
    "Orientation",
    "OrientationHistory",
    "OrientationKind",
    "OrientationSample",
    "orientation_at",
    "slerp",
]

Matrix = NDArray[np.float64]
# How the rotations of an Orientation were found.
OrientationKind = Literal["interpolated", "extrapolated", "nearest"]
# A bound on the samples kept whatever their rate (2 s at 20 Hz is 40): memory stays small if a
# filter publishes far faster than expected.
MAX_HISTORY_SAMPLES = 400


@dataclass(frozen=True, slots=True)
class OrientationSample:
    """One filter output: the tractor's roll/pitch in `bev` and the articulation, at stamp_ns."""

    stamp_ns: int
    R_bev_from_tractor: Matrix
    R_tractor_from_trailer: Matrix

    @classmethod
    def of(cls, output: FusionOutput) -> OrientationSample:
        return cls(output.stamp_ns, output.R_bev_from_tractor, output.R_tractor_from_trailer)


@dataclass(frozen=True, slots=True)
class Orientation:
    """The bodies' rotations the BEV uses.

    stamp_ns: the time they stand for (the target for interpolated / extrapolated, the sample's own
    stamp for nearest); gap_ns: |target - the nearest sample's stamp| (0 when interpolated).
    """

    stamp_ns: int
    R_bev_from_tractor: Matrix
    R_tractor_from_trailer: Matrix
    kind: OrientationKind
    gap_ns: int

    def poses(self, vehicle: VehicleConfig) -> BodyPoses:
        """The bodies' poses in `bev`: the tractor's roll and pitch (yaw 0 in `bev`), the articulation."""
        roll_rad, pitch_rad, _ = rpy_from_matrix(self.R_bev_from_tractor)
        return BodyPoses.from_relative(vehicle, (roll_rad, pitch_rad), self.R_tractor_from_trailer)


def slerp(R_a: Matrix, R_b: Matrix, fraction: float) -> Matrix:
    """The rotation `fraction` of the way from R_a to R_b along the geodesic (0: R_a, 1: R_b).

    Outside [0, 1] it extrapolates at the same angular rate."""
    return R_a @ so3_exp(fraction * so3_log(R_a.T @ R_b))


def _between(a: OrientationSample, b: OrientationSample, stamp_ns: int) -> tuple[Matrix, Matrix]:
    fraction = (stamp_ns - a.stamp_ns) / (b.stamp_ns - a.stamp_ns)
    return (
        slerp(a.R_bev_from_tractor, b.R_bev_from_tractor, fraction),
        slerp(a.R_tractor_from_trailer, b.R_tractor_from_trailer, fraction),
    )


def orientation_at(
    samples: Sequence[OrientationSample], stamp_ns: int, max_extrapolation_ns: int
) -> Orientation | None:
    """The orientation at `stamp_ns` from samples sorted by strictly increasing stamp; None if none.

    Interpolated between the two samples around it; extrapolated from the two nearest when it lies
    at most `max_extrapolation_ns` outside them; else the nearest sample as it is."""
    if not samples:
        return None
    first, last = samples[0], samples[-1]
    if first.stamp_ns <= stamp_ns <= last.stamp_ns:
        stamps = [s.stamp_ns for s in samples]
        i = bisect.bisect_left(stamps, stamp_ns)
        if stamps[i] == stamp_ns:
            s = samples[i]
            return Orientation(stamp_ns, s.R_bev_from_tractor, s.R_tractor_from_trailer, "interpolated", 0)
        R_tractor, R_relative = _between(samples[i - 1], samples[i], stamp_ns)
        return Orientation(stamp_ns, R_tractor, R_relative, "interpolated", 0)
    after = stamp_ns > last.stamp_ns
    nearest = last if after else first
    gap_ns = abs(stamp_ns - nearest.stamp_ns)
    if len(samples) >= 2 and gap_ns <= max_extrapolation_ns:
        a, b = (samples[-2], last) if after else (first, samples[1])
        R_tractor, R_relative = _between(a, b, stamp_ns)
        return Orientation(stamp_ns, R_tractor, R_relative, "extrapolated", gap_ns)
    return Orientation(
        nearest.stamp_ns, nearest.R_bev_from_tractor, nearest.R_tractor_from_trailer, "nearest", gap_ns
    )


class OrientationHistory:
    """The samples of the last `history_ns` before the newest one, sorted by stamp (thread-safe:
    the subscription adds, the render loop asks)."""

    def __init__(self, history_ns: int, max_samples: int = MAX_HISTORY_SAMPLES) -> None:
        if history_ns < 0:
            raise ValueError(f"history_ns: expected >= 0, got {history_ns}")
        self.history_ns = history_ns
        self.max_samples = max_samples
        self._lock = threading.Lock()
        self._samples: list[OrientationSample] = []

    def add(self, sample: OrientationSample) -> None:
        """Insert by stamp (a late or repeated output replaces the one of the same stamp)."""
        with self._lock:
            stamps = [s.stamp_ns for s in self._samples]
            i = bisect.bisect_left(stamps, sample.stamp_ns)
            if i < len(stamps) and stamps[i] == sample.stamp_ns:
                self._samples[i] = sample
            else:
                self._samples.insert(i, sample)
            oldest_ns = self._samples[-1].stamp_ns - self.history_ns
            keep = [s for s in self._samples if s.stamp_ns >= oldest_ns]
            self._samples = keep[-self.max_samples :]

    def samples(self) -> list[OrientationSample]:
        with self._lock:
            return list(self._samples)

    def __len__(self) -> int:
        with self._lock:
            return len(self._samples)

    def at(self, stamp_ns: int, max_extrapolation_ns: int) -> Orientation | None:
        """`orientation_at` over the samples kept."""
        return orientation_at(self.samples(), stamp_ns, max_extrapolation_ns)
