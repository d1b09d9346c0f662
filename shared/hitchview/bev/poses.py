"""Each body's ground plane in the `bev` frame (from `hitchview.core.poses.BodyPoses`) and the plane modes.

flat: one plane for all cameras (the seed's); tilted: each body its own (seed eqs. 3.32-3.42); auto:
the trailer's own only past a relative tilt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from hitchview.core.poses import BodyPoses
from hitchview.core.vocabulary import BodyName

PlaneMode = Literal["flat", "tilted", "auto"]
PLANE_MODES: tuple[PlaneMode, ...] = ("flat", "tilted", "auto")


@dataclass(frozen=True)
class GroundPlane:
    """A body's ground plane in the `bev` frame: points p with normal . (p - origin) = 0, normal up."""

    origin_in_bev: NDArray[np.float64]
    normal_in_bev: NDArray[np.float64]
    body: BodyName

    @classmethod
    def of_body(cls, T_bev_from_body: NDArray[np.float64], body: BodyName) -> GroundPlane:
        """The body's own ground plane: its z = 0 plane (the body origin sits on the ground)."""
        return cls(T_bev_from_body[:3, 3].copy(), T_bev_from_body[:3, 2].copy(), body)

    @property
    def axes_in_bev(self) -> NDArray[np.float64]:
        """(3, 2) an orthonormal in-plane basis: bev x projected onto the plane, and normal x that.

        The seed's homography chain (eqs. 3.36-3.42) does not depend on which basis is used.
        """
        n = self.normal_in_bev
        e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
        e1 /= np.linalg.norm(e1)
        return np.column_stack([e1, np.cross(n, e1)])

    def height_at(self, x_m: NDArray[np.float64], y_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """z (bev) of the plane above each (x, y): the BEV looks straight down along gravity."""
        n, o = self.normal_in_bev, self.origin_in_bev
        return o[2] - (n[0] * (x_m - o[0]) + n[1] * (y_m - o[1])) / n[2]

    def tilt_to(self, other: GroundPlane) -> float:
        """Angle (radians) between the two planes' normals (atan2 of their cross and dot products:
        exact at hundredths of a degree, where acos of the dot is not)."""
        a, b = self.normal_in_bev.tolist(), other.normal_in_bev.tolist()
        cross = math.hypot(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
        return math.atan2(cross, a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def planes_for_mode(
    poses: BodyPoses, mode: PlaneMode, auto_threshold_rad: float
) -> dict[BodyName, GroundPlane]:
    """Which plane each body's cameras project onto.

    flat: the tractor's plane for everyone; tilted: each body its own (seed eqs. 3.32-3.42);
    auto: the trailer's own plane only when it tilts more than the threshold against the tractor's
    (against ghosting on flat ground, seed 5.5).
    """
    tractor = GroundPlane.of_body(poses.T_bev_from_tractor, "tractor")
    trailer = GroundPlane.of_body(poses.T_bev_from_trailer, "trailer")
    if mode == "flat":
        return {"tractor": tractor, "trailer": tractor}
    if mode == "tilted":
        return {"tractor": tractor, "trailer": trailer}
    if mode == "auto":
        use_own = trailer.tilt_to(tractor) > auto_threshold_rad
        return {"tractor": tractor, "trailer": trailer if use_own else tractor}
    raise ValueError(f"plane mode {mode!r}: expected one of {', '.join(PLANE_MODES)}")
