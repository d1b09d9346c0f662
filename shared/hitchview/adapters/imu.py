"""IMU samples <-> `hitchview.v1.ImuOrientation` (FLU degrees; ARI rates into body axes)."""

from __future__ import annotations

import numpy as np

from hitchview.can.j1939 import AngularRates, ImuMount
from hitchview.core.samples import ImuSample
from hitchview.msgs import ImuOrientation

__all__ = ["orientation_from_sample", "sample_from_orientation"]

_ROLL_PITCH_YAW_VALID = ImuOrientation.VALID_ROLL | ImuOrientation.VALID_PITCH | ImuOrientation.VALID_YAW
_RATE_VALID_BITS = (ImuOrientation.VALID_RATE_X, ImuOrientation.VALID_RATE_Y, ImuOrientation.VALID_RATE_Z)
# SAE J670 (x fwd, y right, z down) to FLU (x fwd, y left, z up): y and z change sign.
_FLU_FROM_J670_SIGNS = np.array([1.0, -1.0, -1.0])


def orientation_from_sample(
    sample: ImuSample, mount: ImuMount, rates: AngularRates | None = None
) -> ImuOrientation:
    """The `ImuOrientation` of a decoded sample; `rates` (ARI, J1939 axes) fill the rate fields.

    Rates are turned into body FLU axes (J670 y, z negated, then R_body_from_imu). With an identity
    mount each available axis is valid on its own; otherwise all three are needed (the rotation
    mixes them) or none is valid.
    """
    msg = ImuOrientation(
        stamp_ns=sample.stamp_ns,
        frame_id=sample.frame_id,
        source_address=sample.source_address,
        roll_deg=sample.roll_deg,
        pitch_deg=sample.pitch_deg,
        yaw_deg=sample.yaw_deg,
        valid_mask=_ROLL_PITCH_YAW_VALID,
    )
    if rates is None:
        return msg
    j670 = (rates.roll_rate_deg_s, rates.pitch_rate_deg_s, rates.yaw_rate_deg_s)
    available = [value is not None for value in j670]
    if not mount.is_identity and not all(available):
        return msg
    rates_in_imu_deg_s = np.array([0.0 if v is None else v for v in j670]) * _FLU_FROM_J670_SIGNS
    rates_in_body_deg_s = mount.R_body_from_imu @ rates_in_imu_deg_s
    msg.rate_x_deg_s, msg.rate_y_deg_s, msg.rate_z_deg_s = (float(v) for v in rates_in_body_deg_s)
    for bit, ok in zip(_RATE_VALID_BITS, available, strict=True):
        if ok:
            msg.valid_mask |= bit
    return msg


def sample_from_orientation(msg: ImuOrientation) -> ImuSample | None:
    """The `ImuSample` of a message (the fusion filter's input); None unless roll, pitch, yaw are valid."""
    if msg.valid_mask & _ROLL_PITCH_YAW_VALID != _ROLL_PITCH_YAW_VALID:
        return None
    return ImuSample(
        stamp_ns=msg.stamp_ns,
        frame_id=msg.frame_id,
        source_address=msg.source_address,
        roll_deg=msg.roll_deg,
        pitch_deg=msg.pitch_deg,
        yaw_deg=msg.yaw_deg,
    )
