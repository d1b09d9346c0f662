"""Simulated worlds: a seeded textured terrain with a ground-truth height function, and objects.

Frame `world`: z up along gravity, x east-ish, metres; the world is square, centred on the origin.
A world is made once from (name, seed) and is then read-only:

- `height_m(x, y)`: the analytic ground height (vectorised, any shape);
- `height_grid`: (h, dh/dx, dh/dy) rasterised for the ray caster (`sample_height`);
- `texture`: the ground's colour (BGR uint8) at `texel_m` per pixel, already shaded (Lambert with a
  fixed sun, which does not depend on the viewer), with a mip pyramid against aliasing;
- `objects`: boxes (parked cars), cylinders and cones (trees) standing on the ground, with
  analytic ray intersection (`hitchview.sim.raycast`);
- `marks_xy`: world (x, y) of corners of painted ground marks, for position-error scoring;
- `sites`: named places where a vehicle stands in the benchmark (its hitch point, tractor heading
  and articulation). At the seed's table sites the terrain is two planes that meet under the hitch,
  so that a vehicle parked there has the tilts of the seed's Tables 4.1-4.3.

Textures are procedural: seeded value noise at a few octaves (asphalt grain, gravel, grass) plus
markings drawn as analytic shapes with cv2 on the raster. The `bare` world is the exception on
purpose: flat, even ground of a few grey levels of noise, no marks, no objects, where a visual
estimator finds few or no reliable features (the filter then has to live on its IMUs). Everything
random comes from numpy.random.Generator(seed), so a world is identical for the same (name, seed).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.geometry.rotations import matrix_from_rpy_deg
from hitchview.seed import SEED_ORIENTATIONS_DEG

FloatArray = NDArray[np.float64]
HeightFn = Callable[[FloatArray, FloatArray], FloatArray]
_PixelT = TypeVar("_PixelT", bound=np.integer[Any] | np.floating[Any])  # what cv2.remap takes
_FloatT = TypeVar("_FloatT", np.float32, np.float64)

WORLD_NAMES: tuple[str, ...] = ("parking", "tilted_road", "hill", "crest", "bare")

# Ground texture resolution: finer than every BEV grid shipped (2.0 and 2.5 cm/px).
DEFAULT_TEXEL_M = 0.02
# Half side of the square world (m): room for every manoeuvre plus the BEV's 15 m reach.
DEFAULT_HALF_EXTENT_M = 36.0
# The ray caster's height raster (m/px): the terrain is smooth at this scale.
HEIGHT_RASTER_M = 0.05
# Mip levels of the texture (each half the resolution of the one before).
MIP_LEVELS = 5
# Fixed sun (world, unit after normalising): from above, slightly south-west.
SUN_DIRECTION = np.array([0.35, 0.25, 0.9])
AMBIENT = 0.35
# Sky seen by rays that hit nothing (BGR).
SKY_BGR = (235, 206, 170)
MARKING_BGR = (228, 232, 232)
YELLOW_BGR = (40, 200, 230)
# Two-plane sites: the planes blend over this half width across the fold under the hitch (m), and
# the site's planes replace the base terrain within SITE_INNER_M of the hitch, fading out by SITE_OUTER_M.
SITE_FOLD_HALF_WIDTH_M = 0.12
SITE_INNER_M = 16.0
SITE_OUTER_M = 24.0


@dataclass(frozen=True)
class Site:
    """Where the benchmark parks a vehicle: its hitch point (world xy), tractor heading, articulation."""

    name: str
    hitch_xy: tuple[float, float]
    tractor_heading_deg: float
    articulation_deg: float


@dataclass(frozen=True)
class Box:
    """An oriented box standing on the ground (a parked car): centre xy, yaw, half sizes (m)."""

    center_xy: tuple[float, float]
    yaw_rad: float
    half_size_m: tuple[float, float, float]
    base_z_m: float
    bgr: tuple[int, int, int]


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder (tree trunk) from base_z_m up by height_m."""

    center_xy: tuple[float, float]
    radius_m: float
    base_z_m: float
    height_m: float
    bgr: tuple[int, int, int]


@dataclass(frozen=True)
class Cone:
    """A vertical cone (tree crown): base disk of radius_m at base_z_m, apex height_m above it."""

    center_xy: tuple[float, float]
    radius_m: float
    base_z_m: float
    height_m: float
    bgr: tuple[int, int, int]


