"""VisualMeasurement <-> ArticulationEstimate."""

from __future__ import annotations

import numpy as np
import pytest

from hitchview.adapters.visual import articulation_estimate, visual_measurement
from hitchview.core.samples import VisualMeasurement
from hitchview.errors import DecodeError
from hitchview.geometry.rotations import matrix_from_rpy_deg
from hitchview.msgs import ArticulationEstimate, PairEstimate, decode, encode

T0_NS = 1_700_000_000_000_000_000


def test_measurement_round_trips_through_the_message_bytes() -> None:
    measurement = VisualMeasurement(T0_NS, matrix_from_rpy_deg(0.5, -1.0, 32.0), confidence=0.8)
    pair = PairEstimate(
        pair="cam2-cam5", match_count=120, inlier_count=90, inlier_ratio=0.75, yaw_deg=32.1, used=True
    )
    covariance = np.diag([1e-4, 1e-4, 4e-4])
    msg = decode(ArticulationEstimate, encode(articulation_estimate(measurement, [pair], covariance)))
    assert (msg.frame_id, msg.child_frame_id) == ("tractor", "trailer")
    assert (
        msg.rotation.yaw_deg == np.float64(msg.rotation.yaw_deg) and abs(msg.rotation.yaw_deg - 32.0) < 1e-9
    )
    assert list(msg.pairs) == [pair]
    np.testing.assert_allclose(np.reshape(msg.covariance, (3, 3)), covariance)
    back = visual_measurement(msg)
    assert (back.stamp_ns, back.confidence) == (measurement.stamp_ns, measurement.confidence)
    np.testing.assert_allclose(back.R_tractor_from_trailer, measurement.R_tractor_from_trailer, atol=1e-12)


def test_no_covariance_means_an_empty_list() -> None:
    msg = articulation_estimate(VisualMeasurement(T0_NS, np.eye(3)))
    assert len(msg.covariance) == 0


def test_the_measurements_own_covariance_round_trips() -> None:
    # A yaw-only estimate: roll / pitch with a large variance, yaw well observed (rad^2).
    covariance = np.diag([1.0, 1.0, 2.5e-5])
    measurement = VisualMeasurement(T0_NS, matrix_from_rpy_deg(0.0, 0.0, -12.0), 0.6, covariance)
    back = visual_measurement(decode(ArticulationEstimate, encode(articulation_estimate(measurement))))
    assert back.covariance_rad2 is not None
    np.testing.assert_allclose(back.covariance_rad2, covariance)
    # An explicit argument overrides the measurement's own.
    other = np.diag([1e-4, 1e-4, 1e-4])
    np.testing.assert_allclose(
        np.reshape(articulation_estimate(measurement, (), other).covariance, (3, 3)), other
    )


def test_no_covariance_decodes_to_none_and_a_wrong_length_is_refused() -> None:
    msg = articulation_estimate(VisualMeasurement(T0_NS, np.eye(3)))
    assert visual_measurement(msg).covariance_rad2 is None
    msg.covariance.extend([1e-4, 0.0, 1e-4])
    with pytest.raises(DecodeError, match="expected 9 values or none, got 3"):
        visual_measurement(msg)
