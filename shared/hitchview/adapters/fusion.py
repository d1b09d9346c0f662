"""The fusion filter's output <-> `hitchview.v1.FusedOrientation`, and the body poses it gives the BEV.

Units as the schema says: the covariance travels in SI (rad^2, rad^2/s, rad^2/s^2), while the filter
keeps its state in degrees. Every state entry is an angle, an angular rate or the yaw bias, so each
covariance entry scales by the same (pi/180)^2.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import NDArray

from hitchview.adapters.transforms import matrix_from_rotation, rotation_message
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.poses import BodyPoses
from hitchview.core.vocabulary import FRAME_TRACTOR, FRAME_TRAILER
from hitchview.errors import DecodeError
from hitchview.fusion.filter import DIM_X, FusionOutput, Status
from hitchview.geometry.rotations import rpy_from_matrix
from hitchview.msgs import FusedOrientation

__all__ = ["fused_orientation", "fusion_output", "poses_from_fused_orientation", "poses_from_fusion_output"]

# deg^2 -> rad^2 for every entry of the state covariance (see the module docstring).
RAD2_PER_DEG2: Final = math.radians(1.0) ** 2

_STATUS_TO_MSG: Final[dict[Status, FusedOrientation.Status]] = {
    "ok": FusedOrientation.STATUS_OK,
    "degraded": FusedOrientation.STATUS_DEGRADED,
    "stale": FusedOrientation.STATUS_STALE,
    "initialising": FusedOrientation.STATUS_INITIALISING,
}
_STATUS_FROM_MSG: Final[dict[int, Status]] = {value: name for name, value in _STATUS_TO_MSG.items()}


def fused_orientation(output: FusionOutput, last_visual_stamp_ns: int = 0) -> FusedOrientation:
    """The `FusedOrientation` message of a filter output (covariance converted to SI)."""
    msg = FusedOrientation(
        stamp_ns=output.stamp_ns,
        frame_id=FRAME_TRACTOR,
        child_frame_id=FRAME_TRAILER,
        roll_rate_deg_s=output.roll_rate_deg_s,
        pitch_rate_deg_s=output.pitch_rate_deg_s,
        yaw_rate_deg_s=output.yaw_rate_deg_s,
        yaw_bias_deg=output.yaw_bias_deg,
        covariance=(np.asarray(output.covariance, np.float64) * RAD2_PER_DEG2).ravel().tolist(),
        status=_STATUS_TO_MSG[output.status],
        last_visual_stamp_ns=last_visual_stamp_ns,
    )
    msg.relative.CopyFrom(rotation_message(output.R_tractor_from_trailer))
    msg.tractor_in_bev.CopyFrom(rotation_message(output.R_bev_from_tractor))
    msg.trailer_in_bev.CopyFrom(rotation_message(output.R_bev_from_trailer))
    return msg


def fusion_output(msg: FusedOrientation) -> FusionOutput:
    """The filter output a `FusedOrientation` carries (covariance back in degrees).

    The relative angles are the message's Euler fields; the rotations come from its quaternions.
    DecodeError for a status the schema version does not define or a covariance of the wrong size.
    """
    if msg.status not in _STATUS_FROM_MSG:
        raise DecodeError(f"FusedOrientation.status {msg.status}: expected one of {sorted(_STATUS_FROM_MSG)}")
    covariance: NDArray[np.float64]
    if len(msg.covariance) == DIM_X * DIM_X:
        covariance = np.array(msg.covariance, np.float64).reshape(DIM_X, DIM_X) / RAD2_PER_DEG2
    elif not msg.covariance:
        covariance = np.full((DIM_X, DIM_X), np.nan)
    else:
        raise DecodeError(
            f"FusedOrientation.covariance: expected {DIM_X * DIM_X} values, got {len(msg.covariance)}"
        )
    return FusionOutput(
        stamp_ns=msg.stamp_ns,
        roll_rel_deg=msg.relative.roll_deg,
        pitch_rel_deg=msg.relative.pitch_deg,
        yaw_rel_deg=msg.relative.yaw_deg,
        roll_rate_deg_s=msg.roll_rate_deg_s,
        pitch_rate_deg_s=msg.pitch_rate_deg_s,
        yaw_rate_deg_s=msg.yaw_rate_deg_s,
        yaw_bias_deg=msg.yaw_bias_deg,
        covariance=covariance,
        R_tractor_from_trailer=matrix_from_rotation(msg.relative),
        R_bev_from_tractor=matrix_from_rotation(msg.tractor_in_bev),
        R_bev_from_trailer=matrix_from_rotation(msg.trailer_in_bev),
        status=_STATUS_FROM_MSG[msg.status],
    )


def poses_from_fusion_output(vehicle: VehicleConfig, output: FusionOutput) -> BodyPoses:
    """The bodies' poses in `bev` for the renderer: the tractor's roll and pitch, then the articulation."""
    roll_rad, pitch_rad, _ = rpy_from_matrix(output.R_bev_from_tractor)
    return BodyPoses.from_relative(vehicle, (roll_rad, pitch_rad), output.R_tractor_from_trailer)


def poses_from_fused_orientation(vehicle: VehicleConfig, msg: FusedOrientation) -> BodyPoses:
    """`poses_from_fusion_output` of a received message (what the bev-renderer does)."""
    return poses_from_fusion_output(vehicle, fusion_output(msg))