WorldObject = Box | Cylinder | Cone


@dataclass(eq=False)
class World:
    """A generated world (see the module docstring). Rasters: row = y index, column = x index."""

    name: str
    seed: int
    half_extent_m: float
    texel_m: float
    height_m: HeightFn
    height_grid: NDArray[np.float32]  # (n, n, 3): h, dh/dx, dh/dy at HEIGHT_RASTER_M
    texture_mips: list[NDArray[np.uint8]]  # level k: (n_k, n_k, 3) BGR at texel_m * 2**k
    object_mask: NDArray[np.uint8]  # (n, n) at texel_m: 255 where an object stands on the ground
    objects: tuple[WorldObject, ...]
    marks_xy: FloatArray  # (M, 2)
    sites: dict[str, Site] = field(default_factory=dict)

    @property
    def texture(self) -> NDArray[np.uint8]:
        return self.texture_mips[0]

    @functools.cached_property
    def heights_m(self) -> NDArray[np.float32]:
        """(n, n) float32 contiguous copy of the height raster's h channel, made on first use: a
        ray march needs only h, and a one-channel remap does a third of the three-channel one's work."""
        return np.ascontiguousarray(self.height_grid[..., 0])

    def raster_coords(
        self, x: NDArray[np.floating[Any]], y: NDArray[np.floating[Any]], m_per_px: float
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Float32 (column, row) of world (x, y) in a raster of `m_per_px` covering the world."""
        scale = 1.0 / m_per_px
        offset = self.half_extent_m * scale - 0.5
        return (
            (np.asarray(x, np.float32) * np.float32(scale) + np.float32(offset)),
            (np.asarray(y, np.float32) * np.float32(scale) + np.float32(offset)),
        )

    def sample_height(
        self, x: NDArray[np.floating[Any]], y: NDArray[np.floating[Any]]
    ) -> NDArray[np.float32]:
        """(..., 3) float32 bilinear (h, dh/dx, dh/dy) of the height raster at world (x, y)."""
        col, row = self.raster_coords(x, y, HEIGHT_RASTER_M)
        return remap_points(self.height_grid, col, row, cv2.INTER_LINEAR, cv2.BORDER_REPLICATE)

    def sample_texture(
        self, x: NDArray[np.floating[Any]], y: NDArray[np.floating[Any]], level: int = 0
    ) -> NDArray[np.uint8]:
        """(..., 3) BGR bilinear texture colour at world (x, y) (mip `level`)."""
        col, row = self.raster_coords(x, y, self.texel_m * 2**level)
        return remap_points(self.texture_mips[level], col, row, cv2.INTER_LINEAR, cv2.BORDER_REPLICATE)

    def is_object_footprint(
        self, x: NDArray[np.floating[Any]], y: NDArray[np.floating[Any]]
    ) -> NDArray[np.bool_]:
        """(...) bool: an object stands on the ground at world (x, y)."""
        col, row = self.raster_coords(x, y, self.texel_m)
        return remap_points(self.object_mask, col, row, cv2.INTER_NEAREST, cv2.BORDER_CONSTANT) > 0

    def normal(self, x: NDArray[np.floating[Any]], y: NDArray[np.floating[Any]]) -> NDArray[np.float32]:
        """(..., 3) unit upward terrain normals at world (x, y), from the height raster."""
        hg = self.sample_height(x, y)
        n = np.stack([-hg[..., 1], -hg[..., 2], np.ones_like(hg[..., 0])], axis=-1)
        # numpy's stubs type norm(axis=...) and so this division as Any
        unit: NDArray[np.float32] = n / np.linalg.norm(n, axis=-1, keepdims=True)
        return unit


# cv2.remap wants maps with fewer than 2**15 rows and columns: point lists are laid out in rows.
REMAP_ROW_PX = 4096


def remap_layout(n: int) -> tuple[int, int]:
    """(rows, cols) of the padded grid that n points are laid out in for cv2.remap (n >= 1)."""
    cols = min(n, REMAP_ROW_PX)
    return -(-n // cols), cols


def remap_points(
    src: NDArray[_PixelT],
    col: NDArray[np.float32],
    row: NDArray[np.float32],
    interpolation: int,
    border: int,
) -> NDArray[_PixelT]:
    """cv2.remap of `src` at float32 (col, row) points of any shape: (..., channels) or (...)."""
    shape = np.shape(col)
    n = int(np.prod(shape))
    if n == 0:
        return np.zeros((*shape, *src.shape[2:]), src.dtype)
    if len(shape) == 2 and shape[0] < 2**15 and shape[1] < 2**15:
        # cast: OpenCV's stubs return MatLike (no dtype); remap keeps src's dtype
        out = cast(NDArray[_PixelT], cv2.remap(src, col, row, interpolation, borderMode=border))
        return out.reshape(*shape, *src.shape[2:])
    rows, cols = remap_layout(n)
    pad = rows * cols - n
    map_x = np.concatenate([np.ravel(col), np.zeros(pad, np.float32)]).reshape(rows, cols)
    map_y = np.concatenate([np.ravel(row), np.zeros(pad, np.float32)]).reshape(rows, cols)
    out = cast(NDArray[_PixelT], cv2.remap(src, map_x, map_y, interpolation, borderMode=border))  # as above
    return out.reshape(rows * cols, *src.shape[2:])[:n].reshape(*shape, *src.shape[2:])


# --- terrain -------------------------------------------------------------------------------------


def _smoothstep(u: NDArray[_FloatT]) -> NDArray[_FloatT]:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _plane_height(normal: FloatArray, point: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
    # numpy's stubs type the array's scalars, and so this expression, as Any
    height: FloatArray = point[2] - (normal[0] * (x - point[0]) + normal[1] * (y - point[1])) / normal[2]
    return height


def site_height_fn(
    base: HeightFn,
    hitch_xy: tuple[float, float],
    tractor_rpy_deg: tuple[float, float, float],
    trailer_rpy_deg: tuple[float, float, float],
) -> HeightFn:
    """The base terrain with two planes meeting under the hitch: the tractor's ahead, the trailer's behind.

    The planes are the bodies' ground planes for world orientations `*_rpy_deg` (FLU degrees; yaw
    world). The fold runs through the hitch, perpendicular to the bisector of the two headings,
    so each body's footprint lies on its own plane; the site fades into `base` far away.
    """
    hitch = np.array([hitch_xy[0], hitch_xy[1], float(base(np.array(hitch_xy[0]), np.array(hitch_xy[1])))])
    n_tractor = matrix_from_rpy_deg(*tractor_rpy_deg)[:, 2]
    n_trailer = matrix_from_rpy_deg(*trailer_rpy_deg)[:, 2]
    bisector_rad = math.radians(0.5 * (tractor_rpy_deg[2] + trailer_rpy_deg[2]))
    axis = np.array([math.cos(bisector_rad), math.sin(bisector_rad)])

    def height(x: FloatArray, y: FloatArray) -> FloatArray:
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        ahead = axis[0] * (x - hitch[0]) + axis[1] * (y - hitch[1])
        w_tractor = _smoothstep(0.5 + ahead / (2.0 * SITE_FOLD_HALF_WIDTH_M))
        h_site = w_tractor * _plane_height(n_tractor, hitch, x, y) + (1.0 - w_tractor) * _plane_height(
            n_trailer, hitch, x, y
        )
        r = np.hypot(x - hitch[0], y - hitch[1])
        w_site = 1.0 - _smoothstep((r - SITE_INNER_M) / (SITE_OUTER_M - SITE_INNER_M))
        h_base = base(x, y)
        return h_base + w_site * (h_site - h_base)

    return height


def _flat(x: FloatArray, y: FloatArray) -> FloatArray:
    return np.zeros(np.broadcast(x, y).shape)


def _hills(rng: np.random.Generator) -> HeightFn:
    """Smooth rolling terrain: a sum of a few seeded long-wavelength sinusoids (amplitudes ~1 m)."""
    count = 6
    wavelengths = rng.uniform(14.0, 40.0, count)
    angles = rng.uniform(0.0, math.pi, count)
    phases = rng.uniform(0.0, 2.0 * math.pi, count)
    amplitudes = rng.uniform(0.25, 0.7, count)
    k = 2.0 * math.pi / wavelengths
    kx, ky = k * np.cos(angles), k * np.sin(angles)

    def height(x: FloatArray, y: FloatArray) -> FloatArray:
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        h = np.zeros(np.broadcast(x, y).shape)
        for i in range(count):
            h = h + amplitudes[i] * np.sin(kx[i] * x + ky[i] * y + phases[i])
        return h

    return height


# The crest world's ramp: level for x < RAMP_START_X_M, climbing at RAMP_UP_DEG, then over a rounded
# crest at CREST_X_M and down at RAMP_DOWN_DEG; SMOOTHING_M rounds the toe and the crest.
RAMP_START_X_M = 0.0
CREST_X_M = 14.0
RAMP_UP_DEG = 12.0
RAMP_DOWN_DEG = 9.0
RAMP_SMOOTHING_M = 0.25


def _softplus(u: FloatArray, width: float) -> FloatArray:
    return width * np.logaddexp(0.0, u / width)


def _ramp(x: FloatArray, y: FloatArray) -> FloatArray:
    x = np.asarray(x, np.float64)
    up = math.tan(math.radians(RAMP_UP_DEG))
    down = math.tan(math.radians(RAMP_DOWN_DEG))
    h = up * _softplus(x - RAMP_START_X_M, RAMP_SMOOTHING_M)
    h = h - (up + down) * _softplus(x - CREST_X_M, RAMP_SMOOTHING_M)
    return h + 0.0 * np.asarray(y)


# --- textures ------------------------------------------------------------------------------------


def _value_noise(rng: np.random.Generator, n_px: int, cell_px: float) -> NDArray[np.float32]:
    """(n, n) float32 noise in about [-1, 1] with features of `cell_px` pixels (bicubic value noise)."""
    if cell_px <= 1.0:
        return (rng.random((n_px, n_px), dtype=np.float32) * 2.0 - 1.0).astype(np.float32)
    cells = max(2, math.ceil(n_px / cell_px) + 1)
    grid = rng.random((cells, cells), dtype=np.float32) * 2.0 - 1.0
    # cast: OpenCV's stubs return MatLike (no dtype); resize keeps float32
    return cast(NDArray[np.float32], cv2.resize(grid, (n_px, n_px), interpolation=cv2.INTER_CUBIC))


def _octaves(
    rng: np.random.Generator, n_px: int, texel_m: float, layers: tuple[tuple[float, float], ...]
) -> NDArray[np.float32]:
    """Sum of value noise layers given as (feature size m, amplitude)."""
    total = np.zeros((n_px, n_px), np.float32)
    for size_m, amplitude in layers:
        total += np.float32(amplitude) * _value_noise(rng, n_px, size_m / texel_m)
    return total


def _coloured(base_bgr: tuple[float, float, float], grain: NDArray[np.float32]) -> NDArray[np.float32]:
    return np.stack([b + grain * (0.6 + 0.4 * b / 255.0) for b in base_bgr], axis=-1)


_ASPHALT_LAYERS = ((0.02, 16.0), (0.08, 10.0), (0.4, 7.0), (2.5, 8.0))
_GRASS_LAYERS = ((0.03, 22.0), (0.15, 14.0), (1.0, 10.0), (4.0, 8.0))
_GRAVEL_LAYERS = ((0.02, 30.0), (0.06, 18.0), (0.5, 8.0), (3.0, 6.0))


class _Painter:
    """Draws analytic shapes in world metres onto a texture raster (anti-aliased, sub-pixel)."""

    SHIFT = 4  # cv2 fixed-point bits: positions to 1/16 pixel

    def __init__(self, image: NDArray[np.uint8], half_extent_m: float, texel_m: float) -> None:
        self.image = image
        self.half = half_extent_m
        self.texel = texel_m

    def _px(self, xy: FloatArray) -> NDArray[np.int32]:
        pix = (np.asarray(xy, np.float64) + self.half) / self.texel - 0.5
        return np.round(pix * (1 << self.SHIFT)).astype(np.int32)

    def polygon(self, xy: FloatArray, bgr: tuple[int, int, int]) -> None:
        cv2.fillPoly(self.image, [self._px(xy)], bgr, cv2.LINE_AA, self.SHIFT)

    def rect(
        self,
        center: tuple[float, float],
        size: tuple[float, float],
        yaw_rad: float,
        bgr: tuple[int, int, int],
    ) -> None:
        self.polygon(rect_corners(center, size, yaw_rad), bgr)


def rect_corners(center: tuple[float, float], size: tuple[float, float], yaw_rad: float) -> FloatArray:
    """(4, 2) corners of a rectangle of (length along yaw, width) centred at `center`, ccw."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    hx, hy = 0.5 * size[0], 0.5 * size[1]
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    # numpy's stubs type np.asarray of a tuple, and so the sum, as Any
    corners: FloatArray = local @ np.array([[c, s], [-s, c]]) + np.asarray(center)
    return corners


