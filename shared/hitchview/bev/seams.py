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
# Ring neighbours whose ground axes are at least this far apart (degrees) leave a gap between them
# (cameras missing from the ring): their seam points into it, not along the mean of their axes.
SEAM_GAP_MIN_DEG = 120.0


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
    """One seam between each pair of ring neighbours (eqs. 3.43-3.46), for a ring of >= 3 cameras.

    The seam runs along the mean of the two ground axes (eq. 3.44). Where cameras are missing
    from the ring, neighbours may look SEAM_GAP_MIN_DEG or more apart (say the two side cameras
    when the rear one is missing): then the seam bisects the clockwise turn from the left
    camera's axis to the right one's, into the gap they leave (the mean would be arbitrary there).
    `ring` may be a subset of the cameras' indices.
    """
    seams = []
    gap_cos = math.cos(math.radians(SEAM_GAP_MIN_DEG))
    for k, i in enumerate(ring):
        j = ring[(k + 1) % len(ring)]
        mid = 0.5 * (positions_xy[i] + positions_xy[j])
        if float(axes_xy[i] @ axes_xy[j]) <= gap_cos:
            direction = clockwise_bisector(axes_xy[i], axes_xy[j])
        else:
            mean = 0.5 * (axes_xy[i] + axes_xy[j])
            direction = mean / float(np.linalg.norm(mean))
        seams.append(Seam(i, j, mid, direction))
    return seams


def clockwise_bisector(from_xy: NDArray[np.float64], to_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit vector halfway along the clockwise turn (seen from above) from unit `from_xy` to `to_xy`."""
    a_from = math.atan2(from_xy[1], from_xy[0])
    turn = (a_from - math.atan2(to_xy[1], to_xy[0])) % (2.0 * math.pi)
    a = a_from - 0.5 * turn
    return np.array([math.cos(a), math.sin(a)])


def two_camera_seam(
    i: int, j: int, positions_xy: NDArray[np.float64], axes_xy: NDArray[np.float64]
) -> tuple[Seam, NDArray[np.float64], NDArray[np.float64]]:
    """With only cameras i and j: one seam along the whole line halfway between the points
    RING_LOOKAHEAD_M ahead of them, and the half-plane polygons (4, 2) of i and of j."""
    ahead_i = positions_xy[i] + RING_LOOKAHEAD_M * axes_xy[i]
    ahead_j = positions_xy[j] + RING_LOOKAHEAD_M * axes_xy[j]
    towards_i = ahead_i - ahead_j
    norm = float(np.linalg.norm(towards_i))
    normal = towards_i / norm if norm > 0.0 else np.array([1.0, 0.0])
    # The direction whose left-hand normal points towards i.
    direction = np.array([normal[1], -normal[0]])
    # A seam ray SEAM_RAY_LENGTH_M long, centred on the midpoint (band_polygon spans the same).
    start = 0.5 * (ahead_i + ahead_j) - 0.5 * SEAM_RAY_LENGTH_M * direction
    far = start + SEAM_RAY_LENGTH_M * direction
    side = SEAM_RAY_LENGTH_M * normal
    polygon_i = np.array([start, far, far + side, start + side])
    polygon_j = np.array([start, far, far - side, start - side])
    return Seam(i, j, start, direction), polygon_i, polygon_j


def everywhere_polygon() -> NDArray[np.float64]:
    """(4, 2) bev xy square reaching SEAM_RAY_LENGTH_M around the origin: a lone camera's region."""
    r = SEAM_RAY_LENGTH_M
    return np.array([[r, r], [r, -r], [-r, -r], [-r, r]])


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
