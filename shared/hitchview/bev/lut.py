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

import bisect
import math
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.bev.poses import GroundPlane
from hitchview.config.vehicle import BevGridConfig
from hitchview.core.vocabulary import BodyName
from hitchview.geometry.camera import CameraModel
from hitchview.geometry.transforms import invert, transform_points

# Clamped rays stay this far inside the field of view so that projection never fails on them.
CLAMP_MARGIN_RAD = 1e-4
# Sample points must lie this far inside the image's outermost pixel centres (none: on them is
# fine), so that bilinear interpolation never mixes in the black beyond the image.
IMAGE_EDGE_MARGIN_PX = 0.0
# Work is split into strips of this many rows around what is needed, widened by a margin for
# bilinear interpolation's neighbours. 64 rather than 32: half the OpenCV calls and planning per
# frame for a few more pixels at slanted edges (A/B in one process, frames alternating: wall -6 to
# -12 % in five runs of six, CPU -1 to -3 % on the bench's sweep; 128 cost more CPU than it saved).
STRIP_ROWS_PX = 64
STRIP_MARGIN_PX = 2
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

    def intersection(self, other: Roi) -> Roi:
        """The rectangle both cover (empty when they do not meet)."""
        col0, row0 = max(self.col0, other.col0), max(self.row0, other.row0)
        col1 = min(self.col0 + self.width, other.col0 + other.width)
        row1 = min(self.row0 + self.height, other.row0 + other.height)
        return Roi(col0, row0, max(col1 - col0, 0), max(row1 - row0, 0))


