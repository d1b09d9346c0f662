"""The project's conventions (README "Conventions"), each rule as a test that code can break."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hitchview.geometry.rotations import (
    R_FLU_FROM_OPTICAL,
    R_body_from_optical,
    angle_between,
    is_rotation,
    matrix_from_rpy_deg,
    relative_rotation,
    rot_x,
    rot_y,
    rot_z,
    rpy_deg_from_matrix,
    so3_exp,
    so3_log,
)
from hitchview.geometry.transforms import invert, make_transform, transform_points

X, Y, Z = np.eye(3)


def test_rotation_order_is_intrinsic_zyx() -> None:
    R = matrix_from_rpy_deg(10.0, 20.0, 30.0)
    expected = rot_z(math.radians(30)) @ rot_y(math.radians(20)) @ rot_x(math.radians(10))
    np.testing.assert_allclose(R, expected)
    # Not the other order: XYZ composition differs for these angles.
    other = rot_x(math.radians(10)) @ rot_y(math.radians(20)) @ rot_z(math.radians(30))
    assert angle_between(R, other) > math.radians(1.0)


def test_positive_pitch_is_nose_down_and_positive_roll_is_right_side_down() -> None:
    nose = matrix_from_rpy_deg(0.0, 10.0, 0.0) @ X
    assert nose[2] < 0.0
    left_side = matrix_from_rpy_deg(10.0, 0.0, 0.0) @ Y
    assert left_side[2] > 0.0  # left up, so right side down


def test_positive_yaw_turns_left() -> None:
    heading = matrix_from_rpy_deg(0.0, 0.0, 30.0) @ X
    assert heading[1] > 0.0


def test_flu_axes_are_right_handed() -> None:
    np.testing.assert_allclose(np.cross(X, Y), Z)  # forward x left = up


def test_optical_axes_are_right_down_forward() -> None:
    np.testing.assert_allclose(R_FLU_FROM_OPTICAL @ X, -Y)  # image x: right
    np.testing.assert_allclose(R_FLU_FROM_OPTICAL @ Y, -Z)  # image y: down
    np.testing.assert_allclose(R_FLU_FROM_OPTICAL @ Z, X)  # optical axis: forward
    assert is_rotation(R_FLU_FROM_OPTICAL)


@pytest.mark.parametrize(("yaw_deg", "expected"), [(0, X), (90, Y), (-90, -Y), (180, -X)])
def test_camera_yaw_gives_heading_and_pitch_down_tilts_below_horizon(yaw_deg: float, expected) -> None:
    axis = R_body_from_optical(yaw_deg, 25.0) @ Z
    horizontal = axis[:2] / np.linalg.norm(axis[:2])
    np.testing.assert_allclose(horizontal, expected[:2], atol=1e-12)
    assert math.degrees(math.asin(-axis[2])) == pytest.approx(25.0)


def test_seed_axes_conversion() -> None:
    """Seed (x right, y forward, z up) -> FLU (y_s, -x_s, z_s); its camera R_c agrees after that."""
    FLU_FROM_SEED = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(FLU_FROM_SEED @ [1.0, 0.0, 0.0], -Y)  # seed right -> FLU -y
    np.testing.assert_allclose(FLU_FROM_SEED @ [0.0, 1.0, 0.0], X)  # seed forward -> FLU x
    for yaw_deg in (0.0, -90.0, 90.0, 180.0):
        R_seed = rot_z(math.radians(yaw_deg)) @ rot_x(math.radians(-90)) @ rot_x(math.radians(-25))
        R_flu = R_body_from_optical(yaw_deg, 25.0)
        np.testing.assert_allclose(FLU_FROM_SEED @ R_seed, R_flu, atol=1e-12)


def test_rpy_round_trip() -> None:
    rng = np.random.default_rng(1)
    for roll, pitch, yaw in rng.uniform([-179, -89, -179], [179, 89, 179], size=(200, 3)):
        got = rpy_deg_from_matrix(matrix_from_rpy_deg(roll, pitch, yaw))
        np.testing.assert_allclose(got, (roll, pitch, yaw), atol=1e-9)


def test_so3_exp_log_round_trip_including_near_pi_and_zero() -> None:
    rng = np.random.default_rng(2)
    vectors = [np.zeros(3), np.array([1e-10, 0, 0]), np.array([0.0, 0.0, math.pi - 1e-9])]
    vectors += list(rng.normal(size=(100, 3)))
    for v in vectors:
        theta = np.linalg.norm(v)
        if theta > math.pi:
            v = v / theta * (theta % math.pi)
        R = so3_exp(v)
        assert is_rotation(R)
        np.testing.assert_allclose(so3_exp(so3_log(R)), R, atol=1e-9)


def test_so3_exp_is_axis_angle() -> None:
    np.testing.assert_allclose(so3_exp([0.0, 0.0, 0.5]), rot_z(0.5), atol=1e-12)


@pytest.mark.parametrize("angle_rad", [0.0, 1e-9, 1e-5, 3e-4, 0.1, 1.0, 3.0, math.pi - 1e-7])
def test_angle_between_is_the_relative_rotation_s_angle_at_every_size(angle_rad: float) -> None:
    rng = np.random.default_rng(3)
    axis = rng.normal(size=3)
    R_a = so3_exp(rng.normal(size=3))
    R_b = R_a @ so3_exp(axis / np.linalg.norm(axis) * angle_rad)
    # Relative to the angle: the renderer compares angles of hundredths of a degree.
    assert angle_between(R_a, R_b) == pytest.approx(angle_rad, rel=1e-9, abs=1e-15)
    assert angle_between(R_b, R_a) == pytest.approx(angle_rad, rel=1e-9, abs=1e-15)


def test_articulation_on_so3_differs_from_euler_subtraction() -> None:
    """Tractor rolled 10 deg, trailer turned 30 deg: Euler subtraction (seed eq. 3.1) is wrong."""
    R_world_from_tractor = matrix_from_rpy_deg(10.0, 0.0, 0.0)
    trailer_rpy = (10.0, 0.0, 30.0)
    R_world_from_trailer = matrix_from_rpy_deg(*trailer_rpy)
    R_tractor_from_trailer = relative_rotation(R_world_from_tractor, R_world_from_trailer)
    euler_diff = np.subtract(trailer_rpy, (10.0, 0.0, 0.0))
    R_euler = matrix_from_rpy_deg(*euler_diff)
    # Composing back, SO(3) reproduces the trailer; the Euler difference does not.
    np.testing.assert_allclose(
        R_world_from_tractor @ R_tractor_from_trailer, R_world_from_trailer, atol=1e-12
    )
    assert math.degrees(angle_between(R_world_from_tractor @ R_euler, R_world_from_trailer)) > 2.0
    # The true articulation has a pitch component Euler subtraction misses.
    rel = rpy_deg_from_matrix(R_tractor_from_trailer)
    assert abs(rel[1]) > 2.0 and abs(euler_diff[1]) == 0.0


def test_transforms_compose_and_invert() -> None:
    T_a_from_b = make_transform(matrix_from_rpy_deg(5, -10, 40), [1.0, 2.0, 3.0])
    T_b_from_c = make_transform(matrix_from_rpy_deg(-3, 7, -120), [-0.5, 0.1, 0.9])
    points_in_c = np.random.default_rng(3).normal(size=(10, 3))
    via_b = transform_points(T_a_from_b, transform_points(T_b_from_c, points_in_c))
    np.testing.assert_allclose(transform_points(T_a_from_b @ T_b_from_c, points_in_c), via_b)
    np.testing.assert_allclose(invert(T_a_from_b) @ T_a_from_b, np.eye(4), atol=1e-12)


def test_is_rotation_rejects_reflections_and_skew() -> None:
    assert not is_rotation(np.diag([1.0, 1.0, -1.0]))
    assert not is_rotation(np.eye(3) * 1.01)
    assert not is_rotation(np.full((3, 3), np.nan))
