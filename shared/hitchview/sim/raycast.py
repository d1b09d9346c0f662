"""Camera images by ray casting against a world's terrain and objects (independent of the BEV code).

Per camera, once: every pixel centre's unit ray in the optical frame (`make_camera(...).unproject`),
in raster order, its angular size (for the texture's mip level), 16x16-pixel tiles with a bounding
cone each (to test objects against whole tiles) and a coarse grid of every COARSE_STEP_PX-th pixel.
Per frame: rays into the world, then

- terrain, coarse to fine: the coarse grid's rays (of all cameras at once) are marched in
  geometric steps and refined by safeguarded Newton in the first bracket that ends below the
  terrain. Each pixel's first guess interpolates the grid's inverse depths (exact on planar
  ground for pinhole cameras), and Newton on the height raster's tangent planes converges from it
  in an iteration or two. Cells of the grid at an occlusion edge (terrain next to sky within range,
  a jump in inverse depth) and rays that do not converge are marched from just before the cell's
  nearest hit instead. The old way, Newton from the tangent plane under the camera, left ~60k
  grazing rays a frame to a slow march and converged to hidden crossings on hills;
- objects: analytic intersection (oriented boxes, vertical cylinders, cones) on the rays of the
  tiles whose cone meets the object's bounding sphere; the nearest hit wins;
- shading: the texture is pre-shaded (Lambert, fixed sun); objects get Lambert from their
  normals; misses see the sky.

Everything is float32 numpy / cv2 on whole arrays, without BLAS (OpenBLAS's worker threads spin
and starve the render threads on two cores: `rays @ R.T` alone made parking four times slower);
results are deterministic (per-ray arithmetic only: the same whatever the batching or threads).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeVar, cast, overload

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import CameraConfig, VehicleConfig
from hitchview.geometry.camera import CameraModel, make_camera
from hitchview.sim.motion import VehiclePose
from hitchview.sim.worlds import (
    AMBIENT,
    HEIGHT_RASTER_M,
    MIP_LEVELS,
    SKY_BGR,
    SUN_DIRECTION,
    Box,
    Cone,
    Cylinder,
    World,
    WorldObject,
    remap_layout,
    remap_points,
)

F32 = NDArray[np.float32]
_T = TypeVar("_T")

# Texture coordinate (px) of rays that see no terrain: far outside, in the sky-coloured border.
OUTSIDE_TEXTURE_PX = -1000.0
# Cell states of the coarse grid (`_coarse_cells`).
CELL_NEWTON, CELL_MARCH, CELL_SKY = 0, 1, 2

TILE_PX = 16
NEWTON_ITERATIONS = 6
# A ray has hit the terrain when it is this close to it vertically (m).
HIT_TOLERANCE_M = 0.003
# Rays go no farther (m).
MAX_RANGE_M = 90.0
# The coarse grid's rays go farther (m), so that ground beyond MAX_RANGE_M near the horizon is seen
# as ground (smooth inverse depth, guesses that Newton can use) rather than as an edge against sky.
COARSE_RANGE_M = 2.0 * MAX_RANGE_M
# March (`_march`): first step from the camera (m) and growth of each step over the one before.
MARCH_FIRST_M = 0.1
MARCH_GROWTH = 1.2
# The coarse march starts where rays leave the highest ground within this radius of the camera (m),
# shortened by NEAR_SAFETY for rounding.
NEAR_RADIUS_M = 3.0
NEAR_SAFETY = 0.98
# The march drops finished rays once fewer than this share of its rays are still marching.
COMPACT_SHARE = 0.6
# Safeguarded Newton steps inside a march's bracket at most.
REFINE_STEPS = 20
# Denominators of the plane intersection closer to 0 than this are rays parallel to the plane.
PARALLEL_EPS = 1e-6
# First guesses come from a grid of every COARSE_STEP_PX-th pixel.
COARSE_STEP_PX = 8
# Inverse depth is interpolated with rays' optical-axis components clamped to at least this.
MIN_DEPTH_WEIGHT = 0.05
# An occlusion edge in the grid: a second difference of inverse depth above this share of the
# three samples' spread and above this share of the larger outer inverse depth.
JUMP_OF_SPREAD = 0.5
JUMP_OF_INVERSE_DEPTH = 0.05
# Rays whose terrain hit is nearer than an object's bounding sphere less this (m) are not tested
# against the object (float32 rounding of the intersection is far smaller).
SPHERE_MARGIN_M = 0.01
# Rays near occlusion edges are marched from this share of the nearest hit at their cell's corners.
FALLBACK_START_FRACTION = 0.75


@dataclass(frozen=True)
class CoarseGrid:
    """Every COARSE_STEP_PX-th pixel (plus the last row and column): the rays that give first guesses.

    rays_in_camera: (G, 3) float32 unit rays, row-major over shape (rows, cols) (invalid ones are
    (0, 0, 1), flagged in valid: (G,) bool); depth_weight: (G,) float32 (`depth_weight`);
    cell_u (W,), fraction_u (W,) and cell_v (H,), fraction_v (H,, 1): where each image column and row
    lies between grid columns and rows (`interpolate`); cell_index: (N,) int64 the cell (between four
    grid rays, row * (cols - 1) + col) of each of the camera's rays.
    """

    shape: tuple[int, int]
    rays_in_camera: F32
    valid: NDArray[np.bool_]
    depth_weight: F32
    cell_u: NDArray[np.int64]
    fraction_u: F32
    cell_v: NDArray[np.int64]
    fraction_v: F32
    cell_index: NDArray[np.int64]

    @classmethod
    def build(cls, model: CameraModel, pixel_index: NDArray[np.int64]) -> CoarseGrid:
        """The grid of `model`'s image for the camera's rays at linear pixel indices pixel_index (N,)."""
        w, h = model.width, model.height
        cols = np.unique(np.r_[np.arange(0, w, COARSE_STEP_PX), w - 1])
        rows = np.unique(np.r_[np.arange(0, h, COARSE_STEP_PX), h - 1])
        if len(cols) < 2 or len(rows) < 2:
            raise ValueError(f"image {w}x{h}: too small for the coarse grid")
        gu, gv = np.meshgrid(cols.astype(np.float64), rows.astype(np.float64))
        rays, valid = model.unproject(np.stack([gu, gv], axis=-1))
        rays = np.where(valid[..., None], rays, (0.0, 0.0, 1.0)).reshape(-1, 3)
        cell_u, fraction_u = _interpolation(cols, w)
        cell_v, fraction_v = _interpolation(rows, h)
        cell = cell_v[:, None] * (len(cols) - 1) + cell_u[None, :]
        return cls(
            shape=(len(rows), len(cols)),
            rays_in_camera=rays.astype(np.float32),
            valid=valid.ravel(),
            depth_weight=depth_weight(rays).astype(np.float32),
            cell_u=cell_u,
            fraction_u=fraction_u,
            cell_v=cell_v,
            fraction_v=fraction_v[:, None],
            cell_index=cell.ravel()[pixel_index].astype(np.int64),
        )

    def interpolate(self, grid: F32) -> F32:
        """(H, W) float32 bilinear interpolation of grid (rows, cols) onto every pixel.

        Two separable passes of gathers (no BLAS: its worker threads spin and starve the render
        threads on two cores).
        """
        left = grid[:, self.cell_u]
        along_u = grid[:, self.cell_u + 1] - left
        along_u *= self.fraction_u
        along_u += left
        # Differences between grid rows first (small), then one gather of each per image row: the
        # same values as bottom - top of the gathered rows, with a full-image pass fewer.
        out = np.diff(along_u, axis=0)[self.cell_v]
        out *= self.fraction_v
        out += along_u[self.cell_v]
        return out


def _interpolation(grid_px: NDArray[np.int64], size_px: int) -> tuple[NDArray[np.int64], F32]:
    """Cell (size,) and fraction (size,) float32 of pixels 0..size-1 between the grid pixels grid_px."""
    pixels = np.arange(size_px)
    cell = np.clip(np.searchsorted(grid_px, pixels, side="right") - 1, 0, len(grid_px) - 2)
    fraction = (pixels - grid_px[cell]) / (grid_px[cell + 1] - grid_px[cell])
    return cell, fraction.astype(np.float32)


def depth_weight(rays_in_camera: NDArray[np.floating[Any]]) -> NDArray[np.floating[Any]]:
    """(N,) what turns a distance along each ray (N, 3) into depth along the optical axis.

    Inverse depth is linear in pinhole pixel coordinates for any plane, so interpolating it between
    grid pixels gives the exact hit distance on planar ground; clamped for fisheye rays near or beyond
    90 degrees, where the interpolation is only a guess.
    """
    # numpy's stubs type the column, and so the maximum, as Any
    weight: NDArray[np.floating[Any]] = np.maximum(rays_in_camera[:, 2], MIN_DEPTH_WEIGHT)
    return weight


@dataclass(frozen=True)
class CameraRays:
    """The fixed part of ray casting for one camera (rays in raster order).

    rays_in_camera: (N, 3) float32 unit rays of the valid pixels; pixel_index: (N,) linear index
    row * width + col, None when every pixel is valid (then ray k is pixel k); pixel_angle_rad: (N,)
    float32 angular pixel size; tile_order: (N,) rays sorted by 16x16-pixel tile, tile_start:
    (T + 1,) first entry of each tile in tile_order; tile_axis_in_camera: (T, 3) float64;
    tile_half_angle_rad: (T,); depth_weight: (N,) float32 (`depth_weight`); coarse: the grid that
    gives first guesses; view_half_angle_rad: the largest angle of a pixel from the optical axis.
    """

    config: CameraConfig
    model: CameraModel
    rays_in_camera: F32
    pixel_index: NDArray[np.int64] | None
    pixel_angle_rad: F32
    tile_order: NDArray[np.int64]
    tile_start: NDArray[np.int64]
    tile_axis_in_camera: NDArray[np.float64]
    tile_half_angle_rad: NDArray[np.float64]
    depth_weight: F32
    coarse: CoarseGrid
    view_half_angle_rad: float

    @classmethod
    def build(cls, config: CameraConfig, model: CameraModel) -> CameraRays:
        w, h = model.width, model.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        rays, valid = model.unproject(np.stack([u, v], axis=-1))
        right, _ = model.unproject(np.stack([u + 1.0, v], axis=-1))
        with np.errstate(invalid="ignore"):
            angle = np.arccos(np.clip(np.sum(rays * right, axis=-1), -1.0, 1.0))
        angle = np.where(np.isfinite(angle), angle, np.nanmedian(angle))
        tile = (v // TILE_PX) * math.ceil(w / TILE_PX) + (u // TILE_PX)
        index = np.nonzero(valid.ravel())[0]
        tiles = tile.ravel()[index].astype(np.int64)
        tile_order = np.argsort(tiles, kind="stable")
        n_tiles = math.ceil(w / TILE_PX) * math.ceil(h / TILE_PX)
        tile_start = np.searchsorted(tiles[tile_order], np.arange(n_tiles + 1))
        ray_list = rays.reshape(-1, 3)[index]
        axis = np.zeros((n_tiles, 3))
        np.add.at(axis, tiles, ray_list)
        norm = np.linalg.norm(axis, axis=1, keepdims=True)
        axis = np.divide(axis, norm, out=np.tile([0.0, 0.0, 1.0], (n_tiles, 1)), where=norm > 0)
        cos_to_axis = np.sum(ray_list * axis[tiles], axis=1)
        half = np.zeros(n_tiles)
        np.maximum.at(half, tiles, np.arccos(np.clip(cos_to_axis, -1.0, 1.0)))
        return cls(
            config=config,
            model=model,
            rays_in_camera=ray_list.astype(np.float32),
            pixel_index=None if len(index) == w * h else index.astype(np.int64),
            pixel_angle_rad=angle.ravel()[index].astype(np.float32),
            tile_order=tile_order.astype(np.int64),
            tile_start=tile_start.astype(np.int64),
            tile_axis_in_camera=axis,
            tile_half_angle_rad=half + angle.max() * 0.5,
            depth_weight=depth_weight(ray_list).astype(np.float32),
            coarse=CoarseGrid.build(model, index),
            view_half_angle_rad=float(np.arccos(np.clip(ray_list[:, 2], -1.0, 1.0)).max() + angle.max()),
        )


def scaled_camera(config: CameraConfig, width: int, height: int) -> CameraConfig:
    """The camera's config for another image size (intrinsics scaled about the pixel-area corner)."""
    sx, sy = width / config.width, height / config.height
    K = config.K_matrix.copy()
    K[0, :] *= sx
    K[1, :] *= sy
    K[0, 2] += 0.5 * sx - 0.5
    K[1, 2] += 0.5 * sy - 0.5
    K[2] = (0.0, 0.0, 1.0)
    return config.model_copy(update={"width": width, "height": height, "K": tuple(map(tuple, K.tolist()))})