def polygon_spans(
    groups: list[list[NDArray[np.float64]]], width: int, height: int, margin_px: float, rows_px: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Per group of convex polygons (each (N, 2); at least one per group) and band of `rows_px`
    rows: the columns [c0, c1) where any of its polygons comes within `margin_px` of the band, as
    (groups, bands) arrays (c1 <= c0: none). All groups in one pass over their edges."""
    tops = np.arange(0, height, rows_px, dtype=np.float64)
    y_lo = tops - margin_px
    y_hi = np.minimum(tops + rows_px, height) + margin_px
    if not groups:
        return np.zeros((0, tops.size), np.int64), np.zeros((0, tops.size), np.int64)
    # All edges at once, group by group: (E, 2) starts p and ends q.
    polygons = [poly for group in groups for poly in group]
    p = np.concatenate(polygons)
    # Each vertex's successor, wrapping at each polygon's end.
    ends = np.cumsum([len(poly) for poly in polygons])
    successor = np.arange(1, len(p) + 1)
    successor[ends - 1] = np.concatenate([[0], ends[:-1]])
    q = p[successor]
    # Each edge's part inside each row band (bands x edges): clip its y-range, then x at its ends.
    e_lo = np.maximum(np.minimum(p[:, 1], q[:, 1])[None, :], y_lo[:, None])
    e_hi = np.minimum(np.maximum(p[:, 1], q[:, 1])[None, :], y_hi[:, None])
    meets = e_lo <= e_hi
    dy = q[:, 1] - p[:, 1]
    flat = dy == 0.0
    slope = (q[:, 0] - p[:, 0]) / np.where(flat, 1.0, dy)
    x_at_lo = np.where(flat, np.minimum(p[:, 0], q[:, 0]), p[:, 0] + (e_lo - p[:, 1]) * slope)
    x_at_hi = np.where(flat, np.maximum(p[:, 0], q[:, 0]), p[:, 0] + (e_hi - p[:, 1]) * slope)
    starts = np.cumsum([0] + [sum(len(poly) for poly in group) for group in groups[:-1]])
    x_lo = np.minimum.reduceat(np.where(meets, np.minimum(x_at_lo, x_at_hi), np.inf), starts, axis=1)
    x_hi = np.maximum.reduceat(np.where(meets, np.maximum(x_at_lo, x_at_hi), -np.inf), starts, axis=1)
    c0 = np.clip(np.floor(x_lo - margin_px), 0, width)
    c1 = np.clip(np.ceil(x_hi + margin_px) + 1, 0, width)
    return c0.T.astype(np.int64), c1.T.astype(np.int64)


def strips_from_spans(
    c0: NDArray[np.int64], c1: NDArray[np.int64], height: int, rows_px: int
) -> tuple[Roi, list[tuple[slice, slice]]] | None:
    """The Roi and Roi-local strips of per-band column spans [c0, c1) (bands of `rows_px` rows)."""
    used = np.nonzero(c1 > c0)[0]
    if used.size == 0:
        return None
    r0s = used * rows_px
    return bounded_strips(
        np.stack([r0s, np.minimum(r0s + rows_px, height), c0[used], c1[used]], axis=1).tolist()
    )


def bounded_strips(spans: list[list[int]]) -> tuple[Roi, list[tuple[slice, slice]]]:
    """The bounding Roi of grid spans [row0, row1, col0, col1] (in row order), and the spans as
    slices local to it."""
    r_lo, r_hi = min(s[0] for s in spans), max(s[1] for s in spans)
    c_lo, c_hi = min(s[2] for s in spans), max(s[3] for s in spans)
    local = [(slice(a - r_lo, z - r_lo), slice(c - c_lo, d - c_lo)) for a, z, c, d in spans]
    return Roi(c_lo, r_lo, c_hi - c_lo, r_hi - r_lo), local


def split_strips(
    roi: Roi, strips: list[tuple[slice, slice]], row_bounds: list[int]
) -> list[tuple[Roi, list[tuple[slice, slice]]] | None]:
    """Strips (roi-local) grouped by row blocks [row_bounds[b], row_bounds[b + 1]) of the grid.

    Each block gets the bounding Roi of its strips and the strips local to that Roi, or None.
    Strips start on multiples of STRIP_ROWS_PX, so blocks bounded there never cut one.
    """
    blocks: list[list[list[int]]] = [[] for _ in range(len(row_bounds) - 1)]
    for rows, cols in strips:
        r0 = roi.row0 + rows.start
        blocks[bisect.bisect_right(row_bounds, r0) - 1].append(
            [r0, roi.row0 + rows.stop, roi.col0 + cols.start, roi.col0 + cols.stop]
        )
    return [bounded_strips(spans) if spans else None for spans in blocks]


def strips_cover(
    roi: Roi, strips: list[tuple[slice, slice]], other_roi: Roi, other_strips: list[tuple[slice, slice]]
) -> bool:
    """Whether (roi, strips) span every strip of (other_roi, other_strips) (all roi-local; a band
    of STRIP_ROWS_PX rows may hold several strips, each within the band).

    Strips start on fixed rows, so a seam that moved by a fraction of a pixel gives the same
    strips or narrower ones: tables made for the first stay usable.
    """
    # Kept strips by the band of STRIP_ROWS_PX rows they lie in (strips never cross bands).
    kept: dict[int, list[tuple[int, int, int, int]]] = {}
    for r, c in strips:
        r0 = roi.row0 + r.start
        kept.setdefault(r0 // STRIP_ROWS_PX, []).append(
            (r0, roi.row0 + r.stop, roi.col0 + c.start, roi.col0 + c.stop)
        )
    for r, c in other_strips:
        r0, r1 = other_roi.row0 + r.start, other_roi.row0 + r.stop
        c0, c1 = other_roi.col0 + c.start, other_roi.col0 + c.stop
        if not any(
            a <= r0 and r1 <= z and b <= c0 and c1 <= y for a, z, b, y in kept.get(r0 // STRIP_ROWS_PX, [])
        ):
            return False
    return True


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
        table_validity(
            self.map_px[rows, cols], self.angle_rad[rows, cols], self.max_angle_rad, self.image_size, dst
        )

    def valid(self) -> NDArray[np.uint8]:
        """(h, w) uint8 validity of the whole table."""
        out = np.zeros((self.roi.height, self.roi.width), np.uint8)
        self.valid_into(slice(None), slice(None), out)
        return out


@dataclass(frozen=True)
class StripMaps:
    """A camera's fixed-point remap tables over strips of `roi`, ready to sample its raw image.

    strips: roi-local (rows, cols) slices; maps: per strip cv2.convertMaps's (CV_16SC2, CV_16UC1)
    pair; valid: (roi.height, roi.width) uint8, 255 where a strip's table lands in the image
    within the field of view. A frame whose camera pose and strips are those of an earlier frame
    reuses them: only the remap is left.
    """

    roi: Roi
    strips: list[tuple[slice, slice]]
    maps: list[tuple[NDArray[np.int16], NDArray[np.uint16]]]
    valid: NDArray[np.uint8]

    def remap(self, image: NDArray[np.uint8], out: NDArray[np.uint8]) -> None:
        """The image sampled over the strips into out (roi, 3); where `valid` is 0, anything.

        Points beyond the image sample black: no interpolation there reaches past the border.
        """
        for (rows, cols), (map1, map2) in zip(self.strips, self.maps, strict=True):
            cv2.remap(
                image, map1, map2, cv2.INTER_LINEAR, dst=out[rows, cols], borderMode=cv2.BORDER_CONSTANT
            )

    @classmethod
    def from_lut(cls, lut: CameraLut, roi: Roi, strips: list[tuple[slice, slice]]) -> StripMaps:
        """The strips of a table computed over a roi containing `roi`."""
        rs, cs = lut.roi.sub(roi)
        valid = np.zeros((roi.height, roi.width), np.uint8)
        maps = []
        for rows, cols in strips:
            map_px, angle_rad = lut.map_px[rs, cs][rows, cols], lut.angle_rad[rs, cs][rows, cols]
            table_validity(map_px, angle_rad, lut.max_angle_rad, lut.image_size, valid[rows, cols])
            maps.append(cv2.convertMaps(map_px, None, cv2.CV_16SC2))  # type: ignore[call-overload]  # cv2 takes map2=None, its stubs do not
        return cls(roi, strips, maps, valid)


def table_validity(
    map_px: NDArray[np.float32],
    angle_rad: NDArray[np.float32],
    max_angle_rad: float,
    image_size: tuple[int, int],
    dst: NDArray[np.uint8],
) -> None:
    """dst (h, w) = 255 where a table's entries (h, w, 2) land in the image within the field of view."""
    w, h = image_size
    low = (IMAGE_EDGE_MARGIN_PX, IMAGE_EDGE_MARGIN_PX)
    high = (w - 1 - IMAGE_EDGE_MARGIN_PX, h - 1 - IMAGE_EDGE_MARGIN_PX)
    cv2.inRange(map_px, low, high, dst=dst)
    cv2.bitwise_and(dst, cv2.compare(angle_rad, max_angle_rad, cv2.CMP_LE), dst=dst)  # type: ignore[call-overload]  # cv2 takes a scalar src2, its stubs do not


def bev_xy_of_pixels(
    T_bev_from_pix: NDArray[np.float64], cols: NDArray, rows: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """bev-frame x, y (metres) of BEV pixel coordinates (broadcastable arrays of columns and rows)."""
    x = T_bev_from_pix[0, 0] * cols + T_bev_from_pix[0, 1] * rows + T_bev_from_pix[0, 2]
    y = T_bev_from_pix[1, 0] * cols + T_bev_from_pix[1, 1] * rows + T_bev_from_pix[1, 2]
    return x, y


def points_on_plane(
    T_bev_from_pix: NDArray[np.float64], cols: NDArray, rows: NDArray, plane: GroundPlane
) -> NDArray[np.float64]:
    """(..., 3) bev-frame points on `plane` straight below/above BEV pixel coordinates (cols, rows)."""
    x, y = bev_xy_of_pixels(T_bev_from_pix, cols, rows)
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
    T_pix_from_bev: NDArray[np.float64],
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
    # cast: numpy's stubs type inv() as floating[Any]; float64 in, float64 out
    T_bev_from_pix = cast("NDArray[np.float64]", np.linalg.inv(T_pix_from_bev))

    def exact(cols: NDArray, rows: NDArray) -> tuple[NDArray, NDArray]:
        """Exact table values at full-grid BEV pixel coordinates (broadcastable arrays)."""
        points = transform_points(T_camera_from_bev, points_on_plane(T_bev_from_pix, cols, rows, plane))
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
    # cast: OpenCV's stubs return MatLike (no dtype); resize keeps float32
    map_fine = cast(
        "NDArray[np.float32]",
        cv2.resize(pixels.astype(np.float32), fine_size, interpolation=cv2.INTER_LINEAR),
    )
    angle_fine = cast(
        "NDArray[np.float32]", cv2.resize(angle.astype(np.float32), fine_size, interpolation=cv2.INTER_LINEAR)
    )  # as above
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


# A camera's plane table is first searched on this coarse grid for where the camera sees.
PLANE_TABLE_SEARCH_STEP_M = 0.25
# Margin (m) kept around what the coarse search found, so the table's edge never cuts a view.
PLANE_TABLE_MARGIN_M = 0.5
# A perspective table warp is valid only where its w exceeds this (rays that meet the camera's own
# plane in front of it).
PERSPECTIVE_MIN_W = 1e-9
# Plane-table value where the camera does not see: so far outside the image that a bilinear mix
# with even the smallest weight OpenCV's fixed-point interpolation uses (1/1024) stays outside.
SENTINEL_PX = -1.0e7


@dataclass(frozen=True)
class PlaneTable:
    """A camera's fixed view of its own body's ground plane (z_body = 0).

    A camera is rigid on its body, so where it sees each point of that plane never changes; per
    frame only the (affine) map from BEV pixels to plane points does. So a frame warps this table
    affinely into the BEV (a fast OpenCV path) and remaps the image once through the result,
    instead of projecting through the lens again.

    map_px: (h, w, 2) float32 image (u, v) of each plane-grid pixel, SENTINEL_PX where the camera
    does not see (outside the image or the field of view), so that any interpolation touching such
    a pixel lands outside the image and is invalid; T_pix_from_body: 3x3 body (x, y, 1) metres ->
    plane-grid (column, row, 1), laid out as the BEV (up = +x, right = -y); image_size: (w, h).
    """

    map_px: NDArray[np.float32]
    T_pix_from_body: NDArray[np.float64]
    image_size: tuple[int, int]

    def scaled(self, scale: int) -> PlaneTable:
        """The table for the camera's images decoded at 1/scale (CameraModel.scaled(1 / scale)).

        A reduced image's pixel u' covers full-scale pixels [scale u', scale (u' + 1)), so
        u' = (u + 0.5) / scale - 0.5; the sentinel stays far outside the image.
        """
        valid = self.map_px[..., :1] > SENTINEL_PX / 2
        map_px = np.where(valid, (self.map_px + 0.5) / scale - 0.5, np.float32(SENTINEL_PX)).astype(
            np.float32
        )
        w, h = self.image_size
        return PlaneTable(map_px, self.T_pix_from_body, (-(-w // scale), -(-h // scale)))

    def affine_from_bev_pixels(
        self,
        T_bev_from_body: NDArray[np.float64],
        own_plane: GroundPlane,
        T_bev_from_pix: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """(2, 3): plane-grid (column, row) of BEV pixel (c, r, 1), with the body at T_bev_from_body."""
        return self.affine_from_body(body_from_bev_pixels(T_bev_from_body, own_plane, T_bev_from_pix))

    def affine_from_body(self, A_body_from_bev_px: NDArray[np.float64]) -> NDArray[np.float64]:
        """(2, 3): plane-grid (column, row) of BEV pixel (c, r, 1), from body_from_bev_pixels."""
        M = self.T_pix_from_body[:2, :2]
        A = M @ A_body_from_bev_px
        A[:, 2] += self.T_pix_from_body[:2, 2]
        return A

    def perspective_from_bev_pixels(
        self,
        T_bev_from_body: NDArray[np.float64],
        T_bev_from_camera: NDArray[np.float64],
        plane: GroundPlane,
        T_bev_from_pix: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """(3, 3): plane-grid (column, row, w) of BEV pixel (c, r, 1) projected onto `plane` (another
        body's), for the camera at T_bev_from_camera on this table's body at T_bev_from_body.

        The camera sees the point X of `plane` below a BEV pixel along the ray from its centre C
        that meets its own body's plane at Y = C + t (X - C): the same image pixel, so its fixed
        table applies at Y. X is affine in the pixel, and Y a perspective map of X: plane to plane
        through a point. w > 0 exactly where t > 0 (Y in front of the camera along the ray).
        """
        cols, rows = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
        X = points_on_plane(T_bev_from_pix, cols, rows, plane)
        C = T_bev_from_camera[:3, 3]
        # X - C = M (c, r, 1).
        M = np.column_stack([X[1] - X[0], X[2] - X[0], X[0] - C])
        R, origin = T_bev_from_body[:3, :3], T_bev_from_body[:3, 3]
        normal = R[:, 2]
        height_m = float(normal @ (C - origin))
        # t = -height / (n . (X - C)); Y - origin = ((C - origin) n^T M - height M) p / (n^T M p).
        numerator = R.T @ (np.outer(C - origin, normal @ M) - height_m * M)
        denominator = normal @ M
        top = self.T_pix_from_body[:2, :2] @ numerator[:2] + np.outer(
            self.T_pix_from_body[:2, 2], denominator
        )
        # n^T M p < 0 where t > 0 (the camera is above its plane): flipped so that w > 0 there.
        return -np.vstack([top, denominator])

    def _warp(self, A: NDArray[np.float64], size: tuple[int, int]) -> NDArray[np.float32]:
        """The table warped through A (2x3 affine or 3x3 perspective: output pixel -> table pixel)
        to `size` (w, h), the sentinel beyond it and, for a perspective, where w <= 0."""
        border = (SENTINEL_PX, SENTINEL_PX)
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        # cast: OpenCV's stubs return MatLike (no dtype); the warps keep the table's float32 (types
        # quoted in the per-frame casts: subscripting one costs microseconds at run time)
        if A.shape[0] == 2:
            return cast(
                "NDArray[np.float32]",
                cv2.warpAffine(
                    self.map_px, A, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=border
                ),
            )
        out = cast(
            "NDArray[np.float32]",
            cv2.warpPerspective(
                self.map_px, A, size, flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=border
            ),
        )
        cols, rows = np.arange(size[0], dtype=np.float64), np.arange(size[1], dtype=np.float64)
        w = A[2, 0] * cols[None, :] + A[2, 1] * rows[:, None] + A[2, 2]
        out[w <= PERSPECTIVE_MIN_W] = SENTINEL_PX
        return out

    def strip_maps(
        self,
        A_plane_from_bev_px: NDArray[np.float64],
        roi: Roi,
        strips: list[tuple[slice, slice]],
        map_step_px: int = 1,
    ) -> StripMaps:
        """The camera's remap tables over `strips` (roi-local), through the affine BEV -> plane map
        (or, for a camera projected onto another body's plane, the perspective one).

        The table, warped affinely, gives the roi's remap table. With map_step_px > 1 the warp
        samples every map_step_px-th pixel and cv2.resize interpolates the rest: the table is
        smooth, and a resize costs a fraction of a warp.
        """
        w, h = self.image_size
        map_px = self._table_over(A_plane_from_bev_px, roi, map_step_px)
        valid = np.zeros((roi.height, roi.width), np.uint8)
        maps = []
        for rows, cols in strips:
            # Fixed-point maps: their conversion and remap cost less than remap converting as it goes.
            map1, map2 = cv2.convertMaps(map_px[rows, cols], None, cv2.CV_16SC2)  # type: ignore[call-overload]  # cv2 takes map2=None, its stubs do not
            # map1 holds each sample point's pixel cell; bilinear interpolation reads the cell's
            # corner pixels, all inside the image for cells [0, w - 1) x [0, h - 1).
            cv2.inRange(map1, (0, 0), (w - 2, h - 2), dst=valid[rows, cols])
            maps.append((map1, map2))
        return StripMaps(roi, strips, maps, valid)

    def _table_over(
        self, A_plane_from_bev_px: NDArray[np.float64], roi: Roi, step: int
    ) -> NDArray[np.float32]:
        """(roi.height, roi.width, 2) remap table over `roi`, warped on every step-th pixel
        (A: 2x3 affine or 3x3 perspective, BEV pixel -> table pixel)."""
        A = A_plane_from_bev_px.copy()
        if step == 1:
            A[:, 2] += A[:, :2] @ (roi.col0, roi.row0)
            return self._warp(A, (roi.width, roi.height))
        # Nodes sit on the grid's own lattice, grid pixel (j + 0.5) step - 0.5 for node j, where
        # cv2.resize by `step` puts its samples: any roi gets the same table values, so that
        # how the grid is cut into rois never changes the picture. The roi's first and last
        # pixels lie between nodes (cv2.resize clamps beyond its outermost ones).
        j0 = math.floor((roi.col0 + 0.5) / step - 0.5)
        i0 = math.floor((roi.row0 + 0.5) / step - 0.5)
        j1 = math.ceil((roi.col0 + roi.width - 0.5) / step - 0.5)
        i1 = math.ceil((roi.row0 + roi.height - 0.5) / step - 0.5)
        A[:, 2] += A[:, :2] @ ((j0 + 0.5) * step - 0.5, (i0 + 0.5) * step - 0.5)
        A[:, :2] *= step
        # One warp and one resize over the whole roi: per-strip calls would cost more in
        # overhead than the pixels between the strips.
        nodes = self._warp(A, (j1 - j0 + 1, i1 - i0 + 1))
        # cast: OpenCV's stubs return MatLike (no dtype); resize keeps float32
        fine = cast(
            "NDArray[np.float32]",
            cv2.resize(nodes, (nodes.shape[1] * step, nodes.shape[0] * step), interpolation=cv2.INTER_LINEAR),
        )
        # Fine pixel f of the resized table is grid pixel f + node 0's lattice index x step.
        c, r = roi.col0 - j0 * step, roi.row0 - i0 * step
        return fine[r : r + roi.height, c : c + roi.width]


def body_from_bev_pixels(
    T_bev_from_body: NDArray[np.float64], own_plane: GroundPlane, T_bev_from_pix: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(2, 3): body (x, y) metres of the point on the body's own plane below BEV pixel (c, r, 1).

    BEV pixel -> bev (x, y) -> the body's plane below it (z affine in x, y) -> body (x, y): every
    step is affine, so three points give the composition exactly. One per body serves all its
    cameras' plane tables (PlaneTable.affine_from_body).
    """
    cols, rows = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    points_in_bev = points_on_plane(T_bev_from_pix, cols, rows, own_plane)
    xy = transform_points(invert(T_bev_from_body), points_in_bev)[:, :2]
    return np.column_stack([xy[1] - xy[0], xy[2] - xy[0], xy[0]])


def compute_plane_table(
    camera: CameraModel,
    T_body_from_camera: NDArray[np.float64],
    body: BodyName,
    reach_m: float,
    m_per_px: float,
    step_px: int,
    tolerance_px: float,
) -> PlaneTable:
    """The camera's table over its body's ground plane within `reach_m` of the body origin.

    The table covers only where the camera sees (found on a coarse grid first), at `m_per_px`;
    `compute_lut` fills it as it fills a BEV table, with the body frame as the `bev` frame.
    """
    own_plane = GroundPlane(np.zeros(3), np.array([0.0, 0.0, 1.0]), body)
    search = _grid((-reach_m, reach_m), (-reach_m, reach_m), PLANE_TABLE_SEARCH_STEP_M)
    coarse = compute_lut(
        camera,
        T_body_from_camera,
        own_plane,
        search.T_pix_from_bev,
        Roi(0, 0, search.width, search.height),
        1,
    )
    rows, cols = np.nonzero(coarse.valid())
    if rows.size == 0:
        rows, cols = np.zeros(1, np.intp), np.zeros(1, np.intp)
    # Search pixel (c, r) is centred on body x = x_max - (r + 0.5) step, y = y_max - (c + 0.5) step.
    step, margin = PLANE_TABLE_SEARCH_STEP_M, PLANE_TABLE_MARGIN_M
    forward_m = (reach_m - (rows.max() + 1) * step - margin, reach_m - rows.min() * step + margin)
    left_m = (reach_m - (cols.max() + 1) * step - margin, reach_m - cols.min() * step + margin)
    table = _grid(forward_m, left_m, m_per_px)
    lut = compute_lut(
        camera,
        T_body_from_camera,
        own_plane,
        table.T_pix_from_bev,
        Roi(0, 0, table.width, table.height),
        step_px,
        tolerance_px,
    )
    map_px = np.where(lut.valid()[..., None] > 0, lut.map_px, np.float32(SENTINEL_PX)).astype(np.float32)
    return PlaneTable(map_px, table.T_pix_from_bev, (camera.width, camera.height))


def _grid(forward_m: tuple[float, float], left_m: tuple[float, float], m_per_px: float) -> BevGridConfig:
    """A grid laid out as the BEV's; unvalidated, since tables may be larger than a BEV may."""
    return BevGridConfig.model_construct(forward_m=forward_m, left_m=left_m, m_per_px=m_per_px)