# Survey marks: painted squares of this side (m) on a grid around each site (the position error's
# targets: their corners), one every MARK_SPACING_M, skipping the bodies' footprints.
MARK_SIDE_M = 0.35
MARK_SPACING_M = 1.5
MARK_REACH_M = (-12.75, 8.25, -11.25, 11.25)  # x_min, x_max, y_min, y_max around a site's tractor origin
# No marks within this lateral distance of the vehicle's axis (the bodies stand there).
MARK_CLEAR_HALF_WIDTH_M = 1.6


def _paint_marks(
    painter: _Painter, sites: list[tuple[float, float, float]], keep: Callable[[float, float], bool]
) -> FloatArray:
    """Paint square marks on grids around (x, y, heading_rad) placements; return their corners (M, 2)."""
    corners: list[FloatArray] = []
    for sx, sy, heading in sites:
        c, s = math.cos(heading), math.sin(heading)
        xs = np.arange(MARK_REACH_M[0], MARK_REACH_M[1] + 1e-9, MARK_SPACING_M)
        ys = np.arange(MARK_REACH_M[2], MARK_REACH_M[3] + 1e-9, MARK_SPACING_M)
        for lx in xs:
            for ly in ys:
                if abs(ly) < MARK_CLEAR_HALF_WIDTH_M and -9.0 < lx < 3.5:
                    continue  # under the vehicle
                wx, wy = sx + c * lx - s * ly, sy + s * lx + c * ly
                if not keep(wx, wy):
                    continue
                square = rect_corners((wx, wy), (MARK_SIDE_M, MARK_SIDE_M), heading)
                painter.polygon(square, MARKING_BGR)
                corners.append(square)
    return np.concatenate(corners) if corners else np.zeros((0, 2))