# --- terrain -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _RaySet:
    """Rays in the height raster's pixel coordinates: a point at distance t (m) is at raster column
    col0 + t dcol, row col0 + t drow and height z0 + t dz. Origins are scalars (one camera) or (N,)
    (rays of several cameras); directions are (N,) float32."""

    col0: F32 | np.float32
    row0: F32 | np.float32
    z0: F32 | np.float32
    dcol: F32
    drow: F32
    dz: F32

    @classmethod
    def of(cls, world: World, origin_in_world: NDArray[np.floating[Any]], d: tuple[F32, F32, F32]) -> _RaySet:
        """Rays from origin_in_world (3,) or (N, 3) along unit world directions (dx, dy, dz), each (N,)."""
        scale = np.float32(1.0 / HEIGHT_RASTER_M)
        offset = np.float32(world.half_extent_m / HEIGHT_RASTER_M - 0.5)
        origin = np.asarray(origin_in_world, np.float32)
        return cls(
            origin[..., 0] * scale + offset,
            origin[..., 1] * scale + offset,
            origin[..., 2],
            d[0] * scale,
            d[1] * scale,
            d[2],
        )

    def __len__(self) -> int:
        return len(self.dz)

    def take(self, index: NDArray[np.integer[Any]] | NDArray[np.bool_]) -> _RaySet:
        """The rays at index (an (M,) index or (N,) bool array)."""

        @overload
        def pick(v: F32) -> F32: ...
        @overload
        def pick(v: F32 | np.float32) -> F32 | np.float32: ...
        def pick(v: F32 | np.float32) -> F32 | np.float32:
            return v[index] if isinstance(v, np.ndarray) and v.ndim else v

        return _RaySet(
            pick(self.col0), pick(self.row0), pick(self.z0), pick(self.dcol), pick(self.drow), pick(self.dz)
        )

    def sample(self, world: World, t: F32) -> F32:
        """(N, 3) float32 bilinear (h, dh/dx, dh/dy) of the height raster at the rays' points at t (N,)."""
        n = len(t)
        if n == 0:
            return np.zeros((0, 3), np.float32)
        return self._remap(world.height_grid, t).reshape(-1, 3)[:n]

    def height_above(self, world: World, t: F32, z: F32) -> F32:
        """(N,) height above the terrain (m) of the rays' points at t (N,), whose heights are z (N,).

        Samples the one-channel height raster (`World.heights_m`): a third of the three-channel remap's
        work, and the same value (cv2's bilinear weights do not depend on the channel count).
        """
        if len(t) == 0:
            return np.zeros(0, np.float32)
        h = self._remap(world.heights_m, t).reshape(-1)[: len(t)]
        return np.subtract(z, h, out=h)

    def _remap(self, src: F32, t: F32) -> F32:
        """cv2.remap (INTER_LINEAR, BORDER_REPLICATE) of src at the rays' points at t (N,), laid out
        as `remap_points` lays points out (`remap_layout`), the maps written in place."""
        n = len(t)
        rows, cols = remap_layout(n)
        map_col = np.zeros(rows * cols, np.float32)
        map_row = np.zeros(rows * cols, np.float32)
        np.multiply(t, self.dcol, out=map_col[:n])
        map_col[:n] += self.col0
        np.multiply(t, self.drow, out=map_row[:n])
        map_row[:n] += self.row0
        # cast: OpenCV's stubs return MatLike (no dtype); remap keeps src's float32
        return cast(
            F32,
            cv2.remap(
                src,
                map_col.reshape(rows, cols),
                map_row.reshape(rows, cols),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            ),
        )

    def residual(self, world: World, t: F32) -> tuple[F32, F32]:
        """(N,) height above the terrain at t (N,) (m) and (N, 3) the raster's (h, dh/dx, dh/dy) there."""
        hg = self.sample(world, t)
        return self.z0 + t * self.dz - hg[:, 0], hg

    def slope(self, hg: F32) -> F32:
        """(N,) d/dt of the height above the terrain, from the raster's gradient in hg (N, 3)."""
        # cast: numpy's stubs widen this float32 arithmetic; every operand is float32 at run time
        return cast(
            F32, self.dz - (hg[:, 1] * self.dcol + hg[:, 2] * self.drow) * np.float32(HEIGHT_RASTER_M)
        )


