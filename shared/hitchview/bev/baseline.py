"""The seed's method, kept as the benchmark's baseline and as the reference of the table tests.

Per frame and camera: undistort the whole image with cached maps, warpPerspective it into the BEV
with the plane homography chain of eqs. 3.32-3.42, weight it by a distance transform over its whole
warped mask, and blend all cameras in floating point (eq. 3.47).
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.bev.poses import GroundPlane, PlaneMode, planes_for_mode
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.poses import BodyPoses


def homography_bev_from_image(
    K: NDArray[np.float64],
    T_bev_from_camera: NDArray[np.float64],
    plane: GroundPlane,
    T_pix_from_bev: NDArray[np.float64],
) -> NDArray[np.float64]:
    """H_img^bev = T_world^pix H_plane^world H_img^plane (eq. 3.42) for an undistorted image with K.

    The plane's coordinates use its `axes_in_bev`; the chain does not depend on that choice.
    """
    R_camera_from_bev = T_bev_from_camera[:3, :3].T
    c = T_bev_from_camera[:3, 3]
    e1, e2 = plane.axes_in_bev.T
    # eqs. 3.32-3.36: the plane's axes and origin seen from the camera.
    H_img_from_plane = K @ np.column_stack(
        [R_camera_from_bev @ e1, R_camera_from_bev @ e2, R_camera_from_bev @ (plane.origin_in_bev - c)]
    )
    # eq. 3.41: plane coordinates to level bev (x, y), dropping the height.
    o = plane.origin_in_bev
    H_world_from_plane = np.array([[e1[0], e2[0], o[0]], [e1[1], e2[1], o[1]], [0.0, 0.0, 1.0]])
    return T_pix_from_bev @ H_world_from_plane @ np.linalg.inv(H_img_from_plane)


class SeedBevRenderer:
    """The seed's straightforward pipeline (section 3.5) on the same inputs as BevRenderer."""

    def __init__(self, vehicle: VehicleConfig) -> None:
        self.vehicle = vehicle
        self.size = (vehicle.bev.width, vehicle.bev.height)
        self._undistort_maps: dict[str, tuple[NDArray, NDArray]] = {}
        for cam in vehicle.cameras:
            size = (cam.width, cam.height)
            if cam.model == "fisheye":
                maps = cv2.fisheye.initUndistortRectifyMap(
                    cam.K_matrix, cam.D_vector, np.eye(3), cam.K_matrix, size, cv2.CV_16SC2
                )
            else:
                maps = cv2.initUndistortRectifyMap(
                    cam.K_matrix,
                    cam.D_vector if len(cam.D) else None,
                    np.eye(3),
                    cam.K_matrix,
                    size,
                    cv2.CV_16SC2,
                )
            self._undistort_maps[cam.id] = maps

    def render(
        self,
        images: Mapping[str, NDArray[np.uint8] | None],
        poses: BodyPoses,
        plane_mode: PlaneMode = "tilted",
    ) -> NDArray[np.uint8]:
        planes = planes_for_mode(poses, plane_mode, 0.0)
        acc = np.zeros((self.size[1], self.size[0], 3), np.float32)
        weight_sum = np.zeros((self.size[1], self.size[0]), np.float32)
        ones: dict[tuple[int, ...], NDArray[np.uint8]] = {}  # a 255 mask per image shape
        for cam in self.vehicle.cameras:
            image = images.get(cam.id)
            if image is None:
                continue
            map1, map2 = self._undistort_maps[cam.id]
            undistorted = cv2.remap(image, map1, map2, cv2.INTER_LINEAR)
            H = homography_bev_from_image(
                cam.K_matrix,
                poses.T_bev_from(cam.body) @ cam.T_body_from_camera,
                planes[cam.body],
                self.vehicle.bev.T_pix_from_bev,
            )
            warped = cv2.warpPerspective(undistorted, H, self.size, flags=cv2.INTER_LINEAR)
            mask_src = ones.setdefault(image.shape[:2], np.full(image.shape[:2], 255, np.uint8))
            mask = cv2.warpPerspective(mask_src, H, self.size, flags=cv2.INTER_NEAREST)
            weight = cv2.distanceTransform(mask, cv2.DIST_L2, 3)
            acc += warped.astype(np.float32) * weight[..., None]
            weight_sum += weight
        out = acc / np.maximum(weight_sum, 1e-6)[..., None]
        return np.clip(out, 0, 255).astype(np.uint8)
