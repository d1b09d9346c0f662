"""Camera images by ray casting against a world's terrain and objects (independent of the BEV code).

Per camera, once: every pixel centre's unit ray in the optical frame (`make_camera(...).unproject`),
its angular size (for the texture's mip level) and 16x16-pixel tiles with a bounding cone each (to
test objects against whole tiles). Per frame: rays into the world, then

- terrain: Newton's method on the ray against the height raster's tangent planes, started at the
  tangent plane under the camera; rays that have not converged after NEWTON_ITERATIONS are marched
  in geometric steps and bisected (rare: grazing rays over bumps);
- objects: analytic intersection (oriented boxes, vertical cylinders, cones) on the rays of the
  tiles whose cone meets the object's bounding sphere; the nearest hit wins;
- shading: the texture is pre-shaded (Lambert, fixed sun); objects get Lambert from their
  normals; misses see the sky.

Everything is float32 numpy / cv2 on whole arrays; results are deterministic.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import CameraConfig, VehicleConfig
from hitchview.geometry.camera import CameraModel, make_camera
from hitchview.sim.motion import VehiclePose
from hitchview.sim.worlds import (
    AMBIENT,
    MIP_LEVELS,
    SKY_BGR,
    SUN_DIRECTION,
    Box,
    Cone,
    Cylinder,
    World,
    WorldObject,
)

F32 = NDArray[np.float32]

TILE_PX = 16
NEWTON_ITERATIONS = 6
# A ray has hit the terrain when it is this close to it vertically (m).
HIT_TOLERANCE_M = 0.003
# Rays go no farther (m).
MAX_RANGE_M = 90.0
# Fallback march: first step (m) and growth per step; bisection steps afterwards.
MARCH_FIRST_M = 0.1
MARCH_GROWTH = 1.15
BISECTION_STEPS = 14
# Denominators of the plane intersection closer to 0 than this are rays parallel to the plane.
PARALLEL_EPS = 1e-6


@dataclass(frozen=True)
class CameraRays:
    """The fixed part of ray casting for one camera (rays sorted by tile).

    rays_in_camera: (N, 3) float32 unit rays of the valid pixels; pixel_index: (N,) linear index
    row * width + col; pixel_angle_rad: (N,) float32 angular pixel size; tile_start: (T + 1,)
    first ray of each tile; tile_axis_in_camera: (T, 3) float64; tile_half_angle_rad: (T,).
    """

    config: CameraConfig
    model: CameraModel
    rays_in_camera: F32
    pixel_index: NDArray[np.int64]
    pixel_angle_rad: F32
    tile_start: NDArray[np.int64]
    tile_axis_in_camera: NDArray[np.float64]
    tile_half_angle_rad: NDArray[np.float64]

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
        flat_valid = valid.ravel()
        index = np.nonzero(flat_valid)[0]
        order = np.argsort(tile.ravel()[index], kind="stable")
        index = index[order]
        tiles = tile.ravel()[index].astype(np.int64)
        n_tiles = math.ceil(w / TILE_PX) * math.ceil(h / TILE_PX)
        tile_start = np.searchsorted(tiles, np.arange(n_tiles + 1))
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
            pixel_index=index.astype(np.int64),
            pixel_angle_rad=angle.ravel()[index].astype(np.float32),
            tile_start=tile_start.astype(np.int64),
            tile_axis_in_camera=axis,
            tile_half_angle_rad=half + angle.max() * 0.5,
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


def _terrain_hits(world: World, origin: NDArray[np.float64], d: F32) -> F32:
    """(N,) float32 distance along each unit ray to the terrain; inf where it sees no terrain.

    Newton on f(t) = z(t) - h(x(t), y(t)), f'(t) = d_z - grad h . d_xy, on the shrinking set of
    rays that have neither converged nor left the world above the terrain.
    """
    cx, cy, cz = (np.float32(v) for v in origin)
    h0, gx0, gy0 = (np.float32(v) for v in world.sample_height(np.array([cx]), np.array([cy]))[0])
    # First step: the tangent plane under the camera.
    denom = d[:, 2] - gx0 * d[:, 0] - gy0 * d[:, 1]
    t = np.divide(h0 - cz, denom, out=np.full(len(d), np.float32(MAX_RANGE_M)), where=denom < -PARALLEL_EPS)
    np.clip(t, 0.0, MAX_RANGE_M, out=t)
    out = np.full(len(d), np.inf, np.float32)
    active = np.arange(len(d))
    ta, da = t, d
    for _ in range(NEWTON_ITERATIONS):
        hg = world.sample_height(cx + ta * da[:, 0], cy + ta * da[:, 1])
        residual = cz + ta * da[:, 2] - hg[:, 0]
        done = np.abs(residual) < HIT_TOLERANCE_M
        out[active[done]] = ta[done]
        # Above the terrain at the end of the range: sky.
        keep = ~done & ~((ta >= MAX_RANGE_M) & (residual > 0.0))
        active, ta, da, residual, hg = active[keep], ta[keep], da[keep], residual[keep], hg[keep]
        if active.size == 0:
            break
        denom = da[:, 2] - hg[:, 1] * da[:, 0] - hg[:, 2] * da[:, 1]
        step = np.divide(residual, denom, out=np.zeros_like(ta), where=denom < -PARALLEL_EPS)
        ta = np.clip(ta - step, 0.0, MAX_RANGE_M)
        # Parallel to / receding from the tangent plane while above it: go to the end of the range.
        ta = np.where((denom >= -PARALLEL_EPS) & (residual > 0.0), np.float32(MAX_RANGE_M), ta)
    if active.size:
        out[active] = _march(world, origin, da)
    out[out >= MAX_RANGE_M] = np.inf
    return out


def _march(world: World, origin: NDArray[np.float64], d: F32) -> F32:
    """First crossing of the terrain by marching geometric steps, then bisection; inf if none."""
    cx, cy, cz = (np.float32(v) for v in origin)
    n = len(d)
    steps = [0.0]
    while steps[-1] < MAX_RANGE_M:
        steps.append(max(MARCH_FIRST_M, steps[-1] * MARCH_GROWTH) if steps[-1] > 0 else MARCH_FIRST_M)
    t_lo = np.zeros(n, np.float32)
    t_hi = np.full(n, np.inf, np.float32)
    found = np.zeros(n, bool)
    for t_k in steps[1:]:
        todo = np.nonzero(~found)[0]
        if todo.size == 0:
            break
        tk = np.float32(t_k)
        dd = d[todo]
        h = world.sample_height(cx + tk * dd[:, 0], cy + tk * dd[:, 1])[:, 0]
        below = cz + tk * dd[:, 2] - h <= 0.0
        hit = todo[below]
        t_hi[hit] = tk
        found[hit] = True
        t_lo[todo[~below]] = tk
    idx = np.nonzero(found)[0]
    lo, hi, dd = t_lo[idx], t_hi[idx], d[idx]
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        h = world.sample_height(cx + mid * dd[:, 0], cy + mid * dd[:, 1])[:, 0]
        below = cz + mid * dd[:, 2] - h <= 0.0
        hi = np.where(below, mid, hi)
        lo = np.where(below, lo, mid)
    out = np.full(n, np.inf, np.float32)
    out[idx] = 0.5 * (lo + hi)
    return out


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
        return normal_local @ R_world_from_box.T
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
    return (normal / norm).astype(np.float32)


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


def _lambert(bgr: tuple[int, int, int], normals: F32) -> NDArray[np.uint8]:
    sun = (SUN_DIRECTION / np.linalg.norm(SUN_DIRECTION)).astype(np.float32)
    shade = AMBIENT + (1.0 - AMBIENT) * np.clip(normals @ sun, 0.0, None)
    return np.clip(shade[:, None] * np.array(bgr, np.float32) + 0.5, 0, 255).astype(np.uint8)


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
        self._spheres = [_bounding_sphere(obj) for obj in world.objects]

    def render(self, T_world_from_camera: NDArray[np.float64]) -> NDArray[np.uint8]:
        """(H, W, 3) BGR uint8 image for the camera at T_world_from_camera (4x4, optical frame)."""
        world, rays = self.world, self.rays
        R = T_world_from_camera[:3, :3].astype(np.float32)
        origin = T_world_from_camera[:3, 3]
        d = rays.rays_in_camera @ R.T
        t_best = _terrain_hits(world, origin, d)
        n = len(d)
        colour = np.empty((n, 3), np.uint8)
        object_hit = np.zeros(n, bool)
        for obj, (centre, radius) in zip(world.objects, self._spheres, strict=True):
            candidates = self._candidate_rays(T_world_from_camera, centre, radius)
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
            colour[idx] = _lambert(obj.bgr, object_normals(obj, points))
        terrain = np.isfinite(t_best) & ~object_hit
        colour[~np.isfinite(t_best)] = SKY_BGR
        self._shade_terrain(origin, d, t_best, terrain, colour)
        image = np.zeros((rays.model.height * rays.model.width, 3), np.uint8)
        image[rays.pixel_index] = colour
        return image.reshape(rays.model.height, rays.model.width, 3)

    def _shade_terrain(
        self,
        origin: NDArray[np.float64],
        d: F32,
        t: F32,
        terrain: NDArray[np.bool_],
        colour: NDArray[np.uint8],
    ) -> None:
        """Texture colours of terrain hits, each from the mip level matching its pixel's footprint."""
        world = self.world
        idx = np.nonzero(terrain)[0]
        if idx.size == 0:
            return
        ti = t[idx]
        x = np.float32(origin[0]) + ti * d[idx, 0]
        y = np.float32(origin[1]) + ti * d[idx, 1]
        footprint = ti * self.rays.pixel_angle_rad[idx]
        with np.errstate(divide="ignore"):
            level = np.floor(np.log2(np.maximum(footprint, 1e-6) / np.float32(world.texel_m)))
        level = np.clip(level, 0, MIP_LEVELS - 1).astype(np.int8)
        for k in range(MIP_LEVELS):
            sel = np.nonzero(level == k)[0]
            if sel.size:
                colour[idx[sel]] = world.sample_texture(x[sel], y[sel], k)

    def _candidate_rays(
        self, T_world_from_camera: NDArray[np.float64], centre: NDArray[np.float64], radius: float
    ) -> NDArray[np.int64]:
        """Indices of the rays of tiles whose cones meet the sphere (all rays if the camera is inside)."""
        rays = self.rays
        to_centre = T_world_from_camera[:3, :3].T @ (centre - T_world_from_camera[:3, 3])
        distance = float(np.linalg.norm(to_centre))
        if distance > MAX_RANGE_M + radius:
            return np.zeros(0, np.int64)
        if distance <= radius:
            return np.arange(len(rays.rays_in_camera))
        angular_radius = math.asin(radius / distance)
        cos_angle = rays.tile_axis_in_camera @ (to_centre / distance)
        angle = np.arccos(np.clip(cos_angle, -1.0, 1.0))
        tiles = np.nonzero(angle <= rays.tile_half_angle_rad + angular_radius)[0]
        if tiles.size == 0:
            return np.zeros(0, np.int64)
        starts, stops = rays.tile_start[tiles], rays.tile_start[tiles + 1]
        return np.concatenate(
            [np.arange(a, b) for a, b in zip(starts, stops, strict=True) if b > a] or [np.zeros(0, np.int64)]
        )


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
        """BGR images by camera id for the vehicle at `pose`."""

        def one(cam: CameraRaycaster) -> NDArray[np.uint8]:
            T_world_from_body = (
                pose.T_world_from_tractor if cam.config.body == "tractor" else pose.T_world_from_trailer
            )
            return cam.render(T_world_from_body @ cam.config.T_body_from_camera)

        if self._pool is None:
            images = [one(cam) for cam in self.cameras]
        else:
            images = list(self._pool.map(one, self.cameras))
        return {cam.config.id: image for cam, image in zip(self.cameras, images, strict=True)}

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
    T_bev_from_pix = np.linalg.inv(grid.T_pix_from_world)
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