def _newton(world: World, rays: _RaySet, t: F32, out: F32, index: NDArray[np.int64]) -> NDArray[np.int64]:
    """Newton from t (N,) on rays (N); writes converged distances to out[index] (inf on entry, and
    left inf for the others); returns the indices (into out) of the rays that did not converge
    within NEWTON_ITERATIONS.

    f(t) = z(t) - h(x(t), y(t)), f'(t) = d_z - grad h . d_xy.
    """
    active, ta = index, t
    for _ in range(NEWTON_ITERATIONS):
        residual, hg = rays.residual(world, ta)
        done = np.abs(residual) < HIT_TOLERANCE_M
        # out[index] is inf on entry: active rays' entries are rewritten until they converge.
        out[active] = np.where(done, ta, np.float32(np.inf))
        # Above the terrain at the end of the range: sky.
        done |= (ta >= MAX_RANGE_M) & (residual > 0.0)
        # Compacted by index, found once (a boolean mask is scanned again for every array).
        keep = np.flatnonzero(~done)
        if keep.size < done.size:
            active, ta, rays, residual, hg = active[keep], ta[keep], rays.take(keep), residual[keep], hg[keep]
        if active.size == 0:
            break
        denom = rays.slope(hg)
        receding = denom >= -PARALLEL_EPS
        step = np.divide(residual, denom, out=np.zeros_like(ta), where=~receding)
        ta = np.clip(ta - step, 0.0, MAX_RANGE_M)
        # Parallel to / receding from the tangent plane while above it: go to the end of the range.
        ta[receding & (residual > 0.0)] = MAX_RANGE_M
    return active


def _march(
    world: World, rays: _RaySet, t_start: F32, highest_ground_m: float, max_range_m: float = MAX_RANGE_M
) -> F32:
    """(N,) first crossing of the terrain beyond t_start (N,); inf if none within max_range_m.

    Geometric steps until a step ends below the terrain, then safeguarded Newton in that bracket
    (`_bracketed_newton`). A ray already below the terrain at its t_start is marched from its
    origin instead; a ray that rises above the world's highest ground sees sky.

    The loop is overhead-bound (few rays, many steps): each step is as few numpy calls as will do.
    Brackets are kept in arrays of the rays still stepped (written back when those are compacted);
    a ray rises above the ground when its height exceeds its `ceiling` (the highest ground if it
    climbs, inf if not: the same test as `dz >= 0 and z > top` in one comparison).
    """
    n = len(rays)
    top_m = np.float32(highest_ground_m)
    far_m = np.float32(max_range_m)
    t_lo = t_start.astype(np.float32, copy=True)
    # Heights above the terrain at both ends of each bracket: their false position starts Newton.
    r_lo = rays.height_above(world, t_lo, rays.z0 + t_lo * rays.dz)
    late = np.nonzero((t_lo > 0.0) & (r_lo <= 0.0))[0]
    if late.size:
        t_lo[late] = 0.0
        late_rays = rays.take(late)
        r_lo[late] = late_rays.height_above(world, t_lo[late], late_rays.z0 + t_lo[late] * late_rays.dz)
    t_hi = np.full(n, np.inf, np.float32)
    r_hi = np.zeros(n, np.float32)
    ceiling_all = np.where(rays.dz >= 0.0, top_m, np.float32(np.inf)).astype(np.float32)
    todo = np.nonzero(~(rays.z0 + t_lo * rays.dz > ceiling_all))[0]
    sub, ceiling = rays.take(todo), ceiling_all[todo]
    lo_t, lo_r = t_lo[todo], r_lo[todo]
    hi_t, hi_r = t_hi[todo], r_hi[todo]
    t_cur = lo_t.copy()
    alive = np.ones(len(todo), bool)
    growth, first_m = np.float32(MARCH_GROWTH), np.float32(MARCH_FIRST_M)
    while todo.size:
        t_next = np.maximum(t_cur * growth, t_cur + first_m)
        np.minimum(t_next, far_m, out=t_next)
        z_next = sub.z0 + t_next * sub.dz
        residual = sub.height_above(world, t_next, z_next)
        below = (residual <= 0.0) & alive
        np.copyto(hi_t, t_next, where=below)
        np.copyto(hi_r, residual, where=below)
        alive &= residual > 0.0
        alive &= t_next < far_m
        alive &= z_next <= ceiling
        np.copyto(lo_t, t_next, where=alive)
        np.copyto(lo_r, residual, where=alive)
        t_cur = t_next
        # Finished rays step on (harmless) until few are left: compacting every step costs more.
        live = np.count_nonzero(alive)
        if live < COMPACT_SHARE * len(todo):
            t_lo[todo], r_lo[todo], t_hi[todo], r_hi[todo] = lo_t, lo_r, hi_t, hi_r
            keep = np.nonzero(alive)[0]
            todo, t_cur, sub, ceiling = todo[keep], t_cur[keep], sub.take(keep), ceiling[keep]
            lo_t, lo_r, hi_t, hi_r = lo_t[keep], lo_r[keep], hi_t[keep], hi_r[keep]
            alive = np.ones(live, bool)
    out = np.full(n, np.inf, np.float32)
    idx = np.nonzero(np.isfinite(t_hi))[0]
    lo, hi, above_m, below_m = t_lo[idx], t_hi[idx], r_lo[idx], r_hi[idx]
    false_position = lo + (hi - lo) * (above_m / np.maximum(above_m - below_m, np.float32(PARALLEL_EPS)))
    out[idx] = _bracketed_newton(world, rays.take(idx), lo, hi, np.clip(false_position, lo, hi))
    return out


