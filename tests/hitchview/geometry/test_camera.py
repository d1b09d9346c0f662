"""Camera models against OpenCV: projection, unprojection round trips, validity, factory errors."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from hitchview.geometry.camera import (
    FISHEYE_MAX_ANGLE_CAP_DEG,
    PINHOLE_MAX_ANGLE_CAP_DEG,
    CameraModel,
    FisheyeCamera,
    PinholeCamera,
    make_camera,
)

PIXEL_TOLERANCE_PX = 1e-6
NORMALIZED_TOLERANCE = 1e-7

# The wheel loader's real fisheye lens.
LOADER_K = np.array([[730.0, 0.0, 1004.33506], [0.0, 730.0, 534.881456], [0.0, 0.0, 1.0]])
LOADER_D = np.array([-0.03698064, 0.00851613, -0.01319105, 0.00338194])
LOADER_SIZE = (1920, 1080)
# The simulator's pinhole: 150 degrees horizontal field of view on 480 px.
SIM_F = 64.3078
SIM_K = np.array([[SIM_F, 0.0, 240.0], [0.0, SIM_F, 240.0], [0.0, 0.0, 1.0]])
SIM_SIZE = (480, 480)
SIM_FOV_DEG = 150.0

# A generic calibrated pinhole with each OpenCV coefficient count (typical lens magnitudes).
PINHOLE_K = np.array([[610.0, 0.0, 652.5], [0.0, 605.0, 395.25], [0.0, 0.0, 1.0]])
PINHOLE_SIZE = (1280, 800)
PINHOLE_DISTORTIONS = {
    "D0": np.zeros(0),
    "D4": np.array([-0.28, 0.07, 0.0012, -0.0007]),
    "D5": np.array([-0.29, 0.09, 0.0012, -0.0007, -0.004]),
    "D8": np.array([0.5, 0.1, 0.0009, 0.0011, 0.002, 0.8, 0.25, 0.01]),
}


def _random_directions(rng: np.random.Generator, n: int, max_angle_rad: float) -> np.ndarray:
    """n unit vectors uniform on the cap within max_angle_rad of +z."""
    cos_theta = rng.uniform(math.cos(max_angle_rad), 1.0, n)
    phi = rng.uniform(-math.pi, math.pi, n)
    sin_theta = np.sqrt(1.0 - cos_theta**2)
    return np.stack([sin_theta * np.cos(phi), sin_theta * np.sin(phi), cos_theta], axis=-1)


def _pixel_grid(camera: CameraModel, step_px: float) -> np.ndarray:
    u = np.arange(0.0, camera.width, step_px)
    v = np.arange(0.0, camera.height, step_px)
    return np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)


def _loader() -> FisheyeCamera:
    return FisheyeCamera(LOADER_K, LOADER_D, *LOADER_SIZE)


def _pinhole(name: str) -> PinholeCamera:
    return PinholeCamera(PINHOLE_K, PINHOLE_DISTORTIONS[name], *PINHOLE_SIZE)


# -- project against OpenCV ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(PINHOLE_DISTORTIONS))
def test_pinhole_project_matches_opencv(name: str) -> None:
    camera = _pinhole(name)
    rng = np.random.default_rng(1)
    points = _random_directions(rng, 2000, 0.98 * camera.max_angle_rad) * rng.uniform(0.5, 50.0, (2000, 1))
    pixels, valid = camera.project(points)
    expected, _ = cv2.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.D)
    assert valid.all()
    np.testing.assert_allclose(pixels, expected.reshape(-1, 2), rtol=0.0, atol=PIXEL_TOLERANCE_PX)


def test_sim_pinhole_project_matches_opencv() -> None:
    camera = PinholeCamera(SIM_K, None, *SIM_SIZE)
    points = _random_directions(np.random.default_rng(2), 2000, camera.max_angle_rad - 1e-6) * 3.0
    pixels, valid = camera.project(points)
    expected, _ = cv2.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), SIM_K, None)
    assert valid.all()
    np.testing.assert_allclose(pixels, expected.reshape(-1, 2), rtol=0.0, atol=PIXEL_TOLERANCE_PX)


def test_fisheye_project_matches_opencv() -> None:
    camera = _loader()
    # OpenCV's fisheye uses atan(r) of X/Z: it is only right in front of the camera.
    points = _random_directions(np.random.default_rng(3), 2000, math.radians(89.0)) * 7.0
    pixels, valid = camera.project(points)
    expected, _ = cv2.fisheye.projectPoints(
        points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), LOADER_K, LOADER_D
    )
    assert valid.all()
    np.testing.assert_allclose(pixels, expected.reshape(-1, 2), rtol=0.0, atol=PIXEL_TOLERANCE_PX)


def test_project_keeps_leading_shape_and_maps_the_axis_to_the_principal_point() -> None:
    for camera in (_loader(), _pinhole("D8")):
        points = np.zeros((2, 3, 3))
        points[..., 2] = 4.0
        pixels, valid = camera.project(points)
        assert pixels.shape == (2, 3, 2) and valid.shape == (2, 3) and valid.all()
        np.testing.assert_allclose(pixels[0, 0], camera.K[:2, 2], atol=1e-12)
        rays, ray_valid = camera.unproject(pixels)
        assert rays.shape == (2, 3, 3) and ray_valid.all()
        np.testing.assert_allclose(rays[1, 2], [0.0, 0.0, 1.0], atol=1e-12)


# -- unproject ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(PINHOLE_DISTORTIONS))
def test_pinhole_round_trip_and_opencv_undistort(name: str) -> None:
    camera = _pinhole(name)
    pixels = _pixel_grid(camera, 16.0)
    rays, valid = camera.unproject(pixels)
    assert valid.all(), "the default field of view covers the whole image"
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    reprojected, reprojected_valid = camera.project(rays * 2.5)
    assert reprojected_valid.all()
    np.testing.assert_allclose(reprojected, pixels, rtol=0.0, atol=PIXEL_TOLERANCE_PX)

    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    normalized = cv2.undistortPoints(pixels.reshape(-1, 1, 2), camera.K, camera.D, criteria=criteria)
    normalized = normalized.reshape(-1, 2)
    # OpenCV's fixed-point iteration does not always converge: compare where it reprojects.
    check, _ = cv2.projectPoints(
        np.column_stack([normalized, np.ones(len(normalized))]), np.zeros(3), np.zeros(3), camera.K, camera.D
    )
    converged = np.linalg.norm(check.reshape(-1, 2) - pixels, axis=-1) < PIXEL_TOLERANCE_PX
    assert converged.mean() > 0.5
    ours = rays[:, :2] / rays[:, 2:]
    np.testing.assert_allclose(ours[converged], normalized[converged], rtol=0.0, atol=NORMALIZED_TOLERANCE)


def test_fisheye_round_trip_and_opencv_undistort() -> None:
    camera = _loader()
    pixels = _pixel_grid(camera, 12.0)
    rays, valid = camera.unproject(pixels)
    assert valid.all(), "the default field of view covers the whole image"
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    assert rays[:, 2].min() < 0.0, "this lens sees behind its own plane in the image corners"
    reprojected, reprojected_valid = camera.project(rays * 3.0)
    assert reprojected_valid.all()
    np.testing.assert_allclose(reprojected, pixels, rtol=0.0, atol=PIXEL_TOLERANCE_PX)

    # Normalized coordinates exist in front of the camera only; stay clear of 90 degrees.
    front = rays[:, 2] > math.cos(math.radians(80.0))
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    normalized = cv2.fisheye.undistortPoints(
        pixels[front].reshape(-1, 1, 2), LOADER_K, LOADER_D, criteria=criteria
    ).reshape(-1, 2)
    ours = rays[front, :2] / rays[front, 2:]
    np.testing.assert_allclose(ours, normalized, rtol=0.0, atol=NORMALIZED_TOLERANCE)


def test_sim_pinhole_fov_and_round_trip() -> None:
    default = PinholeCamera(SIM_K, [], *SIM_SIZE)
    corner_angle = math.atan(math.hypot(240.0, 240.0) / SIM_F)
    assert corner_angle < default.max_angle_rad < math.radians(PINHOLE_MAX_ANGLE_CAP_DEG)
    pixels = _pixel_grid(default, 4.0)
    rays, valid = default.unproject(pixels)
    assert valid.all()
    reprojected, _ = default.project(rays)
    np.testing.assert_allclose(reprojected, pixels, rtol=0.0, atol=PIXEL_TOLERANCE_PX)

    limited = PinholeCamera(SIM_K, None, *SIM_SIZE, fov_deg=SIM_FOV_DEG)
    assert limited.max_angle_rad == pytest.approx(math.radians(SIM_FOV_DEG / 2.0))
    # The left edge is the 75 degree half field of view (f is rounded: the edge is 4e-6 deg beyond);
    # image corners are beyond it.
    edge_ray, edge_valid = limited.unproject([0.01, 240.0])
    assert edge_valid and math.degrees(math.acos(edge_ray[2])) == pytest.approx(SIM_FOV_DEG / 2.0, abs=1e-2)
    _, corner_valid = limited.unproject([0.0, 0.0])
    assert not corner_valid


# -- validity -----------------------------------------------------------------------------------------


def test_pinhole_rejects_points_behind_beyond_fov_and_non_finite() -> None:
    camera = PinholeCamera(SIM_K, None, *SIM_SIZE, fov_deg=SIM_FOV_DEG)
    inside = math.radians(74.0)
    outside = math.radians(76.0)
    points = np.array(
        [
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],  # behind
            [1.0, 0.0, -1e-9],  # just behind the lens plane
            [math.sin(inside), 0.0, math.cos(inside)],
            [math.sin(outside), 0.0, math.cos(outside)],  # beyond the field of view
            [0.0, 0.0, 0.0],
            [np.nan, 0.0, 1.0],
            [0.0, np.inf, 1.0],
            [0.0, 0.0, np.inf],
        ]
    )
    pixels, valid = camera.project(points)
    np.testing.assert_array_equal(valid, [True, False, False, True, False, False, False, False, False])
    assert np.isnan(pixels[~valid]).all() and np.isfinite(pixels[valid]).all()
    rays, ray_valid = camera.unproject([[np.nan, 1.0], [240.0, np.inf], [240.0, 240.0]])
    np.testing.assert_array_equal(ray_valid, [False, False, True])
    assert np.isnan(rays[:2]).all()


def test_pinhole_fold_marks_points_past_it_invalid() -> None:
    # Strong barrel with k1 alone: r (1 + k1 r^2) peaks at r = 1 / sqrt(-3 k1).
    k1 = -0.3
    camera = PinholeCamera(PINHOLE_K, [k1, 0.0, 0.0, 0.0], *PINHOLE_SIZE)
    fold_radius = 1.0 / math.sqrt(-3.0 * k1)
    assert math.tan(camera.fold_angle_rad) == pytest.approx(fold_radius, rel=1e-9)
    assert camera.max_angle_rad <= camera.fold_angle_rad
    _, valid = camera.project([[0.99 * fold_radius, 0.0, 1.0], [1.01 * fold_radius, 0.0, 1.0]])
    np.testing.assert_array_equal(valid, [True, False])
    # Pixels beyond the fold's image do not unproject; those inside round-trip.
    fold_u = camera.K[0, 2] + camera.K[0, 0] * fold_radius * (1.0 + k1 * fold_radius**2)
    pixels = np.array([[fold_u - 5.0, camera.K[1, 2]], [fold_u + 5.0, camera.K[1, 2]]])
    rays, ray_valid = camera.unproject(pixels)
    np.testing.assert_array_equal(ray_valid, [True, False])
    np.testing.assert_allclose(camera.project(rays[:1])[0], pixels[:1], atol=PIXEL_TOLERANCE_PX)


def test_pinhole_fold_includes_tangential_terms() -> None:
    # Strong rational lens: the radial curve never folds, the tangential terms do near 85 degrees.
    D = np.array([1.8, 0.4, 0.0009, 0.0011, 0.01, 2.1, 1.0, 0.08])
    radial_only = PinholeCamera(PINHOLE_K, D * [1, 1, 0, 0, 1, 1, 1, 1], *PINHOLE_SIZE)
    camera = PinholeCamera(PINHOLE_K, D, *PINHOLE_SIZE)
    assert camera.fold_angle_rad < radial_only.fold_angle_rad
    assert camera.max_angle_rad == camera.fold_angle_rad, "the fold lies inside this image"
    inside = _random_directions(np.random.default_rng(5), 500, camera.fold_angle_rad - 1e-3)
    pixels, valid = camera.project(inside)
    assert valid.all()
    rays, ray_valid = camera.unproject(pixels)
    assert ray_valid.all()
    np.testing.assert_allclose(rays, inside, atol=1e-8)
    beyond = camera.fold_angle_rad + 1e-3
    _, beyond_valid = camera.project([math.sin(beyond), 0.0, math.cos(beyond)])
    assert not beyond_valid


def test_fisheye_beyond_180_degrees_sees_slightly_behind() -> None:
    camera = _loader()
    assert math.radians(90.0) < camera.max_angle_rad <= math.radians(FISHEYE_MAX_ANGLE_CAP_DEG)
    # Towards the farthest image corner (top left), 95 degrees off axis: z < 0 yet on the sensor.
    corner_direction = -camera.K[:2, 2] / np.linalg.norm(camera.K[:2, 2])
    behind = math.radians(95.0)
    point = np.array([*(math.sin(behind) * corner_direction), math.cos(behind)]) * 4.0
    pixels, valid = camera.project(point)
    assert point[2] < 0.0 and valid and camera.inside_image(pixels)
    ray, _ = camera.unproject(pixels)
    np.testing.assert_allclose(ray, point / np.linalg.norm(point), atol=1e-9)

    beyond = np.array([math.sin(camera.max_angle_rad + 1e-3), 0.0, math.cos(camera.max_angle_rad + 1e-3)])
    opposite = np.array([0.0, 0.0, -1.0])
    _, invalid = camera.project(np.stack([beyond, opposite, np.zeros(3), [np.nan, 0.0, 1.0]]))
    assert not invalid.any()

    narrow = FisheyeCamera(LOADER_K, LOADER_D, *LOADER_SIZE, fov_deg=170.0)
    _, narrow_valid = narrow.project(np.stack([point, [0.0, 0.0, 1.0]]))
    np.testing.assert_array_equal(narrow_valid, [False, True])


def test_inside_image_is_separate_from_validity() -> None:
    camera = PinholeCamera(PINHOLE_K, PINHOLE_DISTORTIONS["D5"], *PINHOLE_SIZE)
    pixels = np.array([[0.0, 0.0], [1279.9, 799.9], [-0.1, 10.0], [10.0, 800.0], [np.nan, 1.0]])
    np.testing.assert_array_equal(camera.inside_image(pixels), [True, True, False, False, False])
    # A point in the lens's field of view whose pixel leaves the sensor.
    point = np.array([[0.0, 0.0, 1.0], [1.5, 0.0, 1.0]])
    _, valid = camera.project(point)
    pixels_in, valid_in = camera.project(point, inside_image_only=True)
    np.testing.assert_array_equal(valid, [True, True])
    np.testing.assert_array_equal(valid_in, [True, False])
    assert np.isnan(pixels_in[1]).all()


def test_scaled_camera_matches_a_resized_image() -> None:
    camera = _loader()
    half = camera.scaled(0.5)
    assert (half.width, half.height) == (960, 540)
    assert half.max_angle_rad == pytest.approx(camera.max_angle_rad)
    points = _random_directions(np.random.default_rng(4), 100, math.radians(100.0))
    full_px, _ = camera.project(points)
    half_px, _ = half.project(points)
    np.testing.assert_allclose(half_px, (full_px + 0.5) * 0.5 - 0.5, atol=1e-9)


# -- factory ------------------------------------------------------------------------------------------


def test_make_camera_builds_both_models() -> None:
    assert isinstance(make_camera("fisheye", LOADER_K, LOADER_D, *LOADER_SIZE), FisheyeCamera)
    pinhole = make_camera("pinhole", SIM_K, None, *SIM_SIZE, fov_deg=SIM_FOV_DEG)
    assert isinstance(pinhole, PinholeCamera) and pinhole.D.shape == (0,)


@pytest.mark.parametrize(
    ("kwargs", "parameter"),
    [
        ({"model": "orthographic"}, "model"),
        ({"K": np.eye(2)}, "K"),
        ({"K": [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 1.0, 1.0]]}, "K"),
        ({"K": [[-600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]}, "K"),
        ({"D": [0.1, 0.2, 0.3]}, "D"),
        ({"D": [0.1, 0.2, 0.0, 0.0, 0.1, 0.1]}, "D"),
        ({"model": "fisheye", "D": [0.1, 0.2, 0.3, 0.4, 0.5]}, "D"),
        ({"model": "fisheye", "D": None}, "D"),
        ({"D": [np.nan, 0.0, 0.0, 0.0]}, "D"),
        ({"width": 0}, "width"),
        ({"height": -5}, "height"),
        ({"width": 640.5}, "width"),
        ({"fov_deg": 180.0}, "fov_deg"),
        ({"model": "fisheye", "D": LOADER_D, "fov_deg": -1.0}, "fov_deg"),
    ],
)
def test_make_camera_errors_name_the_parameter(kwargs: dict, parameter: str) -> None:
    arguments = {"model": "pinhole", "K": PINHOLE_K, "D": [], "width": 640, "height": 480} | kwargs
    with pytest.raises(ValueError, match=rf"^{parameter}:"):
        make_camera(**arguments)
