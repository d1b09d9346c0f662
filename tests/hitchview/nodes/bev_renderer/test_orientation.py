"""The orientation the BEV uses: hand-made rotations interpolated, extrapolated and taken nearest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hitchview.geometry.rotations import angle_between, matrix_from_rpy_deg, rot_z, rpy_deg_from_matrix
from hitchview.nodes.bev_renderer.orientation import (
    OrientationHistory,
    OrientationSample,
    orientation_at,
    slerp,
)

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000
MAX_EXTRAPOLATION_NS = 100 * MS
TOL_DEG = 1e-9


def _sample(t_ms: float, tractor_roll_deg: float, yaw_deg: float) -> OrientationSample:
    return OrientationSample(
        T0 + round(t_ms * MS), matrix_from_rpy_deg(tractor_roll_deg, 0.0, 0.0), rot_z(math.radians(yaw_deg))
    )


def _yaw_deg(R: np.ndarray) -> float:
    return rpy_deg_from_matrix(R)[2]


def _roll_deg(R: np.ndarray) -> float:
    return rpy_deg_from_matrix(R)[0]


# 20 Hz: the tractor rolls 2 deg and the trailer yaws 10 deg per output.
SAMPLES = [_sample(0, 0.0, 0.0), _sample(50, 2.0, 10.0), _sample(100, 4.0, 20.0)]


@pytest.mark.parametrize(
    ("t_ms", "roll_deg", "yaw_deg"), [(25, 1.0, 5.0), (62.5, 2.5, 12.5), (100, 4.0, 20.0)]
)
def test_between_two_outputs_both_rotations_are_interpolated(
    t_ms: float, roll_deg: float, yaw_deg: float
) -> None:
    got = orientation_at(SAMPLES, T0 + round(t_ms * MS), MAX_EXTRAPOLATION_NS)
    assert got is not None and got.kind == "interpolated" and got.gap_ns == 0
    assert got.stamp_ns == T0 + round(t_ms * MS)
    assert _yaw_deg(got.R_tractor_from_trailer) == pytest.approx(yaw_deg, abs=TOL_DEG)
    assert _roll_deg(got.R_bev_from_tractor) == pytest.approx(roll_deg, abs=TOL_DEG)


def test_past_the_outputs_extrapolated_at_their_rate_up_to_the_limit_then_nearest() -> None:
    after = orientation_at(SAMPLES, T0 + 150 * MS, MAX_EXTRAPOLATION_NS)
    assert after is not None and after.kind == "extrapolated" and after.gap_ns == 50 * MS
    assert _yaw_deg(after.R_tractor_from_trailer) == pytest.approx(30.0, abs=TOL_DEG)
    assert _roll_deg(after.R_bev_from_tractor) == pytest.approx(6.0, abs=TOL_DEG)
    before = orientation_at(SAMPLES, T0 - 100 * MS, MAX_EXTRAPOLATION_NS)
    assert before is not None and before.kind == "extrapolated"
    assert _yaw_deg(before.R_tractor_from_trailer) == pytest.approx(-20.0, abs=TOL_DEG)

    far = orientation_at(SAMPLES, T0 + 201 * MS, MAX_EXTRAPOLATION_NS)
    assert far is not None and far.kind == "nearest" and far.gap_ns == 101 * MS
    assert far.stamp_ns == SAMPLES[-1].stamp_ns  # the sample's own time, not the frames'
    assert _yaw_deg(far.R_tractor_from_trailer) == pytest.approx(20.0, abs=TOL_DEG)
    early = orientation_at(SAMPLES, T0 - 500 * MS, MAX_EXTRAPOLATION_NS)
    assert early is not None and early.kind == "nearest" and early.stamp_ns == T0


def test_one_output_is_the_nearest_and_none_is_none() -> None:
    one = orientation_at(SAMPLES[:1], T0 + 10 * MS, MAX_EXTRAPOLATION_NS)
    assert one is not None and one.kind == "nearest" and one.gap_ns == 10 * MS
    assert orientation_at([], T0, MAX_EXTRAPOLATION_NS) is None


def test_slerp_follows_the_geodesic_of_a_general_rotation() -> None:
    R_a = matrix_from_rpy_deg(10.0, 0.0, 30.0)
    R_b = matrix_from_rpy_deg(-10.0, 5.0, 50.0)
    whole = angle_between(R_a, R_b)
    for fraction in (0.25, 0.5, 0.8):
        mid = slerp(R_a, R_b, fraction)
        assert angle_between(R_a, mid) == pytest.approx(fraction * whole)
        assert angle_between(mid, R_b) == pytest.approx((1.0 - fraction) * whole)
    np.testing.assert_allclose(slerp(R_a, R_b, 0.0), R_a, atol=1e-12)
    np.testing.assert_allclose(slerp(R_a, R_b, 1.0), R_b, atol=1e-12)
    # Not the Euler angles' average: the two differ for a rotation this large.
    euler_mid = matrix_from_rpy_deg(0.0, 2.5, 40.0)
    assert angle_between(slerp(R_a, R_b, 0.5), euler_mid) > math.radians(0.1)


def test_the_history_is_sorted_by_stamp_and_keeps_its_span() -> None:
    history = OrientationHistory(history_ns=1000 * MS)
    for sample in (SAMPLES[2], SAMPLES[0], SAMPLES[1]):  # out of order, as a late output may come
        history.add(sample)
    assert [s.stamp_ns for s in history.samples()] == [s.stamp_ns for s in SAMPLES]
    history.add(_sample(50, 0.0, -7.0))  # the same stamp again replaces it
    assert len(history) == 3
    assert _yaw_deg(history.samples()[1].R_tractor_from_trailer) == pytest.approx(-7.0)
    history.add(_sample(1075, 0.0, 0.0))  # 1 s on: the two oldest fall out
    assert [s.stamp_ns for s in history.samples()] == [T0 + 100 * MS, T0 + 1075 * MS]
    got = history.at(T0 + 587_500_000, MAX_EXTRAPOLATION_NS)
    assert got is not None and got.kind == "interpolated"
    assert _yaw_deg(got.R_tractor_from_trailer) == pytest.approx(10.0, abs=TOL_DEG)