def _bracketed_newton(world: World, rays: _RaySet, lo: F32, hi: F32, t: F32) -> F32:
    """(N,) the crossing inside [lo, hi] (N,) (above the terrain at lo, below at hi), from t (N,).

    Newton steps while they stay inside the shrinking bracket and at least halve the step before
    (as rtsafe), bisection otherwise: converges like Newton on smooth ground, never leaves the
    bracket and cannot creep along a grazing ray; after REFINE_STEPS the last estimate.
    """
    ta = t
    out = ta.copy()
    active = np.arange(len(rays))
    previous_step = hi - lo
    for _ in range(REFINE_STEPS):
        residual, hg = rays.residual(world, ta)
        out[active] = ta
        # Compacted by index, found once (a boolean mask is scanned again for every array).
        keep = np.flatnonzero(np.abs(residual) >= HIT_TOLERANCE_M)
        if keep.size < len(ta):
            active, ta, rays, residual, hg = active[keep], ta[keep], rays.take(keep), residual[keep], hg[keep]
            lo, hi, previous_step = lo[keep], hi[keep], previous_step[keep]
        if active.size == 0:
            break
        above = residual > 0.0
        lo = np.where(above, ta, lo)
        hi = np.where(above, hi, ta)
        denom = rays.slope(hg)
        step = np.divide(residual, denom, out=np.zeros_like(ta), where=denom < -PARALLEL_EPS)
        t_newton = ta - step
        fast = np.abs(step) < np.float32(0.5) * previous_step
        inside = (denom < -PARALLEL_EPS) & (t_newton > lo) & (t_newton < hi) & fast
        t_next = np.where(inside, t_newton, np.float32(0.5) * (lo + hi))
        previous_step = np.abs(t_next - ta)
        ta = t_next
    return out


def _coarse_cells(coarse: CoarseGrid, t_coarse: F32) -> tuple[NDArray[np.uint8], F32, F32]:
    """What the grid's hits t_coarse (G,) say about each cell between four grid rays.

    Returns cell_state (rows - 1, cols - 1) uint8 (CELL_NEWTON, CELL_MARCH: an occlusion edge or
    invalid rays, CELL_SKY: all four corners see sky or ground beyond MAX_RANGE_M), t_near (same
    shape) float32 the nearest hit among the cell's corners (inf: none) and
    inverse_depth (rows, cols) float32
    (0 for sky).
    """
    rows, cols = coarse.shape
    hit = np.isfinite(t_coarse)
    q: F32 = np.zeros(len(t_coarse), np.float32)  # (G,), then (rows, cols)
    q[hit] = coarse.depth_weight[hit] / t_coarse[hit]
    q = q.reshape(rows, cols)
    hit = hit.reshape(rows, cols)
    sample_flag = ~coarse.valid.reshape(rows, cols)
    for axis in (0, 1):
        a, b, c = (np.take(q, np.arange(k, q.shape[axis] - 2 + k), axis=axis) for k in range(3))
        second = np.abs(a - 2.0 * b + c)
        spread = np.maximum(np.maximum(a, b), c) - np.minimum(np.minimum(a, b), c)
        jump = (second > JUMP_OF_SPREAD * spread) & (second > JUMP_OF_INVERSE_DEPTH * np.maximum(a, c))
        # The jump lies next to the middle sample, on either side: flag all three.
        for k in range(3):
            index = [slice(None), slice(None)]
            index[axis] = slice(k, q.shape[axis] - 2 + k)
            sample_flag[tuple(index)] |= jump
    corners = (
        (slice(0, -1), slice(0, -1)),
        (slice(0, -1), slice(1, None)),
        (slice(1, None), slice(0, -1)),
        (slice(1, None), slice(1, None)),
    )
    any_hit = np.zeros((rows - 1, cols - 1), bool)
    all_hit = np.ones((rows - 1, cols - 1), bool)
    flag = np.zeros((rows - 1, cols - 1), bool)
    t_min = np.full((rows - 1, cols - 1), np.float32(MAX_RANGE_M))
    t_grid = np.minimum(t_coarse.reshape(rows, cols), np.float32(MAX_RANGE_M))
    for corner in corners:
        any_hit |= hit[corner]
        all_hit &= hit[corner]
        flag |= sample_flag[corner]
        np.minimum(t_min, t_grid[corner], out=t_min)
    # Terrain next to sky within range: an occlusion edge. Cells whose corners all see sky or ground
    # beyond the range see neither (smooth terrain: nothing pokes up between four grid rays).
    beyond = t_min >= MAX_RANGE_M
    flag |= any_hit & ~all_hit
    state = np.full((rows - 1, cols - 1), CELL_NEWTON, np.uint8)
    state[flag] = CELL_MARCH
    state[beyond] = CELL_SKY
    # A bump in the terrain may stand just outside the cell's own corners.
    t_near = t_min
    t_near[t_near >= MAX_RANGE_M] = np.inf
    return state, t_near, q


@dataclass(frozen=True)
class _TerrainPass:
    """A camera's terrain hits after Newton: out (N,) float32 distances (inf: none yet) and the rays
    left to march (`_march`), march (M,) indices into out, march_rays and their t_start (M,); the
    rays' world directions d (N, 3) and d_axes (its columns, contiguous) for shading."""

    d: F32
    d_axes: tuple[F32, F32, F32]
    out: F32
    march: NDArray[np.int64]
    march_rays: _RaySet
    t_start: F32

    def finish(self, t_march: F32) -> F32:
        """(N,) float32 distances to the terrain (inf: none) given the marched rays' t_march (M,)."""
        out = self.out
        out[self.march] = t_march
        out[out >= MAX_RANGE_M] = np.inf
        return out