# --- the worlds ----------------------------------------------------------------------------------


@dataclass
class _Draft:
    """What a world generator produces before rasterisation."""

    height: HeightFn
    albedo: NDArray[np.uint8]
    objects: list[WorldObject]
    marks_xy: FloatArray
    sites: dict[str, Site]


def _site_tractor_xy(
    site_hitch: tuple[float, float], heading_deg: float, hitch_back_m: float
) -> tuple[float, float]:
    h = math.radians(heading_deg)
    return site_hitch[0] + hitch_back_m * math.cos(h), site_hitch[1] + hitch_back_m * math.sin(h)


# Mark grids are laid around a tractor origin this far ahead of the site's hitch (m): between the
# shipped vehicles' hitch offsets (2.68 m and 1.0 m), the grids cover both BEVs.
MARK_GRID_AHEAD_OF_HITCH_M = 2.0


def _table_rpy(key: str, heading_deg: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A seed table's world roll, pitch, yaw of both bodies, turned so the tractor heads `heading_deg`."""
    tractor, trailer = SEED_ORIENTATIONS_DEG[key]
    return (
        (tractor[0], tractor[1], heading_deg),
        (trailer[0], trailer[1], heading_deg + trailer[2] - tractor[2]),
    )


def _table_site(name: str, key: str, hitch_xy: tuple[float, float], heading_deg: float) -> Site:
    tractor, trailer = _table_rpy(key, heading_deg)
    return Site(name, hitch_xy, heading_deg, trailer[2] - tractor[2])


def _parking(rng: np.random.Generator, n: int, half: float, texel: float) -> _Draft:
    grain = _octaves(rng, n, texel, _ASPHALT_LAYERS)
    albedo = np.clip(_coloured((88.0, 90.0, 92.0), grain), 0, 255).astype(np.uint8)
    paint = _Painter(albedo, half, texel)
    objects: list[WorldObject] = []
    # Two rows of parking bays along x at y = +-7 m, aisle between, a dashed centre lane marking.
    bay_w, bay_l, line_w = 2.6, 5.0, 0.12
    for row_y, sign in ((7.5, 1.0), (-7.5, -1.0)):
        for k in range(-12, 13):
            x = k * bay_w
            paint.rect((x, row_y), (line_w, bay_l), 0.0, MARKING_BGR)
            if rng.random() < 0.55 and abs(x) > 1.0:
                colour = tuple(int(v) for v in rng.integers(30, 220, 3))
                objects.append(
                    Box((x + 0.5 * bay_w, row_y + sign * 0.2), 0.0, (0.9, 2.25, 0.75), 0.0, colour)  # type: ignore[arg-type]
                )
        paint.rect((0.0, row_y - sign * 0.5 * bay_l), (25 * bay_w, line_w), 0.0, MARKING_BGR)
    for k in range(-12, 12):
        paint.rect((k * 3.0 + 0.75, 0.0), (1.5, 0.12), 0.0, YELLOW_BGR)
    # Table 4.1 (flat: the trailer rolls 1.3 deg on the lot's drainage slope), far from the start.
    sites = {
        "start": Site("start", (-14.0, 0.0), 0.0, 0.0),
        "table_4_1": _table_site("table_4_1", "table_4_1_flat", (22.0, -1.5), 0.0),
    }
    tractor, trailer = _table_rpy("table_4_1_flat", 0.0)
    height = site_height_fn(_flat, sites["table_4_1"].hitch_xy, tractor, trailer)
    marks = _paint_marks(paint, _mark_placements(sites), lambda x, y: abs(abs(y) - 7.5) > 3.0)
    return _Draft(height, albedo, objects, marks, sites)


def _mark_placements(sites: dict[str, Site]) -> list[tuple[float, float, float]]:
    out = []
    for site in sites.values():
        x, y = _site_tractor_xy(site.hitch_xy, site.tractor_heading_deg, MARK_GRID_AHEAD_OF_HITCH_M)
        out.append((x, y, math.radians(site.tractor_heading_deg)))
    return out


def _ground_mix(rng: np.random.Generator, n: int, texel: float) -> NDArray[np.float32]:
    """Grass with gravel patches (float32 BGR)."""
    grass = _coloured((55.0, 118.0, 78.0), _octaves(rng, n, texel, _GRASS_LAYERS))
    gravel = _coloured((120.0, 128.0, 136.0), _octaves(rng, n, texel, _GRAVEL_LAYERS))
    mix = _smoothstep(0.5 + 1.5 * _value_noise(rng, n, 6.0 / texel))[..., None]
    # numpy's overloads resolve this mix to Any
    mixed: NDArray[np.float32] = (grass * (1.0 - mix) + gravel * mix).astype(np.float32)
    return mixed


def _tilted_road(rng: np.random.Generator, n: int, half: float, texel: float) -> _Draft:
    ground = _ground_mix(rng, n, texel)
    asphalt = _coloured((84.0, 86.0, 90.0), _octaves(rng, n, texel, _ASPHALT_LAYERS))
    road_half_w = 6.0
    # The road runs along x; a mask raster decides asphalt vs verge.
    road = np.zeros((n, n), np.uint8)
    paint_mask = _Painter(road, half, texel)
    paint_mask.rect((0.0, 0.0), (2.0 * half, 2.0 * road_half_w), 0.0, (255, 255, 255))
    w = cv2.GaussianBlur(road, (0, 0), 0.05 / texel).astype(np.float32)[..., None] / 255.0
    albedo = np.clip(ground * (1.0 - w) + asphalt * w, 0, 255).astype(np.uint8)
    paint = _Painter(albedo, half, texel)
    for y in (-road_half_w + 0.3, road_half_w - 0.3):
        paint.rect((0.0, y), (2.0 * half, 0.15), 0.0, MARKING_BGR)
    for k in range(-12, 12):
        paint.rect((k * 3.0 + 0.75, 0.0), (1.5, 0.12), 0.0, MARKING_BGR)
    sites = {
        "start": Site("start", (-14.0, -2.0), 0.0, 0.0),
        "table_4_2": _table_site("table_4_2", "table_4_2_tilted_road", (0.0, -2.0), 0.0),
    }
    # The road is banked (right side down) and descends forward along its whole length: the
    # tractor's Table 4.2 plane; the site's fold gives the trailer its own plane behind the hitch.
    tractor, trailer = _table_rpy("table_4_2_tilted_road", 0.0)
    n_road = matrix_from_rpy_deg(*tractor)[:, 2]

    def road_plane(x: FloatArray, y: FloatArray) -> FloatArray:
        return _plane_height(n_road, np.zeros(3), np.asarray(x, np.float64), np.asarray(y, np.float64))

    height = site_height_fn(road_plane, sites["table_4_2"].hitch_xy, tractor, trailer)
    marks = _paint_marks(paint, _mark_placements(sites), lambda x, y: abs(abs(y) - (road_half_w - 0.3)) > 0.6)
    return _Draft(height, albedo, [], marks, sites)


def _trees(
    rng: np.random.Generator,
    height: HeightFn,
    half: float,
    count: int,
    keep_clear: Callable[[float, float], bool],
) -> list[WorldObject]:
    objects: list[WorldObject] = []
    tries = 0
    while len(objects) < 2 * count and tries < 20 * count:
        tries += 1
        x, y = rng.uniform(-half + 2.0, half - 2.0, 2)
        if not keep_clear(float(x), float(y)):
            continue
        z = float(height(np.array(x), np.array(y)))
        trunk_h = float(rng.uniform(1.5, 2.5))
        crown_r = float(rng.uniform(1.0, 2.0))
        objects.append(
            Cylinder(
                (float(x), float(y)), float(rng.uniform(0.12, 0.25)), z - 0.2, trunk_h + 0.2, (30, 55, 80)
            )
        )
        green = (int(rng.integers(20, 50)), int(rng.integers(70, 110)), int(rng.integers(20, 50)))
        objects.append(
            Cone((float(x), float(y)), crown_r, z + trunk_h - 0.3, float(rng.uniform(3.0, 5.0)), green)
        )
    return objects


def _hill(rng: np.random.Generator, n: int, half: float, texel: float) -> _Draft:
    albedo = np.clip(_ground_mix(rng, n, texel), 0, 255).astype(np.uint8)
    paint = _Painter(albedo, half, texel)
    base = _hills(rng)
    sites = {
        "start": Site("start", (-14.0, -6.0), 0.0, 0.0),
        "table_4_3": _table_site("table_4_3", "table_4_3_hill", (6.0, 6.0), 20.0),
    }
    tractor, trailer = _table_rpy("table_4_3_hill", 20.0)
    height = site_height_fn(base, sites["table_4_3"].hitch_xy, tractor, trailer)
    placements = _mark_placements(sites)
    marks = _paint_marks(paint, placements, lambda x, y: True)

    def clear(x: float, y: float) -> bool:
        # Trees stay off the sites' BEVs and off the start's drive (straight along +x).
        near_site = any(math.hypot(x - px, y - py) < 17.0 for px, py, _ in placements)
        on_drive = abs(y - sites["start"].hitch_xy[1]) < 6.0
        return not near_site and not on_drive

    objects = _trees(rng, height, half, 18, clear)
    return _Draft(height, albedo, objects, marks, sites)


def _crest(rng: np.random.Generator, n: int, half: float, texel: float) -> _Draft:
    ground = _ground_mix(rng, n, texel)
    gravel = _coloured((118.0, 126.0, 134.0), _octaves(rng, n, texel, _GRAVEL_LAYERS))
    track = np.zeros((n, n), np.uint8)
    _Painter(track, half, texel).rect((0.0, 0.0), (2.0 * half, 9.0), 0.0, (255, 255, 255))
    w = cv2.GaussianBlur(track, (0, 0), 0.3 / texel).astype(np.float32)[..., None] / 255.0
    albedo = np.clip(ground * (1.0 - w) + gravel * w, 0, 255).astype(np.uint8)
    paint = _Painter(albedo, half, texel)
    # Hitch just behind the ramp's toe: the tractor climbs, the trailer is still level; and the
    # hitch on the crest: the tractor already heads down, the trailer still climbs.
    sites = {
        "start": Site("start", (-16.0, 0.0), 0.0, 0.0),
        "onto_ramp": Site("onto_ramp", (RAMP_START_X_M, 0.0), 0.0, 0.0),
        "over_crest": Site("over_crest", (CREST_X_M, 0.0), 0.0, 10.0),
    }
    marks = _paint_marks(paint, _mark_placements(sites), lambda x, y: True)
    return _Draft(_ramp, albedo, [], marks, sites)


# The bare world's ground: an even grey with value noise of (feature size m, amplitude grey
# levels) layers, a few levels in all, far below FAST's default corner threshold (20 levels).
BARE_GREY = 128.0
_BARE_LAYERS = ((0.05, 1.0), (0.5, 1.5), (4.0, 2.0))


def _bare(rng: np.random.Generator, n: int, half: float, texel: float) -> _Draft:
    grain = _octaves(rng, n, texel, _BARE_LAYERS)
    grey = np.clip(np.rint(BARE_GREY + grain), 0, 255).astype(np.uint8)
    albedo = np.repeat(grey[..., None], 3, axis=-1)
    # Where the other worlds start (room for every manoeuvre); nothing else to visit.
    sites = {"start": Site("start", (-14.0, 0.0), 0.0, 0.0)}
    return _Draft(_flat, albedo, [], np.zeros((0, 2)), sites)


_GENERATORS = {
    "parking": _parking,
    "tilted_road": _tilted_road,
    "hill": _hill,
    "crest": _crest,
    "bare": _bare,
}
_WORLD_SALT = {"parking": 11, "tilted_road": 23, "hill": 37, "crest": 41, "bare": 53}


def _shade(height_grid: NDArray[np.float32], n_texels: int) -> NDArray[np.float32]:
    """(n, n) Lambert factor from the height raster's normals, 1 on level ground."""
    normal = np.stack(
        [-height_grid[..., 1], -height_grid[..., 2], np.ones_like(height_grid[..., 0])], axis=-1
    )
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    sun = (SUN_DIRECTION / np.linalg.norm(SUN_DIRECTION)).astype(np.float32)
    lambert = np.clip(normal @ sun, 0.0, None)
    shade = (AMBIENT + (1.0 - AMBIENT) * lambert / sun[2]).astype(np.float32)
    # cast: OpenCV's stubs return MatLike (no dtype); resize keeps float32
    return cast(NDArray[np.float32], cv2.resize(shade, (n_texels, n_texels), interpolation=cv2.INTER_LINEAR))


def _rasterise_objects(objects: list[WorldObject], n: int, half: float, texel: float) -> NDArray[np.uint8]:
    mask = np.zeros((n, n), np.uint8)
    paint = _Painter(mask, half, texel)
    for obj in objects:
        if isinstance(obj, Box):
            paint.rect(
                obj.center_xy, (2 * obj.half_size_m[0], 2 * obj.half_size_m[1]), obj.yaw_rad, (255, 255, 255)
            )
        else:
            angles = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
            circle = np.c_[np.cos(angles), np.sin(angles)] * obj.radius_m + np.asarray(obj.center_xy)
            paint.polygon(circle, (255, 255, 255))
    return mask


@functools.lru_cache(maxsize=4)
def make_world(
    name: str, seed: int = 0, texel_m: float = DEFAULT_TEXEL_M, half_extent_m: float = DEFAULT_HALF_EXTENT_M
) -> World:
    """The world `name` (one of WORLD_NAMES) for `seed`; cached, treat as read-only."""
    if name not in _GENERATORS:
        raise ValueError(f"world {name!r}: expected one of {', '.join(WORLD_NAMES)}")
    rng = np.random.default_rng([seed, _WORLD_SALT[name]])
    n_texels = round(2.0 * half_extent_m / texel_m)
    draft = _GENERATORS[name](rng, n_texels, half_extent_m, texel_m)

    n_h = round(2.0 * half_extent_m / HEIGHT_RASTER_M)
    centres = (np.arange(n_h) + 0.5) * HEIGHT_RASTER_M - half_extent_m
    gx, gy = np.meshgrid(centres, centres)
    h = draft.height(gx, gy)
    dhdy, dhdx = np.gradient(h, HEIGHT_RASTER_M)
    height_grid = np.stack([h, dhdx, dhdy], axis=-1).astype(np.float32)

    shade = _shade(height_grid, n_texels)
    texture = np.clip(draft.albedo.astype(np.float32) * shade[..., None], 0, 255).astype(np.uint8)
    mips = [texture]
    for _ in range(MIP_LEVELS - 1):
        # Area averaging keeps pixel centres where raster_coords puts them (pyrDown would shift them).
        side = mips[-1].shape[0] // 2
        mips.append(cv2.resize(mips[-1], (side, side), interpolation=cv2.INTER_AREA))
    return World(
        name=name,
        seed=seed,
        half_extent_m=half_extent_m,
        texel_m=texel_m,
        height_m=draft.height,
        height_grid=height_grid,
        texture_mips=mips,
        object_mask=_rasterise_objects(draft.objects, n_texels, half_extent_m, texel_m),
        objects=tuple(draft.objects),
        marks_xy=draft.marks_xy,
        sites=draft.sites,
    )
