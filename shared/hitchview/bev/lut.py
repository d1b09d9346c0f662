"""Per-camera lookup tables: BEV pixel -> raw (distorted) image pixel, in one remap.

The table folds the lens model and the plane geometry together, so a fisheye image is never
undistorted to an intermediate image. It is evaluated exactly on a coarse grid of BEV pixels and
upsampled bilinearly (the mapping is smooth; ../shared/performance-notes.md: a full-resolution
projection costs more than a frame). Near the edge of the lens's field of view the exact mapping
stops existing, so rays beyond it are clamped to the edge angle before projection (the table stays
continuous and interpolates cleanly) and a third channel carries the true ray angle, from which
validity is decided per fine pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.bev.poses import GroundPlane
from hitchview.geometry.camera import CameraModel
from hitchview.geometry.transforms import invert, transform_points

# Clamped rays stay this far inside the field of view so that projection never fails on them.
CLAMP_MARGIN_RAD = 1e-4
# Pixels whose sample point lies outside the image by up to half a pixel still interpolate.
IMAGE_EDGE_MARGIN_PX = 0.5


@dataclass(frozen=True)
class Roi:
    """A rectangle of the BEV grid: columns [col0, col0 + width), rows [row0, row0 + height)."""

    col0: int
    row0: int
    width: int
    height: int

    @property
    def slices(self) -> tuple[slice, slice]:
        return slice(self.row0, self.row0 + self.height), slice(self.col0, self.col0 + self.width)

    def contains(self, other: Roi) -> bool:
        return (
            self.col0 <= other.col0
            and self.row0 <= other.row0
            and other.col0 + other.width <= self.col0 + self.width
            and other.row0 + other.height <= self.row0 + self.height
        )

    def sub(self, other: Roi) -> tuple[slice, slice]:
        """Slices of `other` inside arrays that cover self."""
        r, c = other.row0 - self.row0, other.col0 - self.col0
        return slice(r, r + other.height), slice(c, c + other.width)

    @property
    def empty(self) -> bool:
        return self.width <= 0 or self.height <= 0


@dataclass(frozen=True)
class CameraLut:
    """A remap table over `roi`: map_px (h, w, 2) float32 image (u, v), angle_rad (h, w) float32.

    Validity is decided per part of the table that is used (`valid_into`), so a frame pays only for
    the pixels it renders.
    """

    roi: Roi
    map_px: NDArray[np.float32]
    angle_rad: NDArray[np.float32]
    max_angle_rad: float
    image_size: tuple[int, int]

    def valid_into(self, rows: slice, cols: slice, dst: NDArray[np.uint8]) -> None:
        """Write 255 where the table's pixels rows x cols (local to roi) see the image, else 0."""
        w, h = self.image_size
        low = (-IMAGE_EDGE_MARGIN_PX, -IMAGE_EDGE_MARGIN_PX)
        high = (w - 1 + IMAGE_EDGE_MARGIN_PX, h - 1 + IMAGE_EDGE_MARGIN_PX)
        cv2.inRange(self.map_px[rows, cols], low, high, dst=dst)
        in_fov = cv2.compare(self.angle_rad[rows, cols], self.max_angle_rad, cv2.CMP_LE)
        cv2.bitwise_and(dst, in_fov, dst=dst)

    def valid(self) -> NDArray[np.uint8]:
        """(h, w) uint8 validity of the whole table."""
        out = np.zeros((self.roi.height, self.roi.width), np.uint8)
        self.valid_into(slice(None), slice(None), out)
        return out


def bev_points_on_plane(
    T_world_from_pix: NDArray[np.float64],
    cols: NDArray[np.float64],
    rows: NDArray[np.float64],
    plane: GroundPlane,
) -> NDArray[np.float64]:
    """(len(rows), len(cols), 3) bev-frame points on `plane` straight below/above each BEV pixel."""
    c, r = np.meshgrid(cols, rows)
    x = T_world_from_pix[0, 0] * c + T_world_from_pix[0, 1] * r + T_world_from_pix[0, 2]
    y = T_world_from_pix[1, 0] * c + T_world_from_pix[1, 1] * r + T_world_from_pix[1, 2]
    return np.stack([x, y, plane.height_at(x, y)], axis=-1)


def project_clamped(
    camera: CameraModel, points_in_camera: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Image pixels (..., 2) of points with rays clamped into the field of view, and true angles (...)."""
    X, Y, Z = points_in_camera[..., 0], points_in_camera[..., 1], points_in_camera[..., 2]
    rho = np.hypot(X, Y)
    angle = np.arctan2(rho, Z)
    clamped = np.minimum(angle, camera.max_angle_rad - CLAMP_MARGIN_RAD)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(rho > 0.0, np.sin(clamped) / rho, 0.0)
    rays = np.stack([X * scale, Y * scale, np.cos(clamped)], axis=-1)
    pixels, _ = camera.project(rays)
    return pixels, angle


def compute_lut(
    camera: CameraModel,
    T_bev_from_camera: NDArray[np.float64],
    plane: GroundPlane,
    T_pix_from_world: NDArray[np.float64],
    roi: Roi,
    step_px: int,
) -> CameraLut:
    """The remap table of one camera onto `plane` over `roi` of the BEV grid.

    Coarse nodes sit at fine coordinates (i + 0.5) * step - 0.5, exactly where cv2.resize's
    bilinear upsampling by `step` puts them, so the upsampled table interpolates between exact values.
    """
    h, w = roi.height, roi.width
    size = (camera.width, camera.height)
    if roi.empty:
        return CameraLut(roi, np.zeros((0, 0, 2), np.float32), np.zeros((0, 0), np.float32), 0.0, size)
    camera_centre = T_bev_from_camera[:3, 3]
    height_above_plane = float(plane.normal_in_bev @ (camera_centre - plane.origin_in_bev))
    if height_above_plane <= 0.0:
        # A camera below its plane sees that plane from underneath: nothing it shows is that ground.
        return CameraLut(
            roi, np.full((h, w, 2), -1.0, np.float32), np.full((h, w), np.pi, np.float32), 0.0, size
        )
    nw, nh = -(-w // step_px), -(-h // step_px)
    cols = roi.col0 + (np.arange(nw) + 0.5) * step_px - 0.5
    rows = roi.row0 + (np.arange(nh) + 0.5) * step_px - 0.5
    T_world_from_pix = np.linalg.inv(T_pix_from_world)
    points_in_bev = bev_points_on_plane(T_world_from_pix, cols, rows, plane)
    points_in_camera = transform_points(invert(T_bev_from_camera), points_in_bev)
    pixels, angle = project_clamped(camera, points_in_camera)
    map_nodes = pixels.astype(np.float32)
    angle_nodes = angle.astype(np.float32)
    if step_px > 1:
        fine_size = (nw * step_px, nh * step_px)
        map_nodes = cv2.resize(map_nodes, fine_size, interpolation=cv2.INTER_LINEAR)
        angle_nodes = cv2.resize(angle_nodes, fine_size, interpolation=cv2.INTER_LINEAR)
    # Row/column slices stay views: OpenCV reads strided rows without copying.
    return CameraLut(roi, map_nodes[:h, :w], angle_nodes[:h, :w], camera.max_angle_rad, size)
