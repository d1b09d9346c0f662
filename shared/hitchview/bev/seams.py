"""Adaptive seams between adjacent cameras (seed 3.5.5, eqs. 3.43-3.46) and their blend zones.

A seam is a ray in the BEV plane from the midpoint of two adjacent cameras along the mean of their
ground-projected optical axes; it moves with the articulation. Each camera's region is bounded by
its two seams and the polygon through the seams' start points; a band of `blend_width_m` around each
seam is feather-blended (eq. 3.47), everywhere else a pixel comes from one camera.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

# Seam rays and region polygons reach this far: well past any BEV grid (cv2.fillPoly clips).
SEAM_RAY_LENGTH_M = 200.0
# How far ahead of a camera the default ring order looks when sorting cameras around the vehicle.
RING_LOOKAHEAD_M = 3.0


@dataclass(frozen=True)
class Seam:
    """Between ring neighbours `left_index` and `right_index` (ring order is clockwise from above)."""

    left_index: int
    right_index: int
    start_xy: NDArray[np.float64]
    direction_xy: NDArray[np.float64]

    @property
    def normal_xy(self) -> NDArray[np.float64]:
        """Unit normal pointing towards the `left_index` camera's side (counter-clockwise)."""
        d = self.direction_xy
        return np.array([-d[1], d[0]])


def default_ring(positions_xy: NDArray[np.float64], axes_xy: NDArray[np.float64]) -> list[int]:
    """Camera indices clockwise as seen from above, starting with the most forward-looking camera.

    Sorted by the bearing, from the cameras' centroid, of a point `RING_LOOKAHEAD_M` along each
    camera's ground-projected optical axis: this separates cameras that look the same way.
    """
    ahead = positions_xy + RING_LOOKAHEAD_M * axes_xy
    rel = ahead - positions_xy.mean(axis=0)
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    start = int(np.argmax(axes_xy[:, 0]))
    # Clockwise = decreasing bearing, measured from the starting camera.
    offset = np.mod(bearing[start] - bearing, 2.0 * math.pi)
    return [int(i) for i in np.argsort(offset, kind="stable")]


def ground_axis(R_bev_from_camera: NDArray[np.float64]) -> NDArray[np.float64]:
    """The optical axis projected on the level plane, normalised (eq. 3.44 with the xy part)."""
    f = R_bev_from_camera[:2, 2]
    n = float(np.linalg.norm(f))
    return f / n if n > 0.0 else np.array([1.0, 0.0])


def compute_seams(
    ring: Sequence[int], positions_xy: NDArray[np.float64], axes_xy: NDArray[np.float64]
) -> list[Seam]:
    """One seam between each pair of ring neighbours (eqs. 3.43-3.46)."""
    seams = []
    for k, i in enumerate(ring):
        j = ring[(k + 1) % len(ring)]
        mid = 0.5 * (positions_xy[i] + positions_xy[j])
        mean = 0.5 * (axes_xy[i] + axes_xy[j])
        norm = float(np.linalg.norm(mean))
        if norm < 1e-9:
            # Opposite axes: fall back to pointing away from the cameras' centroid.
            mean = mid - positions_xy.mean(axis=0)
            norm = float(np.linalg.norm(mean)) or 1.0
        seams.append(Seam(i, j, mid, mean / norm))
    return seams


def region_polygon(before: Seam, after: Seam) -> NDArray[np.float64]:
    """(4, 2) bev xy polygon of the camera between seams `before` (its left) and `after` (its right)."""
    return np.array(
        [
            before.start_xy,
            before.start_xy + SEAM_RAY_LENGTH_M * before.direction_xy,
            after.start_xy + SEAM_RAY_LENGTH_M * after.direction_xy,
            after.start_xy,
        ]
    )


def band_polygon(seam: Seam, width_m: float) -> NDArray[np.float64]:
    """(4, 2) bev xy polygon of the blend zone around a seam ray."""
    half = 0.5 * width_m * seam.normal_xy
    far = seam.start_xy + SEAM_RAY_LENGTH_M * seam.direction_xy
    return np.array([seam.start_xy + half, far + half, far - half, seam.start_xy - half])
