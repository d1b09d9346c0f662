"""foxglove.CameraCalibration from camera configs: models, matrices, and OpenCV agreeing with geometry."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hitchview.adapters.calibration import (
    FISHEYE_MODEL,
    PLUMB_BOB_MODEL,
    RATIONAL_POLYNOMIAL_MODEL,
    camera_calibration,
    camera_frame_id,
)
from hitchview.config.vehicle import CameraConfig
from hitchview.geometry.camera import make_camera
from hitchview.msgs import codec
from hitchview.testing import load_shipped

STAMP_NS = 1_700_000_000_123_456_789
WHEEL_LOADER_CAM = load_shipped("wheel-loader").cameras[0]
SIM_CAM = load_shipped("sim").cameras[0]
# Pinhole coefficients of every length OpenCV takes (k1 k2 p1 p2 [k3 [k4 k5 k6]]).
PINHOLE_D = {
    0: (),
    4: (-0.12, 0.03, 0.001, -0.0005),
    5: (-0.12, 0.03, 0.001, -0.0005, -0.004),
    8: (0.4, -0.05, 0.001, -0.0005, 0.002, 0.7, -0.03, 0.01),
}
# A modest pinhole (90 deg across), so that the test points stay inside the distortion's good part.
PINHOLE_K = ((320.0, 0.0, 319.5), (0.0, 320.0, 239.5), (0.0, 0.0, 1.0))


def _pinhole(n_coefficients: int) -> CameraConfig:
    return SIM_CAM.model_copy(
        update={"K": PINHOLE_K, "D": PINHOLE_D[n_coefficients], "width": 640, "height": 480}
    )


def _points_in_camera(max_angle_deg: float) -> np.ndarray:
    """Points (N, 3) in front of the camera, up to max_angle_deg off the optical axis, 1-5 m away."""
    rng = np.random.default_rng(7)
    angle = np.radians(rng.uniform(0.0, max_angle_deg, 200))
    azimuth = rng.uniform(-np.pi, np.pi, 200)
    rays = np.stack([np.sin(angle) * np.cos(azimuth), np.sin(angle) * np.sin(azimuth), np.cos(angle)], -1)
    return rays * rng.uniform(1.0, 5.0, (200, 1))


def _decoded(camera: CameraConfig) -> codec.CameraCalibration:
    """The message as a subscriber sees it: through the codec's bytes."""
    msg = camera_calibration(camera, STAMP_NS)
    decoded = codec.decode("foxglove.CameraCalibration", codec.encode(msg))
    assert isinstance(decoded, codec.CameraCalibration)
    return decoded


def test_fisheye_calibration_fields() -> None:
    msg = _decoded(WHEEL_LOADER_CAM)
    assert codec.ns_from_timestamp(msg.timestamp) == STAMP_NS
    assert msg.frame_id == f"{WHEEL_LOADER_CAM.id}_optical" == camera_frame_id(WHEEL_LOADER_CAM)
    assert (msg.width, msg.height) == (1920, 1080)
    assert msg.distortion_model == FISHEYE_MODEL == "kannala_brandt"
    assert list(msg.D) == list(WHEEL_LOADER_CAM.D)
    assert np.array_equal(np.reshape(msg.K, (3, 3)), WHEEL_LOADER_CAM.K_matrix)
    assert np.array_equal(np.reshape(msg.R, (3, 3)), np.eye(3))
    P = np.reshape(msg.P, (3, 4))
    assert np.array_equal(P[:, :3], WHEEL_LOADER_CAM.K_matrix) and np.array_equal(P[:, 3], np.zeros(3))


@pytest.mark.parametrize(
    ("n_coefficients", "model", "D"),
    [
        (0, PLUMB_BOB_MODEL, (0.0,) * 5),
        (4, PLUMB_BOB_MODEL, (*PINHOLE_D[4], 0.0)),
        (5, PLUMB_BOB_MODEL, PINHOLE_D[5]),
        (8, RATIONAL_POLYNOMIAL_MODEL, PINHOLE_D[8]),
    ],
)
def test_pinhole_distortion_model_follows_the_coefficient_count(
    n_coefficients: int, model: str, D: tuple[float, ...]
) -> None:
    msg = _decoded(_pinhole(n_coefficients))
    assert msg.distortion_model == model
    assert tuple(msg.D) == D


def test_fisheye_message_projects_as_geometry_does() -> None:
    msg = _decoded(WHEEL_LOADER_CAM)
    points = _points_in_camera(80.0)
    K, D = np.reshape(msg.K, (3, 3)), np.array(msg.D)
    opencv_px, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    cam = WHEEL_LOADER_CAM
    ours_px, valid = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height).project(points)
    assert valid.all()
    np.testing.assert_allclose(opencv_px.reshape(-1, 2), ours_px, atol=1e-6)


@pytest.mark.parametrize("n_coefficients", [0, 4, 5, 8])
def test_pinhole_message_projects_as_geometry_does(n_coefficients: int) -> None:
    cam = _pinhole(n_coefficients)
    msg = _decoded(cam)
    points = _points_in_camera(35.0)
    K, D = np.reshape(msg.K, (3, 3)), np.array(msg.D)
    opencv_px, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, D)
    ours_px, valid = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height).project(points)
    assert valid.all()
    np.testing.assert_allclose(opencv_px.reshape(-1, 2), ours_px, atol=1e-6)
    # P of a monocular camera projects an undistorted point like K does.
    P = np.reshape(msg.P, (3, 4))
    homogeneous = np.hstack([points, np.ones((len(points), 1))]) @ P.T
    np.testing.assert_allclose(homogeneous[:, :2] / homogeneous[:, 2:], (points @ K.T)[:, :2] / points[:, 2:])
