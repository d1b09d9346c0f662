"""The two bodies' poses in the `bev` frame, from the IMUs' world orientations or the fused articulation.

The `bev` frame (conventions): origin at the tractor origin, z up along gravity, x along the
tractor's heading projected on the level plane. So the tractor keeps its roll and pitch with its
yaw set to zero (seed eq. 3.29), and the trailer is rotated about the hitch by the articulation
R_tractor_from_trailer, composed on SO(3) (not the seed's Euler subtraction, eq. 3.30). What the
fusion filter produces, the renderer and the tf tree consume (`hitchview.adapters`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from hitchview.core.vocabulary import BodyName
from hitchview.geometry.rotations import matrix_from_rpy, matrix_from_rpy_deg, relative_rotation
from hitchview.geometry.transforms import make_transform

__all__ = ["BodyPoses", "HitchGeometry"]


class HitchGeometry(Protocol):
    """Where the hitch sits on the tractor and the trailer on the hitch (a `VehicleConfig` is one)."""

    @property
    def T_tractor_from_hitch(self) -> NDArray[np.float64]: ...

    @property
    def T_hitch_from_trailer(self) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class BodyPoses:
    """T_bev_from_tractor and T_bev_from_trailer (4x4 each)."""

    T_bev_from_tractor: NDArray[np.float64]
    T_bev_from_trailer: NDArray[np.float64]

    def T_bev_from(self, body: BodyName) -> NDArray[np.float64]:
        return self.T_bev_from_tractor if body == "tractor" else self.T_bev_from_trailer

    @property
    def R_tractor_from_trailer(self) -> NDArray[np.float64]:
        return self.T_bev_from_tractor[:3, :3].T @ self.T_bev_from_trailer[:3, :3]

    @classmethod
    def from_relative(
        cls,
        vehicle: HitchGeometry,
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
        vehicle: HitchGeometry,
        tractor_rpy_deg: tuple[float, float, float],
        trailer_rpy_deg: tuple[float, float, float],
    ) -> BodyPoses:
        """From both bodies' world roll/pitch/yaw in degrees (FLU), as the IMUs report them."""
        R_world_from_tractor = matrix_from_rpy_deg(*tractor_rpy_deg)
        R_world_from_trailer = matrix_from_rpy_deg(*trailer_rpy_deg)
        R_tractor_from_trailer = relative_rotation(R_world_from_tractor, R_world_from_trailer)
        roll_pitch = (math.radians(tractor_rpy_deg[0]), math.radians(tractor_rpy_deg[1]))
        return cls.from_relative(vehicle, roll_pitch, R_tractor_from_trailer)
