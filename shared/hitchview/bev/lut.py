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
# The upsampled table may differ from the exact mapping by at most this much (image pixels).
DEFAULT_LUT_TOLERANCE_PX = 0.05
# The bilinear error peaks near a cell's centre; checking the centre against a tighter bound
# leaves room for the rest of the cell.
CELL_CENTRE_SAFETY = 0.5
# A cell whose four corners all fall this far beyond one image edge cannot reach into the image.
CELL_OUTSIDE_MARGIN_PX = 2.0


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


def bev_xy_of_pixels(
    T_world_from_pix: NDArray[np.float64], cols: NDArray, rows: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """bev-frame x, y (metres) of BEV pixel coordinates (broadcastable arrays of columns and rows)."""
    x = T_world_from_pix[0, 0] * cols + T_world_from_pix[0, 1] * rows + T_world_from_pix[0, 2]
    y = T_world_from_pix[1, 0] * cols + T_world_from_pix[1, 1] * rows + T_world_from_pix[1, 2]
    return x, y


def points_on_plane(
    T_world_from_pix: NDArray[np.float64], cols: NDArray, rows: NDArray, plane: GroundPlane
) -> NDArray[np.float64]:
    """(..., 3) bev-frame points on `plane` straight below/above BEV pixel coordinates (cols, rows)."""
    x, y = bev_xy_of_pixels(T_world_from_pix, cols, rows)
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
    tolerance_px: float = DEFAULT_LUT_TOLERANCE_PX,
) -> CameraLut:
    """The remap table of one camera onto `plane` over `roi` of the BEV grid.

    Coarse nodes sit where cv2.resize's bilinear upsampling by `step_px` puts them, so the
    upsampled table interpolates between exact values; cells whose centre is off by more than
    `tolerance_px` (in image pixels) are then evaluated exactly.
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
    T_camera_from_bev = invert(T_bev_from_camera)
    T_world_from_pix = np.linalg.inv(T_pix_from_world)

    def exact(cols: NDArray, rows: NDArray) -> tuple[NDArray, NDArray]:
        """Exact table values at full-grid BEV pixel coordinates (broadcastable arrays)."""
        points = transform_points(T_camera_from_bev, points_on_plane(T_world_from_pix, cols, rows, plane))
        return project_clamped(camera, points)

    if step_px == 1:
        pixels, angle = exact(roi.col0 + np.arange(w)[None, :], roi.row0 + np.arange(h)[:, None])
        return CameraLut(roi, pixels.astype(np.float32), angle.astype(np.float32), camera.max_angle_rad, size)
    # Nodes k = -1 .. n at local coordinate (k + 0.5) * step - 0.5: one node beyond each edge so that
    # every pixel of the roi lies between nodes (cv2.resize clamps outside its outermost nodes).
    nw, nh = -(-w // step_px) + 2, -(-h // step_px) + 2
    node_cols = roi.col0 + (np.arange(nw) - 0.5) * step_px - 0.5
    node_rows = roi.row0 + (np.arange(nh) - 0.5) * step_px - 0.5
    pixels, angle = exact(node_cols[None, :], node_rows[:, None])
    fine_size = (nw * step_px, nh * step_px)
    map_fine = cv2.resize(pixels.astype(np.float32), fine_size, interpolation=cv2.INTER_LINEAR)
    angle_fine = cv2.resize(angle.astype(np.float32), fine_size, interpolation=cv2.INTER_LINEAR)
    # Where the bilinear table is off by more than the tolerance at a cell's centre (near the edge
    # of the field of view, where rays are clamped, or where a wide lens stretches the image),
    # that cell is evaluated exactly, pixel by pixel.
    centre_cols = 0.5 * (node_cols[:-1] + node_cols[1:])
    centre_rows = 0.5 * (node_rows[:-1] + node_rows[1:])
    centre_exact, _ = exact(centre_cols[None, :], centre_rows[:, None])
    corner_mean = 0.25 * (pixels[:-1, :-1] + pixels[1:, :-1] + pixels[:-1, 1:] + pixels[1:, 1:])
    error_px = np.linalg.norm(centre_exact - corner_mean, axis=-1)
    # Cells wholly outside the field of view or the image are invalid whatever their error.
    corners_out = _all_corners(angle > camera.max_angle_rad)
    for coord, limit in ((pixels[..., 0], camera.width), (pixels[..., 1], camera.height)):
        corners_out |= _all_corners(coord < -CELL_OUTSIDE_MARGIN_PX)
        corners_out |= _all_corners(coord > limit + CELL_OUTSIDE_MARGIN_PX)
    ci, cj = np.nonzero(~(error_px <= tolerance_px * CELL_CENTRE_SAFETY) & ~corners_out)
    if ci.size:
        local = np.arange(step_px)
        # Fine (resized) index of the cell's first pixel: node k sits at fine (k + 0.5) * step - 0.5.
        r = (ci[:, None, None] * step_px + step_px // 2 + local[None, :, None]).repeat(step_px, axis=2)
        c = (cj[:, None, None] * step_px + step_px // 2 + local[None, None, :]).repeat(step_px, axis=1)
        inside = (r < fine_size[1]) & (c < fine_size[0])
        r, c = r[inside], c[inside]
        # Fine index f is local coordinate f - step, so grid coordinate roi origin + f - step.
        cell_pixels, cell_angle = exact(roi.col0 + c - step_px, roi.row0 + r - step_px)
        map_fine[r, c] = cell_pixels
        angle_fine[r, c] = cell_angle
    # Row/column slices stay views: OpenCV reads strided rows without copying.
    crop = (slice(step_px, step_px + h), slice(step_px, step_px + w))
    return CameraLut(roi, map_fine[crop], angle_fine[crop], camera.max_angle_rad, size)


def _all_corners(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """(h - 1, w - 1): cells of a node grid (h, w) where the mask holds at all four corners."""
    return mask[:-1, :-1] & mask[1:, :-1] & mask[:-1, 1:] & mask[1:, 1:]