def _terrain_newton(
    world: World, rays: CameraRays, d: tuple[F32, F32, F32], origin: NDArray[np.floating[Any]], t_coarse: F32
) -> tuple[F32, NDArray[np.int64], _RaySet, F32]:
    """Terrain hits of the camera's rays (unit world directions d, each (N,), from origin (3,))
    where Newton finds them and the rays to march (`_TerrainPass` out, march, march_rays, t_start);
    t_coarse (G,): the grid's hits.

    Each ray's first guess interpolates the grid's inverse depths (exact on planar ground); where
    the grid shows an occlusion edge, the rays are to be marched from just before the cell's nearest
    hit; elsewhere Newton from the guess converges in an iteration or two (rays that do not are
    marched too).
    """
    coarse = rays.coarse
    state, t_near, q_grid = _coarse_cells(coarse, t_coarse)
    ray_state = state.ravel()[coarse.cell_index]
    all_rays = _RaySet.of(world, origin, d)
    out = np.full(len(d[0]), np.inf, np.float32)
    newton = np.nonzero(ray_state == CELL_NEWTON)[0]
    if newton.size:
        q = coarse.interpolate(q_grid).ravel()
        q_newton = q[rays.pixel_index[newton]] if rays.pixel_index is not None else q[newton]
        t_guess = np.full(len(newton), np.float32(MAX_RANGE_M))
        np.divide(rays.depth_weight[newton], q_newton, out=t_guess, where=q_newton > 0.0)
        np.minimum(t_guess, np.float32(MAX_RANGE_M), out=t_guess)
        failed = _newton(world, all_rays.take(newton), t_guess, out, newton)
    else:
        failed = newton
    march = np.concatenate([np.nonzero(ray_state == CELL_MARCH)[0], failed])
    t_start = FALLBACK_START_FRACTION * t_near.ravel()[coarse.cell_index[march]]
    t_start[~np.isfinite(t_start)] = 0.0
    return out, march, all_rays.take(march), t_start.astype(np.float32)


def _terrain_hits(
    world: World,
    rays: CameraRays,
    d: tuple[F32, F32, F32],
    origin: NDArray[np.floating[Any]],
    t_coarse: F32,
    highest_ground_m: float,
) -> F32:
    """(N,) float32 distance along each of the camera's rays (unit world directions d, each (N,),
    from origin (3,)) to the terrain; inf where it sees no terrain; t_coarse (G,): the grid's hits."""
    terrain = _TerrainPass(
        np.zeros((0, 3), np.float32),
        d,
        *_terrain_newton(world, rays, d, origin, t_coarse),  # d (N, 3): unused
    )
    return terrain.finish(_march(world, terrain.march_rays, terrain.t_start, highest_ground_m))


def _concatenate(ray_sets: list[_RaySet]) -> _RaySet:
    """The rays of several sets (one origin each or per ray) as one set with per-ray origins."""

    def joined(name: str) -> F32:
        return np.concatenate(
            [
                np.broadcast_to(np.float32(getattr(r, name)), len(r))
                if np.ndim(getattr(r, name)) == 0
                else getattr(r, name)
                for r in ray_sets
            ]
        ).astype(np.float32)

    return _RaySet(*(joined(name) for name in ("col0", "row0", "z0", "dcol", "drow", "dz")))


# --- objects -------------------------------------------------------------------------------------


def _bounding_sphere(obj: WorldObject) -> tuple[NDArray[np.float64], float]:
    if isinstance(obj, Box):
        hx, hy, hz = obj.half_size_m
        return np.array([*obj.center_xy, obj.base_z_m + hz]), math.sqrt(hx * hx + hy * hy + hz * hz)
    half = 0.5 * obj.height_m
    return np.array([*obj.center_xy, obj.base_z_m + half]), math.hypot(obj.radius_m, half)


def intersect_object(obj: WorldObject, origin: NDArray[np.float64], d: F32) -> F32:
    """(N,) float32 distance to the object along unit rays d (N, 3) from origin; inf: miss."""
    if isinstance(obj, Box):
        return _intersect_box(obj, origin, d)
    if isinstance(obj, Cylinder):
        return _intersect_cylinder(obj, origin, d)
    return _intersect_cone(obj, origin, d)


def object_normals(obj: WorldObject, points: F32) -> F32:
    """(N, 3) float32 outward unit normals of the object's surface at world points (N, 3) on it."""
    cx, cy = obj.center_xy
    if isinstance(obj, Box):
        c, s = math.cos(obj.yaw_rad), math.sin(obj.yaw_rad)
        px, py = points[:, 0] - cx, points[:, 1] - cy
        local = np.stack(
            [c * px + s * py, -s * px + c * py, points[:, 2] - (obj.base_z_m + obj.half_size_m[2])], axis=1
        )
        ratio = np.abs(local) / np.array(obj.half_size_m, np.float32)
        axis = np.argmax(ratio, axis=1)
        rows = np.arange(len(points))
        normal_local = np.zeros_like(local)
        normal_local[rows, axis] = np.sign(local[rows, axis])
        R_world_from_box = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], np.float32)
        return _rotate(normal_local, R_world_from_box)
    px, py = points[:, 0] - cx, points[:, 1] - cy
    if isinstance(obj, Cylinder):
        normal = np.stack([px, py, np.zeros_like(px)], axis=1)
        normal[points[:, 2] >= obj.base_z_m + obj.height_m - 1e-3] = (0.0, 0.0, 1.0)
    else:
        k2 = (obj.radius_m / obj.height_m) ** 2
        pz = points[:, 2] - (obj.base_z_m + obj.height_m)
        normal = np.stack([px, py, -k2 * pz], axis=1)
        normal[points[:, 2] <= obj.base_z_m + 1e-3] = (0.0, 0.0, -1.0)
    norm = np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    # numpy's stubs type norm(axis=...) and so this quotient as Any
    unit: F32 = (normal / norm).astype(np.float32)
    return unit


def _intersect_box(box: Box, origin: NDArray[np.float64], d: F32) -> F32:
    """Slab test in the box's frame, one axis at a time (1-D arrays: no (N, 3) reductions)."""
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    ox, oy = origin[0] - box.center_xy[0], origin[1] - box.center_xy[1]
    o_local = (c * ox + s * oy, -s * ox + c * oy, origin[2] - (box.base_z_m + box.half_size_m[2]))
    dx, dy = d[:, 0], d[:, 1]
    d_local = (np.float32(c) * dx + np.float32(s) * dy, np.float32(-s) * dx + np.float32(c) * dy, d[:, 2])
    t_enter = np.full(len(d), -np.inf, np.float32)
    t_exit = np.full(len(d), np.inf, np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        for o, dl, half in zip(o_local, d_local, box.half_size_m, strict=True):
            inv = np.float32(1.0) / dl
            t1 = np.float32(-half - o) * inv
            t2 = np.float32(half - o) * inv
            np.maximum(t_enter, np.minimum(t1, t2), out=t_enter)
            np.minimum(t_exit, np.maximum(t1, t2), out=t_exit)
    hit = (t_exit >= t_enter) & (t_enter > 0.0)
    return np.where(hit, t_enter, np.float32(np.inf)).astype(np.float32)


def _intersect_cylinder(cyl: Cylinder, origin: NDArray[np.float64], d: F32) -> F32:
    ox, oy = np.float32(origin[0] - cyl.center_xy[0]), np.float32(origin[1] - cyl.center_xy[1])
    oz = np.float32(origin[2])
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    a = dx * dx + dy * dy
    b = 2.0 * (ox * dx + oy * dy)
    c = ox * ox + oy * oy - np.float32(cyl.radius_m**2)
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-b - np.sqrt(disc)) / (2.0 * a)
        t_top = (np.float32(cyl.base_z_m + cyl.height_m) - oz) / dz
    z = oz + t_side * dz
    side_ok = (
        (disc >= 0.0) & (a > 0.0) & (t_side > 0.0) & (z >= cyl.base_z_m) & (z <= cyl.base_z_m + cyl.height_m)
    )
    xt, yt = ox + t_top * dx, oy + t_top * dy
    top_ok = (dz < 0.0) & (t_top > 0.0) & (xt * xt + yt * yt <= cyl.radius_m**2)
    t = np.where(side_ok, t_side, np.float32(np.inf))
    return np.where(top_ok & (t_top < t), t_top, t).astype(np.float32)


