"""foxglove.CameraCalibration from a camera's configuration (the `camera/<cam_id>/calibration` key).

    from hitchview.adapters.calibration import camera_calibration
    msg = camera_calibration(vehicle.camera("cam1"), stamp_ns)

Choices (Foxglove's CameraCalibration documentation; ROS CameraInfo conventions where it is silent):
- frame_id: the camera's optical frame (x right, y down, z forward, shared/conventions.md), named
  `<cam_id>_optical` as REP-103 names optical frames; the camera's images carry the same name.
- distortion_model and D, OpenCV's coefficient order: a fisheye camera (OpenCV's equidistant model,
  k1..k4) is `kannala_brandt`, which Foxglove documents as matching OpenCV's fisheye model; a
  pinhole camera is `plumb_bob` (k1, k2, p1, p2, k3) for 0, 4 or 5 coefficients, zero-padded to five
  (OpenCV treats the missing ones as zero, so the padding changes no projection), and
  `rational_polynomial` (k1, k2, p1, p2, k3, k4, k5, k6) for 8.
- K: the raw (distorted) image's intrinsics, row-major; R: identity (monocular, no rectification);
  P: [K | 0], the rectified image of a monocular camera that keeps the raw image's intrinsics.
"""

from __future__ import annotations

import numpy as np

from hitchview.config.vehicle import CameraConfig
from hitchview.msgs.codec import CameraCalibration, timestamp_from_ns

__all__ = [
    "FISHEYE_MODEL",
    "PLUMB_BOB_MODEL",
    "RATIONAL_POLYNOMIAL_MODEL",
    "camera_calibration",
    "camera_frame_id",
    "distortion",
]

OPTICAL_FRAME_SUFFIX = "_optical"
FISHEYE_MODEL = "kannala_brandt"
PLUMB_BOB_MODEL = "plumb_bob"
RATIONAL_POLYNOMIAL_MODEL = "rational_polynomial"
PLUMB_BOB_D_LENGTH = 5
RATIONAL_POLYNOMIAL_D_LENGTH = 8
FISHEYE_D_LENGTH = 4


def camera_frame_id(camera: CameraConfig) -> str:
    """The name of the camera's optical frame (RDF): `<cam_id>_optical`."""
    return f"{camera.id}{OPTICAL_FRAME_SUFFIX}"


def distortion(camera: CameraConfig) -> tuple[str, list[float]]:
    """(Foxglove distortion_model, D) for the camera's model and coefficients (module docstring)."""
    D = [float(v) for v in camera.D]
    if camera.model == "fisheye":
        if len(D) != FISHEYE_D_LENGTH:
            raise ValueError(
                f"camera {camera.id}: fisheye D needs {FISHEYE_D_LENGTH} coefficients, got {len(D)}"
            )
        return FISHEYE_MODEL, D
    if len(D) == RATIONAL_POLYNOMIAL_D_LENGTH:
        return RATIONAL_POLYNOMIAL_MODEL, D
    if len(D) <= PLUMB_BOB_D_LENGTH:
        return PLUMB_BOB_MODEL, D + [0.0] * (PLUMB_BOB_D_LENGTH - len(D))
    raise ValueError(f"camera {camera.id}: pinhole D with {len(D)} coefficients has no Foxglove model")


def camera_calibration(camera: CameraConfig, stamp_ns: int) -> CameraCalibration:
    """The camera's calibration message at `stamp_ns` (ns since the Unix epoch)."""
    model, D = distortion(camera)
    K = camera.K_matrix
    P = np.hstack([K, np.zeros((3, 1))])
    msg = CameraCalibration(
        frame_id=camera_frame_id(camera),
        width=camera.width,
        height=camera.height,
        distortion_model=model,
        D=D,
        K=K.ravel().tolist(),
        R=np.eye(3).ravel().tolist(),
        P=P.ravel().tolist(),
    )
    msg.timestamp.CopyFrom(timestamp_from_ns(stamp_ns))
    return msg
