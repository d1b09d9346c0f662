"""The view's entity tree and the geometry it draws, without rerun (so it is tested on its own).

Entity tree (the `stamp` timeline is each message's capture stamp):

    world                         3D space = the `bev` frame (FLU: x forward, y left, z up)
    world/<body>                  T_bev_from_<body> from orientation/fused (tractor, trailer)
    world/<body>/box              the body's footprint as a box: tractor red, trailer blue
    world/<body>/<cam_id>         T_body_from_camera (static, the vehicle file)
    world/<body>/<cam_id>/image   the camera's pinhole (frustum) and its images, downscaled
    bev/image                     the BEV image
    plots/<body>/<roll|pitch|yaw>                    the body's IMU angles in its world frame, deg
    plots/articulation/<roll|pitch|yaw>/fused        the fused articulation, deg
    plots/articulation/<roll|pitch|yaw>/visual       the visual estimates (points), deg
    plots/articulation/<roll|pitch|yaw>/imu          trailer relative to tractor from the two IMUs
                                                     (SO(3)), deg: what the filter starts from
    plots/fusion/yaw_bias                            the filter's yaw bias, deg
    plots/visual/confidence                          the visual estimate's confidence
    log/fusion                                       the filter's status changes

The seed's Fig. 4.7 (the filtered yaw with the camera samples as dots) is the view of
plots/articulation/yaw; its Fig. 4.1 (drift countered through the bias) adds plots/fusion/yaw_bias.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from hitchview.adapters.images import scaled_size
from hitchview.config.vehicle import CameraConfig, VehicleConfig
from hitchview.core.vocabulary import BODIES, DECODE_SCALES, BodyName

__all__ = [
    "ANGLES",
    "BEV_IMAGE",
    "BODY_COLORS",
    "FUSION_LOG",
    "TIMELINE",
    "VISUAL_CONFIDENCE",
    "WORLD",
    "YAW_BIAS",
    "BodyBox",
    "CameraView",
    "all_series",
    "articulation_series",
    "body_box",
    "body_box_entity",
    "body_entity",
    "body_series",
    "camera_entity",
    "camera_image_entity",
    "camera_view",
    "decode_scale_for",
]

TIMELINE: Final = "stamp"
WORLD: Final = "world"
BEV_IMAGE: Final = "bev/image"
PLOTS: Final = "plots"
YAW_BIAS: Final = f"{PLOTS}/fusion/yaw_bias"
VISUAL_CONFIDENCE: Final = f"{PLOTS}/visual/confidence"
FUSION_LOG: Final = "log/fusion"
ANGLES: Final = ("roll", "pitch", "yaw")
# The sources of an articulation angle's series.
FUSED: Final = "fused"
VISUAL: Final = "visual"
IMU: Final = "imu"
# RGB: the tractor red and trailer blue.
BODY_COLORS: Final[dict[BodyName, tuple[int, int, int]]] = {
    "tractor": (220, 40, 40),
    "trailer": (40, 90, 230),
}
# A body box is at least this tall, m (the footprint has no height; the cameras sit on the body).
MIN_BODY_HEIGHT_M: Final = 0.5


def body_entity(body: BodyName) -> str:
    return f"{WORLD}/{body}"


def body_box_entity(body: BodyName) -> str:
    return f"{WORLD}/{body}/box"


def camera_entity(camera: CameraConfig) -> str:
    return f"{WORLD}/{camera.body}/{camera.id}"


def camera_image_entity(camera: CameraConfig) -> str:
    return f"{camera_entity(camera)}/image"


def body_series(body: BodyName, angle: str) -> str:
    return f"{PLOTS}/{body}/{angle}"


def articulation_series(angle: str, source: str) -> str:
    return f"{PLOTS}/articulation/{angle}/{source}"


def decode_scale_for(width_px: int, max_width_px: int) -> int:
    """The smallest JPEG decode scale whose image is at most `max_width_px` wide (the largest scale
    when none is)."""
    for scale in DECODE_SCALES:
        if -(-width_px // scale) <= max_width_px:
            return scale
    return DECODE_SCALES[-1]


@dataclass(frozen=True)
class BodyBox:
    """A body's box in its own frame: centre and full size, m."""

    center_m: tuple[float, float, float]
    size_m: tuple[float, float, float]


def body_box(vehicle: VehicleConfig, body: BodyName) -> BodyBox:
    """The footprint from the ground up to the highest camera on the body (at least MIN_BODY_HEIGHT_M)."""
    footprint = getattr(vehicle.bodies, body).footprint
    heights = [cam.position_m[2] for cam in vehicle.cameras if cam.body == body]
    height_m = max([MIN_BODY_HEIGHT_M, *heights])
    return BodyBox(
        center_m=(
            (footprint.x_min_m + footprint.x_max_m) / 2.0,
            (footprint.y_min_m + footprint.y_max_m) / 2.0,
            height_m / 2.0,
        ),
        size_m=(footprint.x_max_m - footprint.x_min_m, footprint.y_max_m - footprint.y_min_m, height_m),
    )


@dataclass(frozen=True)
class CameraView:
    """A camera as the view draws it: its decode scale, image size and rerun's intrinsics for it.

    image_from_camera: K of the downscaled image in rerun's pixel convention (pixel corners on
    integers, so the first pixel's centre is 0.5): OpenCV's K has the centres on integers, so
    c' = (c + 0.5) / scale, f' = f / scale.
    """

    scale: int
    width_px: int
    height_px: int
    image_from_camera: NDArray[np.float64]


def camera_view(camera: CameraConfig, max_width_px: int) -> CameraView:
    scale = decode_scale_for(camera.width, max_width_px)
    width, height = scaled_size(camera.width, camera.height, scale)
    K = camera.K_matrix.copy()
    K[0, 2] += 0.5
    K[1, 2] += 0.5
    K[:2, :] /= scale
    return CameraView(scale, width, height, K)


def all_series() -> tuple[str, ...]:
    """Every time-series entity the view logs."""
    return (
        *(body_series(body, angle) for body in BODIES for angle in ANGLES),
        *(articulation_series(angle, source) for angle in ANGLES for source in (FUSED, VISUAL, IMU)),
        YAW_BIAS,
        VISUAL_CONFIDENCE,
    )
