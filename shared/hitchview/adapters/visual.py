"""Visual articulation estimates <-> `hitchview.v1.ArticulationEstimate`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from hitchview.adapters.transforms import matrix_from_rotation, rotation_message
from hitchview.core.samples import VisualMeasurement
from hitchview.core.vocabulary import FRAME_TRACTOR, FRAME_TRAILER
from hitchview.msgs import ArticulationEstimate, PairEstimate

__all__ = ["articulation_estimate", "visual_measurement"]

# (roll, pitch, yaw) covariance, 3x3 row-major.
_COVARIANCE_SHAPE = (3, 3)


def articulation_estimate(
    measurement: VisualMeasurement,
    pairs: Sequence[PairEstimate] = (),
    covariance_rad2: NDArray[np.float64] | None = None,
) -> ArticulationEstimate:
    """The message of a visual measurement, with its per-pair details and (roll, pitch, yaw) covariance."""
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
            np.asarray(covariance_rad2, np.float64).reshape(_COVARIANCE_SHAPE).ravel().tolist()
        )
    return msg


def visual_measurement(msg: ArticulationEstimate) -> VisualMeasurement:
    """The filter's `VisualMeasurement` of a received estimate (rotation from its quaternion)."""
    return VisualMeasurement(
        stamp_ns=msg.stamp_ns,
        R_tractor_from_trailer=matrix_from_rotation(msg.rotation),
        confidence=msg.confidence,
    )
