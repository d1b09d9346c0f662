"""Body poses and ground planes in the `bev` frame from the two IMUs' world orientations.

The `bev` frame (conventions): origin at the tractor origin, z up along gravity, x along the
tractor's heading projected on the level plane. So the tractor keeps its roll and pitch with its
yaw set to zero (seed eq. 3.29), and the trailer is rotated about the hitch by the articulation
R_tractor_from_trailer, composed on SO(3) (not the seed's Euler subtraction, eq. 3.30).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import VehicleConfig
from hitchview.geometry.rotations import matrix_from_rpy, matrix_from_rpy_deg, relative_rotation
from hitchview.geometry.transforms import make_transform

Body = Literal["tractor", "trailer"]
PlaneMode = Literal["flat", "tilted", "auto"]
PLANE_MODES: tuple[PlaneMode, ...] = ("flat", "tilted", "auto")


@dataclass(frozen=True)
class BodyPoses:
    """T_bev_from_tractor and T_bev_from_trailer (4x4 each)."""

    T_bev_from_tractor: NDArray[np.float64]
    T_bev_from_trailer: NDArray[np.float64]

    def T_bev_from(self, body: Body) -> NDArray[np.float64]:
        return self.T_bev_from_tractor if body == "tractor" else self.T_bev_from_trailer

    @property
    def R_tractor_from_trailer(self) -> NDArray[np.float64]:
        return self.T_bev_from_tractor[:3, :3].T @ self.T_bev_from_trailer[:3, :3]

    @classmethod
    def from_relative(
        cls,
        vehicle: VehicleConfig,
        tractor_roll_pitch_rad: tuple[float, float],
        R_tractor_from_trailer: NDArray[np.float64],
    ) -> BodyPoses:
        """From the tractor's roll and pitch and the articulation (e.g. the fusion filter's output)."""
        roll, pitch = tractor_roll_pitch_rad
        T_bev_from_tractor = make_transform(matrix_from_rpy(roll, pitch, 0.0), np.zeros(3))
        R_hitch = make_transform(R_tractor_from_trailer, np.zeros(3))
        T_hitch_from_trailer = R_hitch @ vehicle.T_hitch_from_trailer
        T_bev_from_trailer = T_bev_from_tractor @ vehicle.T_tractor_from_hitch @ T_hitch_from_trailer
        return cls(T_bev_from_tractor, T_bev_from_trailer)

    @classmethod
    def from_imu_rpy_deg(
        cls,
        vehicle: VehicleConfig,
        tractor_rpy_deg: tuple[float, float, float],
        trailer_rpy_deg: tuple[float, float, float],
    ) -> BodyPoses:
        """From both bodies' world roll/pitch/yaw in degrees (FLU), as the IMUs report them."""
        R_world_from_tractor = matrix_from_rpy_deg(*tractor_rpy_deg)
        R_world_from_trailer = matrix_from_rpy_deg(*trailer_rpy_deg)
        R_tractor_from_trailer = relative_rotation(R_world_from_tractor, R_world_from_trailer)
        roll_pitch = (math.radians(tractor_rpy_deg[0]), math.radians(tractor_rpy_deg[1]))
        return cls.from_relative(vehicle, roll_pitch, R_tractor_from_trailer)


@dataclass(frozen=True)
class GroundPlane:
    """A body's ground plane in the `bev` frame: points p with normal . (p - origin) = 0, normal up."""

    origin_in_bev: NDArray[np.float64]
    normal_in_bev: NDArray[np.float64]
    body: Body

    @classmethod
    def of_body(cls, T_bev_from_body: NDArray[np.float64], body: Body) -> GroundPlane:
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
        """Angle (radians) between the two planes' normals."""
        c = float(np.clip(self.normal_in_bev @ other.normal_in_bev, -1.0, 1.0))
        return math.acos(c)


def planes_for_mode(poses: BodyPoses, mode: PlaneMode, auto_threshold_rad: float) -> dict[Body, GroundPlane]:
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
