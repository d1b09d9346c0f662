"""Marker scenes on each body's ground plane, ray-cast into the cameras: the BEV's accuracy ground truth.

Independent of the BEV code: each pixel's ray is unprojected through the lens model and intersected
with the body's plane, never produced through the BEV projection or its tables. Tests (through
`hitchview.testing`) and `hitchview bench bev` share them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import VehicleConfig
from hitchview.geometry.camera import make_camera
from hitchview.geometry.rotations import matrix_from_rpy_deg
from hitchview.geometry.transforms import make_transform

__all__ = [
    "BACKGROUND_GREY",
    "MARKER_GREY",
    "MarkerScene",
    "RaycastImage",
    "marker_grid",
    "raycast_plane_image",
    "true_body_transforms",
]

BACKGROUND_GREY = 70
MARKER_GREY = 235


def true_body_transforms(
    vehicle: VehicleConfig,
    tractor_rpy_deg: tuple[float, float, float],
    trailer_rpy_deg: tuple[float, float, float],
) -> dict[str, NDArray[np.float64]]:
    """T_bev_from_body of both bodies, composed here independently of hitchview.bev.poses."""
    R_world_from_tractor = matrix_from_rpy_deg(*tractor_rpy_deg)
    R_world_from_trailer = matrix_from_rpy_deg(*trailer_rpy_deg)
    level = matrix_from_rpy_deg(0.0, 0.0, -tractor_rpy_deg[2])
    R_bev_from_tractor = level @ R_world_from_tractor
    R_bev_from_trailer = level @ R_world_from_trailer
    hitch_in_bev = R_bev_from_tractor @ np.array(vehicle.hitch.position_in_tractor_m)
    trailer_in_bev = hitch_in_bev + R_bev_from_trailer @ np.array(vehicle.hitch.trailer_origin_in_hitch_m)
    return {
        "tractor": make_transform(R_bev_from_tractor, np.zeros(3)),
        "trailer": make_transform(R_bev_from_trailer, trailer_in_bev),
    }


@dataclass(frozen=True)
class MarkerScene:
    """Bright disks of `radius_m` on each body's ground plane, on a regular grid of bev (x, y).

    Marker (i, j) sits straight below/above bev (x0 + i * spacing, y0 + j * spacing).
    """

    origin_xy: tuple[float, float]
    spacing_m: float
    shape: tuple[int, int]
    radius_m: float

    @property
    def markers_xy(self) -> NDArray[np.float64]:
        """(N, 2) bev positions, index i * shape[1] + j."""
        i, j = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        x = self.origin_xy[0] + i.ravel() * self.spacing_m
        y = self.origin_xy[1] + j.ravel() * self.spacing_m
        return np.stack([x, y], axis=-1)


def marker_grid(vehicle: VehicleConfig, spacing_m: float, radius_m: float, margin_m: float) -> MarkerScene:
    """Markers on a regular grid over the BEV extents, at least `margin_m` inside the grid's edges."""
    (x0, x1), (y0, y1) = vehicle.bev.forward_m, vehicle.bev.left_m
    nx = int((x1 - x0 - 2 * margin_m) // spacing_m) + 1
    ny = int((y1 - y0 - 2 * margin_m) // spacing_m) + 1
    return MarkerScene((x0 + margin_m, y0 + margin_m), spacing_m, (nx, ny), radius_m)


@dataclass(frozen=True)
class RaycastImage:
    """A ray-cast BGR image and, per marker, how many image pixels show it (resolution it is seen at)."""

    image: NDArray[np.uint8]
    marker_pixels: NDArray[np.int64]


def raycast_plane_image(
    vehicle: VehicleConfig,
    camera_id: str,
    T_bev_from_body: NDArray[np.float64],
    scene: MarkerScene,
    supersample: int = 2,
) -> RaycastImage:
    """The camera's image of its own body's ground plane with the scene's markers, ray-cast.

    Each (sub)pixel's ray is unprojected through the lens model and intersected with the plane
    z_body = 0; rays that miss it (or point away) see black. Marker disks are placed on the plane
    straight below/above their bev (x, y).
    """
    cam = vehicle.camera(camera_id)
    model = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height, cam.fov_deg)
    T_bev_from_camera = T_bev_from_body @ cam.T_body_from_camera
    n = T_bev_from_body[:3, 2]
    o = T_bev_from_body[:3, 3]
    c = T_bev_from_camera[:3, 3]
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    image = np.zeros((cam.height, cam.width), np.float64)
    count = scene.shape[0] * scene.shape[1]
    marker_samples = np.zeros(count, np.int64)
    u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
    for du in offsets:
        for dv in offsets:
            rays, valid = model.unproject(np.stack([u + du, v + dv], axis=-1))
            d = rays @ T_bev_from_camera[:3, :3].T
            with np.errstate(invalid="ignore", divide="ignore"):
                t = (n @ (o - c)) / (d @ n)
            hit = valid & np.isfinite(t) & (t > 0)
            points = c + d * np.where(hit, t, 0.0)[..., None]
            index = _marker_at(points, scene, n, o)
            inside = hit & (index >= 0)
            sample = np.where(hit, float(BACKGROUND_GREY), 0.0)
            sample[inside] = MARKER_GREY
            image += sample
            marker_samples += np.bincount(index[inside], minlength=count)
    grey = np.clip(image / supersample**2 + 0.5, 0, 255).astype(np.uint8)
    # cast: OpenCV's stubs return MatLike (no dtype); GRAY2BGR of uint8 is uint8
    return RaycastImage(
        cast(NDArray[np.uint8], cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)), marker_samples // supersample**2
    )


def _marker_at(
    points: NDArray[np.float64], scene: MarkerScene, normal: NDArray[np.float64], origin: NDArray[np.float64]
) -> NDArray[np.int64]:
    """(H, W) index of the marker disk each plane point lies in, -1 for none.

    The candidate is the grid marker nearest in xy; its centre is lifted onto the plane and the
    disk test is done in 3D, so disks are round on the tilted plane.
    """
    gi = np.rint((points[..., 0] - scene.origin_xy[0]) / scene.spacing_m)
    gj = np.rint((points[..., 1] - scene.origin_xy[1]) / scene.spacing_m)
    ok = (gi >= 0) & (gi < scene.shape[0]) & (gj >= 0) & (gj < scene.shape[1])
    mx = scene.origin_xy[0] + gi * scene.spacing_m
    my = scene.origin_xy[1] + gj * scene.spacing_m
    mz = origin[2] - (normal[0] * (mx - origin[0]) + normal[1] * (my - origin[1])) / normal[2]
    dist2 = (points[..., 0] - mx) ** 2 + (points[..., 1] - my) ** 2 + (points[..., 2] - mz) ** 2
    inside = ok & (dist2 <= scene.radius_m**2)
    return np.where(inside, gi * scene.shape[1] + gj, -1).astype(np.int64)
