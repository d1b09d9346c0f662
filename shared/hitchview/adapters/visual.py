"""Visual articulation estimates <-> `hitchview.v1.ArticulationEstimate`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from hitchview.adapters.transforms import matrix_from_rotation, rotation_message
from hitchview.core.samples import RPY_COVARIANCE_SHAPE, VisualMeasurement
from hitchview.core.vocabulary import FRAME_TRACTOR, FRAME_TRAILER
from hitchview.errors import DecodeError
from hitchview.msgs import ArticulationEstimate, PairEstimate

__all__ = ["articulation_estimate", "visual_measurement"]

# (roll, pitch, yaw) covariance, 3x3 row-major: 9 values on the wire.
_COVARIANCE_VALUES = RPY_COVARIANCE_SHAPE[0] * RPY_COVARIANCE_SHAPE[1]


def articulation_estimate(
    measurement: VisualMeasurement,
    pairs: Sequence[PairEstimate] = (),
    covariance_rad2: NDArray[np.float64] | None = None,
) -> ArticulationEstimate:
    """The message of a visual measurement, with its per-pair details and (roll, pitch, yaw) covariance.

    covariance_rad2 (rad^2) overrides the measurement's own; None: the measurement's, if it has one.
    """
    if covariance_rad2 is None:
        covariance_rad2 = measurement.covariance_rad2
    msg = ArticulationEstimate(
        stamp_ns=measurement.stamp_ns,
        frame_id=FRAME_TRACTOR,
        child_frame_id=FRAME_TRAILER,
        confidence=measurement.confidence,
        pairs=list(pairs),
    )
    msg.rotation.CopyFrom(rotation_message(measurement.R_tractor_from_trailer))
    if covariance_rad2 is not None:
        msg.covariance.extend(
            np.asarray(covariance_rad2, np.float64).reshape(RPY_COVARIANCE_SHAPE).ravel().tolist()
        )
    return msg


def visual_measurement(msg: ArticulationEstimate) -> VisualMeasurement:
    """The filter's `VisualMeasurement` of a received estimate (rotation from its quaternion).

    Its covariance back as (3, 3) rad^2, None when the message has none. DecodeError for a covariance
    that is neither empty nor 9 values (a partial covariance is not guessed at).
    """
    covariance_rad2: NDArray[np.float64] | None = None
    if len(msg.covariance) == _COVARIANCE_VALUES:
        covariance_rad2 = np.array(msg.covariance, np.float64).reshape(RPY_COVARIANCE_SHAPE)
    elif msg.covariance:
        raise DecodeError(
            f"ArticulationEstimate.covariance: expected {_COVARIANCE_VALUES} values or none, "
            f"got {len(msg.covariance)}"
        )
    return VisualMeasurement(
        stamp_ns=msg.stamp_ns,
        R_tractor_from_trailer=matrix_from_rotation(msg.rotation),
        confidence=msg.confidence,
        covariance_rad2=covariance_rad2,
    )
