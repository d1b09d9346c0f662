"""Measurements that travel between services, as library values (the adapters turn them into messages)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitchview.geometry.rotations import matrix_from_rpy_deg

__all__ = ["RPY_COVARIANCE_SHAPE", "ImuSample", "VisualMeasurement"]


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One IMU orientation, of its body in that IMU's world (FLU, ZYX Euler, degrees).

    stamp_ns: capture time (ns since the epoch; the stamp of the frame that completed the pair).
    frame_id: the body ("tractor" | "trailer"). The yaw reference is the IMU's own (no magnetometer).
    """

    stamp_ns: int
    frame_id: str
    source_address: int
    roll_deg: float
    pitch_deg: float
    yaw_deg: float

    @property
    def R_world_from_body(self) -> NDArray[np.float64]:
        return matrix_from_rpy_deg(self.roll_deg, self.pitch_deg, self.yaw_deg)


# Shape of a visual measurement's (roll, pitch, yaw) covariance.
RPY_COVARIANCE_SHAPE = (3, 3)


@dataclass(frozen=True)
class VisualMeasurement:
    """A visual estimate of the articulation (seed 3.4.2): R_tractor_from_trailer (3, 3) at stamp_ns.

    confidence in (0, 1]: the fusion filter drops estimates below its minimum and, without a
    covariance, turns it into an isotropic measurement noise.
    covariance_rad2: optional (3, 3) covariance of (roll, pitch, yaw) of R_tractor_from_trailer (ZYX,
    rad^2). When given, the filter takes it as the measurement noise, so a method that sees only the
    yaw well (a top-down planar match) reports roll / pitch with a large, finite variance and the
    filter leaves them to the IMUs.
    """

    stamp_ns: int
    R_tractor_from_trailer: NDArray[np.float64]
    confidence: float = 1.0
    covariance_rad2: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.covariance_rad2 is not None and np.shape(self.covariance_rad2) != RPY_COVARIANCE_SHAPE:
            raise ValueError(
                f"VisualMeasurement.covariance_rad2: expected shape {RPY_COVARIANCE_SHAPE}, "
                f"got {np.shape(self.covariance_rad2)}"
            )