def _intersect_cone(cone: Cone, origin: NDArray[np.float64], d: F32) -> F32:
    """Apex at the top: x^2 + y^2 = k^2 (z - apex)^2, k = radius / height, below the apex."""
    k2 = np.float32((cone.radius_m / cone.height_m) ** 2)
    apex_z = cone.base_z_m + cone.height_m
    ox, oy = np.float32(origin[0] - cone.center_xy[0]), np.float32(origin[1] - cone.center_xy[1])
    oz = np.float32(origin[2] - apex_z)
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    a = dx * dx + dy * dy - k2 * dz * dz
    b = 2.0 * (ox * dx + oy * dy - k2 * oz * dz)
    c = ox * ox + oy * oy - k2 * oz * oz
    disc = b * b - 4.0 * a * c
    sq = np.sqrt(np.maximum(disc, 0.0))
    t = np.full(len(d), np.inf, np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        for root in ((-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)):
            z = oz + root * dz
            ok = (disc >= 0.0) & (root > 0.0) & (z <= 0.0) & (z >= -cone.height_m) & (root < t)
            t = np.where(ok, root, t)
        # The base disk, seen from below.
        t_base = (np.float32(-cone.height_m) - oz) / dz
    xb, yb = ox + t_base * dx, oy + t_base * dy
    base_ok = (dz > 0.0) & (t_base > 0.0) & (xb * xb + yb * yb <= cone.radius_m**2) & (t_base < t)
    return np.where(base_ok, t_base, t).astype(np.float32)


def _rotate(vectors: F32, R: NDArray[np.floating[Any]]) -> F32:
    """(N, 3) float32 rows of vectors (N, 3) rotated by R (3, 3), by cv2: no BLAS (CoarseGrid.interpolate)."""
    n = len(vectors)
    # cast: OpenCV's stubs return MatLike (no dtype); transform keeps float32
    return cast(F32, cv2.transform(vectors.reshape(n, 1, 3), np.asarray(R, np.float32)).reshape(n, 3))


def _remap_sky_border(src: NDArray[np.uint8], col: F32, row: F32) -> NDArray[np.uint8]:
    """cv2.remap of src (h, w, 3) at float32 (col, row) maps (2-D, under 2**15 each); sky outside."""
    # cast: OpenCV's stubs return MatLike (no dtype); remap keeps src's uint8
    return cast(
        NDArray[np.uint8],
        cv2.remap(src, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=SKY_BGR),
    )


def _lambert(bgr: tuple[int, int, int], normals: F32) -> NDArray[np.uint8]:
    sun = (SUN_DIRECTION / np.linalg.norm(SUN_DIRECTION)).astype(np.float32)
    cos_sun = normals[:, 0] * sun[0] + normals[:, 1] * sun[1] + normals[:, 2] * sun[2]
    shade = AMBIENT + (1.0 - AMBIENT) * np.clip(cos_sun, 0.0, None)
    # numpy's overloads resolve this product to Any
    lit: NDArray[np.uint8] = np.clip(shade[:, None] * np.array(bgr, np.float32) + 0.5, 0, 255).astype(
        np.uint8
    )
    return lit


# --- cameras -------------------------------------------------------------------------------------


class CameraRaycaster:
    """Renders one camera of a vehicle in a world."""

    def __init__(self, world: World, config: CameraConfig) -> None:
        self.world = world
        self.config = config
        model = make_camera(
            config.model, config.K_matrix, config.D_vector, config.width, config.height, config.fov_deg
        )
        self.rays = CameraRays.build(config, model)
        spheres = [_bounding_sphere(obj) for obj in world.objects]
        # Bounding spheres of all objects: (O, 3) centres and (O,) radii, tested against tiles at once.
        self._sphere_centres = np.array([c for c, _ in spheres], np.float64).reshape(-1, 3)
        self._sphere_radii = np.array([r for _, r in spheres], np.float64)
        # Rays that rise above this (m) see sky: nothing is higher.
        self.highest_ground_m = float(world.height_grid[..., 0].max())
        self._pixel_angle_texels = (self.rays.pixel_angle_rad / np.float32(world.texel_m)).astype(np.float32)

    def coarse_directions(self, T_world_from_camera: NDArray[np.float64]) -> F32:
        """(G, 3) float32 unit world directions of the coarse grid's rays."""
        return _rotate(self.rays.coarse.rays_in_camera, T_world_from_camera[:3, :3])

    def coarse_hits(self, T_world_from_camera: NDArray[np.float64]) -> F32:
        """(G,) float32 distances to the terrain along the coarse grid's rays (inf: none or invalid)."""
        return _coarse_hits([self], [T_world_from_camera])[0]

    def render(
        self, T_world_from_camera: NDArray[np.float64], coarse_hits: F32 | None = None
    ) -> NDArray[np.uint8]:
        """(H, W, 3) BGR uint8 image for the camera at T_world_from_camera (4x4, optical frame).

        coarse_hits: `coarse_hits(T_world_from_camera)` where already computed (for several cameras at once).
        """
        if coarse_hits is None:
            coarse_hits = self.coarse_hits(T_world_from_camera)
        terrain = self.terrain_pass(T_world_from_camera, coarse_hits)
        t_march = _march(self.world, terrain.march_rays, terrain.t_start, self.highest_ground_m)
        return self.finish(T_world_from_camera, terrain, t_march)

    def terrain_pass(self, T_world_from_camera: NDArray[np.float64], coarse_hits: F32) -> _TerrainPass:
        """The camera's terrain hits that Newton finds, and the rays left to march."""
        R = T_world_from_camera[:3, :3].astype(np.float32)
        d = _rotate(self.rays.rays_in_camera, R)
        d_axes = (np.ascontiguousarray(d[:, 0]), np.ascontiguousarray(d[:, 1]), np.ascontiguousarray(d[:, 2]))
        return _TerrainPass(
            d,
            d_axes,
            *_terrain_newton(self.world, self.rays, d_axes, T_world_from_camera[:3, 3], coarse_hits),
        )

    def finish(
        self, T_world_from_camera: NDArray[np.float64], terrain: _TerrainPass, t_march: F32
    ) -> NDArray[np.uint8]:
        """The image, from the terrain pass and its marched rays' distances t_march (M,)."""
        world, rays = self.world, self.rays
        origin = T_world_from_camera[:3, 3]
        n = len(rays.rays_in_camera)
        d, d_axes = terrain.d, terrain.d_axes
        t_best = terrain.finish(t_march)
        object_hit = np.zeros(n, bool)
        object_colours: list[tuple[NDArray[np.int64], NDArray[np.uint8]]] = []
        for k, candidates, nearest_m in self._candidate_rays(T_world_from_camera):
            obj = world.objects[k]
            # Rays whose terrain hit is nearer than the object's bounding sphere cannot see it.
            candidates = candidates[t_best[candidates] > nearest_m]
            if candidates.size == 0:
                continue
            d_candidates = d[candidates]
            t_obj = intersect_object(obj, origin, d_candidates)
            nearer = np.nonzero(t_obj < t_best[candidates])[0]
            if nearer.size == 0:
                continue
            idx = candidates[nearer]
            t_hit = t_obj[nearer]
            t_best[idx] = t_hit
            object_hit[idx] = True
            points = origin.astype(np.float32) + t_hit[:, None] * d_candidates[nearer]
            object_colours.append((idx, _lambert(obj.bgr, object_normals(obj, points))))
        sky = ~np.isfinite(t_best)
        colour = self._shade_terrain(origin, d_axes, t_best, ~sky & ~object_hit)
        # Nearer objects painted later overwrite farther ones: their rays were kept only if nearer.
        for idx, bgr in object_colours:
            colour[idx] = bgr
        height, width = rays.model.height, rays.model.width
        if rays.pixel_index is None:
            return colour.reshape(height, width, 3)
        image = np.zeros((height * width, 3), np.uint8)
        image[rays.pixel_index] = colour
        return image.reshape(height, width, 3)

    def _shade_terrain(
        self, origin: NDArray[np.float64], d: tuple[F32, F32, F32], t: F32, terrain: NDArray[np.bool_]
    ) -> NDArray[np.uint8]:
        """(N, 3) BGR: texture colours of terrain hits (rays d, each (N,), distances t (N,)), each from
        the mip level matching its pixel's footprint (floor(log2(footprint / texel)), clipped);
        other rays get the sky's colour.

        Every ray samples level 0 in one cv2.remap laid out as the image (no gathers, no scatter of
        3-byte rows, which is what costs); the few farther hits are resampled at their level.
        """
        world = self.world
        t_ground = np.where(terrain, t, np.float32(0.0))
        scale = np.float32(1.0 / world.texel_m)
        offset = np.float32(world.half_extent_m / world.texel_m - 0.5)
        # Clamped into the texture, bilinear sampling is BORDER_REPLICATE's; every other ray samples
        # far outside, where the constant border is the sky (cheaper than painting the sky after).
        # In place, one pass per operation (these full-image passes are much of the shading's cost).
        last = np.float32(world.texture_mips[0].shape[0] - 1)
        not_terrain = ~terrain
        col, row = d[0] * scale, d[1] * scale
        for v, o in ((col, origin[0]), (row, origin[1])):
            v *= t_ground
            v += np.float32(o) * scale + offset
            np.maximum(v, np.float32(0.0), out=v)
            np.minimum(v, last, out=v)
            np.copyto(v, np.float32(OUTSIDE_TEXTURE_PX), where=not_terrain)
        # Laid out as the image: one cv2.remap call.
        rays = self.rays
        height, width = rays.model.height, rays.model.width
        map_col: F32
        map_row: F32
        if rays.pixel_index is None:
            map_col, map_row = col.reshape(height, width), row.reshape(height, width)
        else:
            map_col = np.full(height * width, np.float32(OUTSIDE_TEXTURE_PX))
            map_row = np.full(height * width, np.float32(OUTSIDE_TEXTURE_PX))
            map_col[rays.pixel_index], map_row[rays.pixel_index] = col, row
            map_col, map_row = map_col.reshape(height, width), map_row.reshape(height, width)
        colour = _remap_sky_border(world.texture_mips[0], map_col, map_row).reshape(-1, 3)
        if rays.pixel_index is not None:
            colour = colour[rays.pixel_index]
        footprint_texels = t_ground * self._pixel_angle_texels
        far = np.nonzero(footprint_texels >= np.float32(2.0))[0]
        if far.size == 0:
            return colour
        level = np.zeros(len(far), np.int8)
        footprint_far = footprint_texels[far]
        for k in range(2, MIP_LEVELS):
            level += footprint_far >= np.float32(2**k)
        for k in range(1, MIP_LEVELS):
            sel = far[level == k - 1]
            if sel.size:
                # Pixel centres of level k: (col + 0.5) / 2**k - 0.5.
                shrink = np.float32(0.5**k)
                shift = np.float32(0.5 * 0.5**k - 0.5)
                colour[sel] = remap_points(
                    world.texture_mips[k],
                    col[sel] * shrink + shift,
                    row[sel] * shrink + shift,
                    cv2.INTER_LINEAR,
                    cv2.BORDER_REPLICATE,
                )
        return colour

    def _candidate_rays(
        self, T_world_from_camera: NDArray[np.float64]
    ) -> Iterator[tuple[int, NDArray[np.int64], np.float32]]:
        """(object index, indices of the rays of tiles whose cones meet its bounding sphere (all rays if
        the camera is inside it), a distance (m) nearer than any point of the sphere, less
        SPHERE_MARGIN_M) for the objects that some tile may see, in object order.

        All objects' spheres against all tiles in one (tiles, objects) test: per-object calls cost
        more than the arithmetic.
        """
        rays = self.rays
        n_objects = len(self._sphere_radii)
        if n_objects == 0:
            return
        R = T_world_from_camera[:3, :3]
        offset = self._sphere_centres - T_world_from_camera[:3, 3]
        # R.T @ offset per object, as explicit products (no BLAS on the render path).
        to_centre = (offset[:, :, None] * R[None, :, :]).sum(axis=1)
        distance = np.sqrt((to_centre * to_centre).sum(axis=1))
        radius = self._sphere_radii
        nearest_m = (distance - radius - SPHERE_MARGIN_M).astype(np.float32)
        inside = distance <= radius
        with np.errstate(divide="ignore", invalid="ignore"):
            angular_radius = np.arcsin(np.minimum(radius / distance, 1.0))
            unit = to_centre / distance[:, None]
        # Outside the cone around the optical axis that holds every ray: no tile to test.
        seen = (distance <= MAX_RANGE_M + radius) & (
            np.arccos(np.clip(unit[:, 2], -1.0, 1.0)) <= rays.view_half_angle_rad + angular_radius
        )
        tested = np.nonzero(seen & ~inside)[0]
        axis = rays.tile_axis_in_camera
        cos_angle = (
            axis[:, 0, None] * unit[None, tested, 0]
            + axis[:, 1, None] * unit[None, tested, 1]
            + axis[:, 2, None] * unit[None, tested, 2]
        )
        meets = np.arccos(np.clip(cos_angle, -1.0, 1.0)) <= (
            rays.tile_half_angle_rad[:, None] + angular_radius[None, tested]
        )
        column = dict(zip(tested.tolist(), range(len(tested)), strict=True))
        for k in range(n_objects):
            if inside[k] and distance[k] <= MAX_RANGE_M + radius[k]:
                yield k, np.arange(len(rays.rays_in_camera)), nearest_m[k]
                continue
            if k not in column:
                continue
            tiles = np.nonzero(meets[:, column[k]])[0]
            if tiles.size == 0:
                continue
            starts, stops = rays.tile_start[tiles], rays.tile_start[tiles + 1]
            lengths = stops - starts
            # The tiles' runs of tile_order, concatenated without a Python loop over tiles.
            run_start = np.cumsum(lengths) - lengths
            positions = np.arange(int(lengths.sum())) + np.repeat(starts - run_start, lengths)
            yield k, rays.tile_order[positions], nearest_m[k]


def _coarse_hits(
    cameras: list[CameraRaycaster], T_world_from_cameras: list[NDArray[np.float64]]
) -> list[F32]:
    """Per camera (G,) float32 distances to the terrain along its coarse grid's rays (inf: none or
    invalid), marched from the cameras all at once (cameras of one world)."""
    world = cameras[0].world
    directions = [cam.coarse_directions(T) for cam, T in zip(cameras, T_world_from_cameras, strict=True)]
    d = np.concatenate(directions)
    origins = np.concatenate(
        [
            np.broadcast_to(T[:3, 3], (len(dk), 3))
            for T, dk in zip(T_world_from_cameras, directions, strict=True)
        ]
    )
    rays = _RaySet.of(world, origins, (d[:, 0], d[:, 1], d[:, 2]))
    t_start = np.concatenate(
        [
            _near_free_distance(world, T[:3, 3], dk)
            for T, dk in zip(T_world_from_cameras, directions, strict=True)
        ]
    )
    highest_ground_m = max(cam.highest_ground_m for cam in cameras)
    t = _march(world, rays, t_start, highest_ground_m, COARSE_RANGE_M)
    out = np.split(t, np.cumsum([len(dk) for dk in directions])[:-1])
    for cam, tk in zip(cameras, out, strict=True):
        tk[~cam.rays.coarse.valid] = np.inf
    return out


def _near_free_distance(world: World, origin: NDArray[np.float64], d: F32) -> F32:
    """(N,) float32 distances along unit rays d (N, 3) from origin (3,) before which they cannot meet
    the terrain: they stay above the highest ground within NEAR_RADIUS_M of the camera while they are
    that close (the march then skips its many short first steps)."""
    half_cells = math.ceil(NEAR_RADIUS_M / HEIGHT_RASTER_M) + 1
    n_cells = world.height_grid.shape[0]
    col, row = (
        int(np.clip(round((v + world.half_extent_m) / HEIGHT_RASTER_M), 0, n_cells - 1)) for v in origin[:2]
    )
    window = world.height_grid[
        max(row - half_cells, 0) : row + half_cells + 1, max(col - half_cells, 0) : col + half_cells + 1, 0
    ]
    clearance_m = np.float32(origin[2] - float(window.max()))
    if clearance_m <= 0.0:
        return np.zeros(len(d), np.float32)
    horizontal = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    with np.errstate(divide="ignore"):
        t_within = np.float32(NEAR_RADIUS_M) / horizontal
        t_above = np.where(d[:, 2] < 0.0, clearance_m / -d[:, 2], np.float32(np.inf))
    return (np.float32(NEAR_SAFETY) * np.minimum(t_within, t_above)).astype(np.float32)


class VehicleRaycaster:
    """All cameras of a vehicle; renders them in parallel threads (numpy and cv2 release the GIL)."""

    def __init__(
        self, world: World, vehicle: VehicleConfig, size: tuple[int, int] | None = None, threads: int = 2
    ) -> None:
        self.vehicle = vehicle
        configs = [cam if size is None else scaled_camera(cam, *size) for cam in vehicle.cameras]
        self.cameras = [CameraRaycaster(world, cfg) for cfg in configs]
        self._pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 else None

    def render(self, pose: VehiclePose) -> dict[str, NDArray[np.uint8]]:
        """BGR images by camera id for the vehicle at `pose`.

        The coarse grids of all cameras are marched together first (one pass of few rays: per-call
        overhead, not arithmetic, is what it costs), then the cameras render in the threads.
        """
        T_world_from_cameras = [
            (pose.T_world_from_tractor if cam.config.body == "tractor" else pose.T_world_from_trailer)
            @ cam.config.T_body_from_camera
            for cam in self.cameras
        ]
        coarse_hits = _coarse_hits(self.cameras, T_world_from_cameras)
        indices = range(len(self.cameras))

        def terrain(k: int) -> _TerrainPass:
            return self.cameras[k].terrain_pass(T_world_from_cameras[k], coarse_hits[k])

        terrains = list(self._map(terrain, indices))
        # The rays left to march, of all cameras at once (few rays, many steps: overhead-bound).
        t_march = _march(
            self.cameras[0].world,
            _concatenate([p.march_rays for p in terrains]),
            np.concatenate([p.t_start for p in terrains]),
            max(cam.highest_ground_m for cam in self.cameras),
        )
        t_split = np.split(t_march, np.cumsum([len(p.t_start) for p in terrains])[:-1])

        def finish(k: int) -> NDArray[np.uint8]:
            return self.cameras[k].finish(T_world_from_cameras[k], terrains[k], t_split[k])

        images = list(self._map(finish, indices))
        return {cam.config.id: image for cam, image in zip(self.cameras, images, strict=True)}

    def _map(self, fn: Callable[[int], _T], items: range) -> Iterator[_T]:
        """fn over items, in the threads where there are several (results in order)."""
        return map(fn, items) if self._pool is None else self._pool.map(fn, items)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()


def ground_truth_bev(
    world: World, vehicle: VehicleConfig, pose: VehiclePose, exclude_vehicle: bool = True
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """The true ground seen straight down on the vehicle's BEV grid (in the `bev` frame).

    Returns image (H, W, 3) BGR uint8 (the ground texture at each BEV pixel's world (x, y)) and
    mask (H, W) uint8, 255 where that is visible ground: not under an object, inside the world and
    (with exclude_vehicle) not under either body's footprint.
    """
    grid = vehicle.bev
    T_bev_from_pix = np.linalg.inv(grid.T_pix_from_bev)
    cols, rows = np.meshgrid(
        np.arange(grid.width, dtype=np.float64), np.arange(grid.height, dtype=np.float64)
    )
    bev_x = T_bev_from_pix[0, 0] * cols + T_bev_from_pix[0, 1] * rows + T_bev_from_pix[0, 2]
    bev_y = T_bev_from_pix[1, 0] * cols + T_bev_from_pix[1, 1] * rows + T_bev_from_pix[1, 2]
    T = pose.T_world_from_bev
    x = T[0, 0] * bev_x + T[0, 1] * bev_y + T[0, 3]
    y = T[1, 0] * bev_x + T[1, 1] * bev_y + T[1, 3]
    image = world.sample_texture(x, y)
    ground = ~world.is_object_footprint(x, y)
    ground &= (np.abs(x) < world.half_extent_m) & (np.abs(y) < world.half_extent_m)
    if exclude_vehicle:
        for body, footprint in (
            ("tractor", vehicle.bodies.tractor.footprint),
            ("trailer", vehicle.bodies.trailer.footprint),
        ):
            T_body_from_world = np.linalg.inv(
                pose.T_world_from_tractor if body == "tractor" else pose.T_world_from_trailer
            )
            # Straight down: the footprint's outline in the level plane, through the body's frame.
            R = T_body_from_world[:2, :2]
            lx = R[0, 0] * x + R[0, 1] * y + T_body_from_world[0, 3]
            ly = R[1, 0] * x + R[1, 1] * y + T_body_from_world[1, 3]
            under = (
                (lx >= footprint.x_min_m)
                & (lx <= footprint.x_max_m)
                & (ly >= footprint.y_min_m)
                & (ly <= footprint.y_max_m)
            )
            ground &= ~under
    return image, (ground * 255).astype(np.uint8)
