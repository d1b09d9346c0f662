"""Weighted rotation averaging (eqs. 3.14-3.15): the chordal mean and its Huber reweighting."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hitchview.geometry.rotations import angle_between, matrix_from_rpy_deg, rpy_deg_from_matrix
from hitchview.visual.rotation_average import chordal_mean, huber_rotation_average


def test_chordal_mean_of_equal_weights_is_the_midpoint_of_two_yaws() -> None:
    R = chordal_mean([matrix_from_rpy_deg(0, 0, 10.0), matrix_from_rpy_deg(0, 0, 20.0)], [1.0, 1.0])
    assert rpy_deg_from_matrix(R)[2] == pytest.approx(15.0, abs=1e-9)
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)


def test_chordal_mean_follows_the_weights() -> None:
    R = chordal_mean([matrix_from_rpy_deg(0, 0, 0.0), matrix_from_rpy_deg(0, 0, 12.0)], [3.0, 1.0])
    # Weighted chord of two yaws: tan(mean) = w2 sin(12) / (w1 + w2 cos(12)).
    expected = math.degrees(math.atan2(math.sin(math.radians(12)), 3.0 + math.cos(math.radians(12))))
    assert rpy_deg_from_matrix(R)[2] == pytest.approx(expected, abs=1e-9)


def test_chordal_mean_of_three_axes_rotations_is_a_rotation_near_them() -> None:
    rotations = [
        matrix_from_rpy_deg(1.0, -2.0, 30.0),
        matrix_from_rpy_deg(1.5, -1.5, 31.0),
        matrix_from_rpy_deg(0.5, -2.5, 29.0),
    ]
    R = chordal_mean(rotations, [1.0, 1.0, 1.0])
    assert math.degrees(angle_between(R, matrix_from_rpy_deg(1.0, -2.0, 30.0))) < 0.1


def test_chordal_mean_rejects_bad_weights() -> None:
    with pytest.raises(ValueError, match="weights"):
        chordal_mean([np.eye(3)], [0.0])
    with pytest.raises(ValueError, match="as many weights"):
        chordal_mean([np.eye(3)], [1.0, 1.0])


def test_huber_discounts_an_outlier() -> None:
    # Four consistent measurements around 20 deg (sigma 0.5 deg) and one sign-flipped outlier.
    yaws = [19.8, 20.1, 20.2, 19.9, -20.0]
    rotations = [matrix_from_rpy_deg(0.0, 0.0, y) for y in yaws]
    sigmas = [math.radians(0.5)] * len(yaws)
    plain = chordal_mean(rotations, [1.0] * len(yaws))
    robust = huber_rotation_average(rotations, sigmas, huber_threshold=2.0)
    plain_yaw = rpy_deg_from_matrix(plain)[2]
    robust_yaw = rpy_deg_from_matrix(robust.R_mean)[2]
    assert abs(plain_yaw - 20.0) > 5.0  # the outlier drags the plain mean far away
    assert abs(robust_yaw - 20.0) < 0.5
    # The outlier's weight is a small share of its information; the inliers keep theirs.
    information = 1.0 / sigmas[0] ** 2
    assert robust.weights[-1] < 0.05 * information
    assert np.all(robust.weights[:-1] > 0.9 * information)
    assert math.degrees(robust.residuals_rad[-1]) > 35.0


def test_huber_sigma_of_the_mean_shrinks_with_more_measurements() -> None:
    one = huber_rotation_average([np.eye(3)], [math.radians(1.0)], 2.0)
    four = huber_rotation_average([np.eye(3)] * 4, [math.radians(1.0)] * 4, 2.0)
    assert math.degrees(one.sigma_rad) == pytest.approx(1.0)
    assert math.degrees(four.sigma_rad) == pytest.approx(0.5)
