"""Pair geometry (eq. 3.13) and the pose methods on exact, hand-made correspondences."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from hitchview.geometry.rotations import matrix_from_rpy_deg, rot_z, rpy_deg_from_matrix, so3_log
from hitchview.testing import load_shipped, projected_pair_points
from hitchview.visual.features import Features
from hitchview.visual.pairs import PairGeometry, PairThresholds, estimate_pair

THRESHOLDS = PairThresholds(
    min_matches=12,
    min_inliers=10,
    min_inlier_ratio=0.25,
    ransac_threshold_px=1.0,
    topdown_ransac_threshold_m=0.12,
    ratio_test=0.8,
    cross_check=True,
)


def _geometry(vehicle_name: str, pair_index: int = 0) -> PairGeometry:
    vehicle = load_shipped(vehicle_name)
    return PairGeometry.build(
        vehicle,
        vehicle.visual_pairs[pair_index],
        image_factor=1.0,
        topdown_m_per_px=0.04,
        topdown_half_length_m=6.0,
        topdown_lateral_m=(0.5, 6.0),
    )


def _unique_descriptors(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(n, 32), dtype=np.uint8)


def test_eq_3_13_chains_a_camera_rotation_into_the_articulation() -> None:
    geometry = _geometry("sim")
    # Both side cameras are mounted alike (yaw -90, pitch down 25): the articulation's yaw about the
    # bodies' z is, in camera A, a rotation by the same angle about the body's up seen from camera A.
    assert np.allclose(geometry.R_tractor_from_camA, geometry.R_trailer_from_camB)
    gamma = math.radians(23.0)
    R_camA_from_camB = geometry.camera_rotation_of(rot_z(gamma))
    up_in_camera = geometry.R_tractor_from_camA.T @ np.array([0.0, 0.0, 1.0])
    assert np.allclose(so3_log(R_camA_from_camB), gamma * up_in_camera, atol=1e-12)
    # And back, for a general articulation.
    R = matrix_from_rpy_deg(1.5, -2.0, -31.0)
    assert np.allclose(geometry.articulation_of(geometry.camera_rotation_of(R)), R, atol=1e-12)


def _scene_points(side: float, n: int = 400, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-8.0, 6.0, n), side * rng.uniform(1.5, 20.0, n), rng.uniform(0.0, 3.0, n)]


@pytest.mark.parametrize("method", ["epipolar", "essential"])
@pytest.mark.parametrize("yaw_deg", [0.0, 18.0, -33.0])
def test_image_methods_recover_the_yaw_from_exact_matches(method: str, yaw_deg: float) -> None:
    vehicle = load_shipped("sim")
    geometry = _geometry("sim")
    pair = vehicle.visual_pairs[0]
    R = rot_z(math.radians(yaw_deg))
    px_a, px_b = projected_pair_points(
        vehicle, pair.tractor_camera, pair.trailer_camera, R, _scene_points(-1.0)
    )
    descriptors = _unique_descriptors(len(px_a))
    result = estimate_pair(
        method,
        geometry,
        Features(px_a, descriptors),
        Features(px_b, descriptors.copy()),
        THRESHOLDS,
        cv2.NORM_HAMMING,
    )
    assert result.valid, result.reason
    assert result.yaw_deg == pytest.approx(yaw_deg, abs=0.02)
    assert result.inliers >= 0.9 * len(px_a)


def test_homography_recovers_the_yaw_from_ground_points() -> None:
    vehicle = load_shipped("wheel-loader")
    geometry = _geometry("wheel-loader")
    pair = vehicle.visual_pairs[0]
    rng = np.random.default_rng(2)
    ground = np.c_[rng.uniform(-4.0, 3.0, 300), -rng.uniform(1.5, 6.0, 300), np.zeros(300)]
    R = rot_z(math.radians(21.0))
    px_a, px_b = projected_pair_points(vehicle, pair.tractor_camera, pair.trailer_camera, R, ground)
    descriptors = _unique_descriptors(len(px_a))
    result = estimate_pair(
        "homography",
        geometry,
        Features(px_a, descriptors),
        Features(px_b, descriptors.copy()),
        THRESHOLDS,
        cv2.NORM_HAMMING,
    )
    assert result.valid, result.reason
    assert result.yaw_deg == pytest.approx(21.0, abs=0.05)


def _grid_pixels(geometry: PairGeometry, xy_in_hitch: np.ndarray) -> np.ndarray:
    grid = geometry.grid
    cols = (grid.y_max_m - xy_in_hitch[:, 1]) / grid.m_per_px - 0.5
    rows = (grid.x_max_m - xy_in_hitch[:, 0]) / grid.m_per_px - 0.5
    return np.stack([cols, rows], axis=-1)


@pytest.mark.parametrize("yaw_deg", [0.0, 27.0, -35.0])
def test_topdown_recovers_the_rotation_about_the_hitch_despite_outliers(yaw_deg: float) -> None:
    geometry = _geometry("sim")
    rng = np.random.default_rng(3)
    n = 120
    # Ground features in the tractor's hitch frame, on the pair's (right) side of both bodies.
    xy_a = np.c_[rng.uniform(-4.0, 4.0, n), -rng.uniform(1.5, 5.0, n)]
    gamma = math.radians(yaw_deg)
    R2 = np.array([[math.cos(gamma), -math.sin(gamma)], [math.sin(gamma), math.cos(gamma)]])
    xy_b = xy_a @ R2  # R^T applied to each row: the same points in the trailer's hitch frame
    xy_b[: n // 4] = np.c_[rng.uniform(-4.0, 4.0, n // 4), -rng.uniform(1.5, 5.0, n // 4)]  # 25 % wrong
    xy_b += rng.normal(0.0, 0.01, xy_b.shape)
    descriptors = _unique_descriptors(n)
    result = estimate_pair(
        "topdown",
        geometry,
        Features(_grid_pixels(geometry, xy_a), descriptors),
        Features(_grid_pixels(geometry, xy_b), descriptors.copy()),
        THRESHOLDS,
        cv2.NORM_HAMMING,
    )
    assert result.valid, result.reason
    assert result.yaw_deg == pytest.approx(yaw_deg, abs=0.05)
    assert 0.0 < result.sigma_yaw_deg < 0.05
    assert result.inliers == pytest.approx(0.75 * n, abs=3)
    # Yaw only: roll and pitch are level and declared unobserved.
    roll, pitch, _ = rpy_deg_from_matrix(result.R_tractor_from_trailer)
    assert roll == pitch == 0.0 and result.sigma_roll_pitch_deg >= 10.0


def test_topdown_declines_on_unrelated_features() -> None:
    geometry = _geometry("sim")
    rng = np.random.default_rng(4)
    n = 100
    xy_a = np.c_[rng.uniform(-4.0, 4.0, n), -rng.uniform(1.5, 5.0, n)]
    xy_b = np.c_[rng.uniform(-4.0, 4.0, n), -rng.uniform(1.5, 5.0, n)]
    descriptors = _unique_descriptors(n)
    result = estimate_pair(
        "topdown",
        geometry,
        Features(_grid_pixels(geometry, xy_a), descriptors),
        Features(_grid_pixels(geometry, xy_b), descriptors.copy()),
        THRESHOLDS,
        cv2.NORM_HAMMING,
    )
    assert not result.valid
    assert result.reason


def test_too_few_matches_is_an_exit_condition_named_in_the_reason() -> None:
    geometry = _geometry("sim")
    few = Features(np.zeros((5, 2)), _unique_descriptors(5))
    result = estimate_pair("epipolar", geometry, few, few, THRESHOLDS, cv2.NORM_HAMMING)
    assert not result.valid and "min_matches" in result.reason
