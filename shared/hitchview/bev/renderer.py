"""The BEV renderer: six raw camera images + two body orientations -> one metric bird's-eye view.

Per frame: body poses and ground planes (poses.py), adaptive seams (seams.py), per camera one remap
of the raw image over only the part of the grid it contributes to (lut.py, cached while its pose
moves less than a threshold), photometric gains from the blend zones, one-camera copies outside
the blend zones and feather blending (eq. 3.47) inside them, then the vehicle's outlines. The
cameras, the blend zones and the composition of the output run as jobs on worker threads.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from typing import TypeVar

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.bev.lut import (
    STRIP_MARGIN_PX,
    CameraLut,
    PlaneTable,
    Roi,
    StripMaps,
    compute_lut,
    compute_plane_table,
    polygon_strips,
)
from hitchview.bev.poses import PLANE_MODES, BodyPoses, GroundPlane, PlaneMode, planes_for_mode
from hitchview.bev.seams import Seam, band_polygon, compute_seams, default_ring, ground_axis, region_polygon
from hitchview.closing import Closeable
from hitchview.config.vehicle import CameraConfig, VehicleConfig
from hitchview.geometry.camera import CameraModel, make_camera
from hitchview.geometry.rotations import angle_between
from hitchview.geometry.transforms import transform_points

_T = TypeVar("_T")

# Label of blend-zone pixels in the region label image (cameras are 1..N).
BAND_LABEL = 255
# A table is reused while its camera moves less than recompute_threshold x this lever (m), the
# distance at which a rotation below the threshold moves a point by the same amount.
RECOMPUTE_LEVER_M = 10.0
# Remap tables span this much more than their frame needs (BEV px), so that they stay usable while
# the seams move by less (IMU noise on a standing vehicle moves them by hundredths of a pixel).
REUSE_MARGIN_PX = 3
# Outline colours (BGR): tractor red, trailer blue (seed 3.5.7).
TRACTOR_BGR = (0, 0, 255)
TRAILER_BGR = (255, 0, 0)
OUTLINE_THICKNESS_PX = 2
# Brown & Lowe's gain compensation: intensity noise and gain prior standard deviations.
GAIN_SIGMA_INTENSITY = 10.0
GAIN_SIGMA_GAIN = 0.1
GAIN_LIMITS = (0.5, 2.0)
# Band pixels with fewer common samples than this give no gain constraint.
GAIN_MIN_OVERLAP_PX = 50
# Gains are measured on every n-th blend-zone pixel: means over thousands of pixels need no more.
GAIN_SAMPLE_STRIDE = 4


@dataclass(frozen=True)
class BevSettings:
    """Renderer settings; every field has a unit in its name or is a count/flag."""

    plane_mode: PlaneMode = "tilted"
    # Relative tilts below this are IMU noise or flat ground: one plane avoids ghosting (seed 5.5).
    auto_tilt_threshold_deg: float = 0.5
    blend_width_m: float = 0.6
    lut_step_px: int = 8
    # Bound on the table's interpolation error (image px); cells above it are evaluated exactly.
    lut_tolerance_px: float = 1.0
    recompute_threshold_deg: float = 0.02
    gain_compensation: bool = True
    gain_smoothing: float = 0.3
    draw_vehicle: bool = True
    # Plane tables are this many times coarser than the BEV: they are smooth and sampled
    # bilinearly, and a frame streams a quarter of the memory through the cache.
    plane_table_scale: int = 2
    # Per frame, a camera's remap table is warped on every n-th BEV pixel and interpolated between.
    map_step_px: int = 2
    # Cameras and blend zones are worked on in parallel, one job per worker thread.
    worker_threads: int = 2
    # OpenCV's own thread count while a frame renders with several workers (process-wide, restored
    # after the frame; None leaves it alone): nested thread pools compete for the cores (on 2 cores,
    # 2 workers with OpenCV at 1 thread render 10 % faster than 3 workers with OpenCV at 2).
    opencv_threads: int | None = 1

    def __post_init__(self) -> None:
        if self.plane_mode not in PLANE_MODES:
            raise ValueError(f"plane_mode: expected one of {PLANE_MODES}, got {self.plane_mode!r}")
        if self.blend_width_m < 0.0:
            raise ValueError("blend_width_m: expected >= 0")
        if self.lut_step_px < 1:
            raise ValueError("lut_step_px: expected >= 1")
        if not self.lut_tolerance_px > 0.0:
            raise ValueError("lut_tolerance_px: expected > 0")
        if self.plane_table_scale < 1:
            raise ValueError("plane_table_scale: expected >= 1")
        if self.map_step_px < 1:
            raise ValueError("map_step_px: expected >= 1")
        if self.worker_threads < 1:
            raise ValueError("worker_threads: expected >= 1")
        if self.opencv_threads is not None and self.opencv_threads < 1:
            raise ValueError("opencv_threads: expected >= 1 or None")
        if not 0.0 < self.gain_smoothing <= 1.0:
            raise ValueError("gain_smoothing: expected a weight in (0, 1] for the newest gains")


@dataclass
class BevFrame:
    """One rendered BEV.

    image: (H, W, 3) uint8 BGR; valid: (H, W) uint8, 255 where some camera contributed;
    labels: (H, W) uint8, 1 + index into `camera_ids` of the camera owning each pixel,
    BAND_LABEL inside blend zones, 0 nowhere; missing: cameras without a usable image (their
    region stays empty); gains: per camera (3,) BGR gains applied; planes: plane used per body.
    """

    image: NDArray[np.uint8]
    valid: NDArray[np.uint8]
    labels: NDArray[np.uint8]
    camera_ids: tuple[str, ...]
    missing: tuple[str, ...]
    gains: dict[str, NDArray[np.float64]]
    planes: dict[str, GroundPlane]
    T_pix_from_world: NDArray[np.float64]
    seams: list[Seam] = field(default_factory=list)


@dataclass
class _CameraState:
    config: CameraConfig
    model: CameraModel
    plane_table: PlaneTable | None = None
    lut: CameraLut | None = None
    # The camera pose and plane `lut` was computed for.
    lut_source: tuple[NDArray[np.float64], GroundPlane] | None = None
    recomputed: int = 0
    # The last frame's remap tables over its strips, the pose and plane they were made for, and
    # how many times they were made.
    maps: StripMaps | None = None
    maps_source: tuple[NDArray[np.float64], GroundPlane] | None = None
    maps_built: int = 0


@dataclass(frozen=True)
class _Band:
    """A blend zone's n pixels (rows, cols, and flat = row * width + col, in row order) and the left
    camera's feather weight (n,) float32 in [0, 1]."""

    seam: Seam
    rows: NDArray[np.intp]
    cols: NDArray[np.intp]
    flat: NDArray[np.intp]
    weight_left: NDArray[np.float32]


@dataclass(frozen=True)
class _Warped:
    """A camera's part of the BEV: image (roi, 3) and valid (roi) over `strips` (roi-local)."""

    roi: Roi
    strips: list[tuple[slice, slice]]
    image: NDArray[np.uint8]
    valid: NDArray[np.uint8]


@dataclass(frozen=True)
class _Blended:
    """A blend zone's result: flat BEV pixel indices (n,), colours (n, 3) and validity (n,) uint8."""

    flat: NDArray[np.intp]
    colour: NDArray[np.uint8]
    valid: NDArray[np.uint8]


@dataclass(frozen=True)
class _BandSamples:
    """Both cameras' colours (n, 3) uint8 and validity (n,) bool at a band's n pixels, and their
    overlap: its size in pixels and each camera's mean BGR (3,) over it."""

    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    valid_left: NDArray[np.bool_]
    valid_right: NDArray[np.bool_]
    overlap_px: int
    mean_left: NDArray[np.float64]
    mean_right: NDArray[np.float64]


class BevRenderer(Closeable):
    """Renders BEV frames for one vehicle; keeps per-camera tables, gains and worker threads."""

    def __init__(self, vehicle: VehicleConfig, settings: BevSettings | None = None) -> None:
        self.vehicle = vehicle
        self.settings = settings or BevSettings()
        self.grid = vehicle.bev
        self.T_pix_from_world = vehicle.bev.T_pix_from_world
        self.T_world_from_pix = np.linalg.inv(self.T_pix_from_world)
        self._cameras = [
            _CameraState(
                cam, make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height, cam.fov_deg)
            )
            for cam in vehicle.cameras
        ]
        self.camera_ids = tuple(cam.id for cam in vehicle.cameras)
        self._gains = np.ones((len(self._cameras), 3))
        self._gains_estimated = False
        self._pool: ThreadPoolExecutor | None = None
        self._ring = self._ring_order()
        # A body's plane table must reach every BEV pixel whatever the articulation: the grid's
        # farthest corner from the tractor origin, plus the trailer origin's farthest offset.
        corners = np.array([[x, y] for x in self.grid.forward_m for y in self.grid.left_m])
        self._table_reach_m = float(np.linalg.norm(corners, axis=1).max()) + float(
            np.linalg.norm(vehicle.hitch.position_in_tractor_m)
            + np.linalg.norm(vehicle.hitch.trailer_origin_in_hitch_m)
        )

    # -- geometry -------------------------------------------------------------------------------------

    def _ring_order(self) -> list[int]:
        straight = BodyPoses.from_relative(self.vehicle, (0.0, 0.0), np.eye(3))
        return default_ring(*_ground_layout(self.camera_poses(straight)))

    def camera_poses(self, poses: BodyPoses) -> list[NDArray[np.float64]]:
        """T_bev_from_camera (4x4) of each camera in config order."""
        return [poses.T_bev_from(s.config.body) @ s.config.T_body_from_camera for s in self._cameras]

    def _to_px(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        return xy @ self.T_pix_from_world[:2, :2].T + self.T_pix_from_world[:2, 2]

    def _plane_table(self, index: int) -> PlaneTable:
        """The camera's fixed table on its own body's plane, computed on first use."""
        state = self._cameras[index]
        if state.plane_table is None:
            state.plane_table = compute_plane_table(
                state.model,
                state.config.T_body_from_camera,
                state.config.body,
                self._table_reach_m,
                self.grid.m_per_px * self.settings.plane_table_scale,
                max(self.settings.lut_step_px // self.settings.plane_table_scale, 1),
                self.settings.lut_tolerance_px,
            )
        return state.plane_table

    def _unmoved(
        self,
        source: tuple[NDArray[np.float64], GroundPlane] | None,
        T_bev_from_camera: NDArray[np.float64],
        plane: GroundPlane,
    ) -> bool:
        """Whether the camera and its plane moved less than the recompute threshold since `source`."""
        if source is None:
            return False
        T_then, plane_then = source
        threshold = math.radians(self.settings.recompute_threshold_deg)
        # Translations move with the rotations about the hitch: bound them by threshold x lever.
        shift_limit_m = threshold * RECOMPUTE_LEVER_M
        return (
            angle_between(T_then[:3, :3], T_bev_from_camera[:3, :3]) < threshold
            and plane_then.tilt_to(plane) < threshold
            and float(np.linalg.norm(T_then[:3, 3] - T_bev_from_camera[:3, 3])) < shift_limit_m
            and abs(float(plane_then.normal_in_bev @ (plane.origin_in_bev - plane_then.origin_in_bev)))
            < shift_limit_m
        )

    def _lut_for(
        self, index: int, T_bev_from_camera: NDArray[np.float64], plane: GroundPlane, roi: Roi
    ) -> CameraLut:
        state = self._cameras[index]
        reusable = (
            state.lut is not None
            and state.lut.roi.contains(roi)
            and self._unmoved(state.lut_source, T_bev_from_camera, plane)
        )
        if not reusable:
            state.lut = compute_lut(
                state.model,
                T_bev_from_camera,
                plane,
                self.T_pix_from_world,
                roi,
                self.settings.lut_step_px,
                self.settings.lut_tolerance_px,
            )
            state.lut_source = (T_bev_from_camera.copy(), plane)
            state.recomputed += 1
        assert state.lut is not None
        return state.lut

    def _warp_camera(
        self,
        index: int,
        image: NDArray[np.uint8],
        polys_px: list[NDArray[np.float64]],
        T_bev_from_camera: NDArray[np.float64],
        planes: Mapping[str, GroundPlane],
        poses: BodyPoses,
    ) -> _Warped | None:
        """The camera's image over the strips covering its polygons (its region and blend zones)."""
        state = self._cameras[index]
        plane = planes[state.config.body]
        maps = state.maps
        if maps is not None and self._unmoved(state.maps_source, T_bev_from_camera, plane):
            needed = polygon_strips(polys_px, self.grid.width, self.grid.height)
            if needed is None:
                return None
            if not maps.covers(*needed):
                maps = None
        else:
            maps = None
        if maps is None:
            # Tables are made a little wider than needed, so that seams moving by less than
            # that keep them usable.
            margin_px = STRIP_MARGIN_PX + REUSE_MARGIN_PX
            tiles = polygon_strips(polys_px, self.grid.width, self.grid.height, margin_px)
            if tiles is None:
                return None
            roi, strips = tiles
            if plane.body == state.config.body:
                # On its own body's plane a camera's view is fixed: its table only moves affinely.
                table = self._plane_table(index)
                A = table.affine_from_bev_pixels(poses.T_bev_from(plane.body), plane, self.T_world_from_pix)
                maps = table.strip_maps(A, roi, strips, self.settings.map_step_px)
            else:
                maps = StripMaps.from_lut(self._lut_for(index, T_bev_from_camera, plane, roi), roi, strips)
            state.maps, state.maps_source = maps, (T_bev_from_camera.copy(), plane)
            state.maps_built += 1
        out = np.empty((maps.roi.height, maps.roi.width, 3), np.uint8)
        maps.remap(image, out)
        return _Warped(maps.roi, maps.strips, out, maps.valid)

    def _run(self, jobs: list[Callable[[], _T]]) -> list[_T]:
        """The jobs' results in order, run on the worker threads (or here, with a single worker)."""
        if self.settings.worker_threads == 1 or len(jobs) < 2:
            return [job() for job in jobs]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.settings.worker_threads, thread_name_prefix="bev")
        return [future.result() for future in [self._pool.submit(job) for job in jobs]]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _band(self, seam: Seam, poly_px: NDArray[np.float64]) -> _Band | None:
        """The blend zone's pixels and the left camera's feather weight on each."""
        rows, cols = _convex_polygon_pixels(poly_px, self.grid.width, self.grid.height)
        if rows.size == 0:
            return None
        # The signed distance from the seam is affine in the pixel's (col, row): one pass.
        n, T = seam.normal_xy / self.settings.blend_width_m, self.T_world_from_pix
        per_col, per_row = n @ T[:2, 0], n @ T[:2, 1]
        offset = 0.5 + n @ (T[:2, 2] - seam.start_xy)
        weight_left = np.clip(per_col * cols + per_row * rows + offset, 0.0, 1.0).astype(np.float32)
        return _Band(seam, rows, cols, rows * self.grid.width + cols, weight_left)

    # -- rendering ------------------------------------------------------------------------------------

    def render(
        self,
        images: Mapping[str, NDArray[np.uint8] | None],
        poses: BodyPoses,
        plane_mode: PlaneMode | None = None,
    ) -> BevFrame:
        """Render one BEV from BGR images by camera id (any subset; missing ones stay empty)."""
        limit = self.settings.opencv_threads if self.settings.worker_threads > 1 else None
        if limit is None:
            return self._render(images, poses, plane_mode)
        previous = cv2.getNumThreads()
        cv2.setNumThreads(limit)
        try:
            return self._render(images, poses, plane_mode)
        finally:
            cv2.setNumThreads(previous)

    def _render(
        self,
        images: Mapping[str, NDArray[np.uint8] | None],
        poses: BodyPoses,
        plane_mode: PlaneMode | None,
    ) -> BevFrame:
        settings = self.settings
        mode = plane_mode or settings.plane_mode
        planes = planes_for_mode(poses, mode, math.radians(settings.auto_tilt_threshold_deg))
        H, W = self.grid.height, self.grid.width
        T_cams = self.camera_poses(poses)
        seams = compute_seams(self._ring, *_ground_layout(T_cams))
        n_cams = len(self._cameras)

        labels = np.zeros((H, W), np.uint8)
        region_px: dict[int, NDArray[np.float64]] = {}
        for k, seam in enumerate(seams):
            before = seams[k - 1]
            cam = seam.left_index
            poly = self._to_px(region_polygon(before, seam))
            region_px[cam] = poly
            cv2.fillPoly(labels, [np.round(poly).astype(np.int32)], cam + 1)
        # Blend-zone polygons, one per seam (None without blending), shared by labels and tiles.
        band_px: list[NDArray[np.float64] | None] = [
            self._to_px(band_polygon(seam, settings.blend_width_m)) if settings.blend_width_m > 0.0 else None
            for seam in seams
        ]
        missing = [
            s.config.id
            for s in self._cameras
            if (image := images.get(s.config.id)) is None
            or image.shape[:2] != (s.model.height, s.model.width)
        ]
        present = [i for i, s in enumerate(self._cameras) if s.config.id not in missing]
        # From the second frame on, each camera's gains (estimated up to the frame before, and
        # smoothed over time anyway) are applied right after its remap, while its pixels are in cache.
        early = self._gains.copy() if settings.gain_compensation and self._gains_estimated else None

        def warp(i: int) -> _Warped | None:
            polys = [region_px[i]] + [
                poly
                for seam, poly in zip(seams, band_px, strict=True)
                if poly is not None and i in (seam.left_index, seam.right_index)
            ]
            image = images[self._cameras[i].config.id]
            assert image is not None
            result = self._warp_camera(i, image, polys, T_cams[i], planes, poses)
            if result is not None and early is not None:
                _apply_gain_lut(result, early[i])
            return result

        def band(k: int) -> _Band | None:
            poly = band_px[k]
            return None if poly is None else self._band(seams[k], poly)

        # Cameras and blend zones are independent: one batch of jobs for the worker threads.
        jobs: list[Callable[[], object]] = [partial(warp, i) for i in present]
        jobs += [partial(band, k) for k in range(len(seams))]
        done = self._run(jobs)
        results = zip(present, done[: len(present)], strict=True)
        warped = {i: result for i, result in results if isinstance(result, _Warped)}
        bands = [b if isinstance(b, _Band) else None for b in done[len(present) :]]
        for b in bands:
            if b is not None:
                labels.reshape(-1)[b.flat] = BAND_LABEL
        ones = np.ones((n_cams, 3))
        # Unless this frame's gains are still to be solved (the first frame), the blend zones'
        # colours need no more than their samples: each zone is sampled and blended in one job.
        blend_now = early is not None or not settings.gain_compensation

        def sample(k: int) -> tuple[_BandSamples | None, _Blended | None]:
            b = bands[k]
            if b is None:
                return None, None
            samples = _sample_band(b, warped)
            return samples, _blend(b, samples, ones) if blend_now else None

        sampled = self._run([partial(sample, k) for k in range(len(bands))])
        band_samples = [samples for samples, _ in sampled]
        if settings.gain_compensation:
            self._update_gains(bands, band_samples, n_cams, ones if early is None else early)
        if blend_now:
            gains = ones if early is None else early
            blended = [b for _, b in sampled if b is not None]
        else:
            gains = self._gains
            self._gains_estimated = True

            def apply_gain(i: int) -> None:
                _apply_gain_lut(warped[i], gains[i])

            def blend(k: int) -> _Blended | None:
                b, samples = bands[k], band_samples[k]
                return None if b is None or samples is None else _blend(b, samples, gains)

            late_jobs: list[Callable[[], _Blended | None]] = [partial(apply_gain, i) for i in warped]
            late_jobs += [partial(blend, k) for k in range(len(bands))]
            blended = [b for b in self._run(late_jobs) if isinstance(b, _Blended)]
        image_out = np.zeros((H, W, 3), np.uint8)
        valid_out = np.zeros((H, W), np.uint8)

        def compose(r0: int, r1: int) -> None:
            """Each region's own pixels, then the blend zones, into rows [r0, r1) of the output."""
            for i, w in warped.items():
                a, z = max(r0, w.roi.row0), min(r1, w.roi.row0 + w.roi.height)
                if a >= z:
                    continue
                local, cols = slice(a - w.roi.row0, z - w.roi.row0), w.roi.slices[1]
                own = cv2.bitwise_and(cv2.compare(labels[a:z, cols], i + 1, cv2.CMP_EQ), w.valid[local])
                cv2.copyTo(w.image[local], own, image_out[a:z, cols])
                cv2.bitwise_or(valid_out[a:z, cols], own, valid_out[a:z, cols])
            for b in blended:
                # A band's pixels run row by row: its part in these rows is one slice.
                a, z = np.searchsorted(b.flat, (r0 * W, r1 * W))
                image_out.reshape(-1, 3)[b.flat[a:z]] = b.colour[a:z]
                valid_out.reshape(-1)[b.flat[a:z]] = b.valid[a:z]

        # Each job owns whole rows of the output, so no two write the same memory.
        bounds = np.linspace(0, H, settings.worker_threads + 1).astype(int)
        self._run([partial(compose, int(a), int(z)) for a, z in itertools.pairwise(bounds)])

        if settings.draw_vehicle:
            self._draw_vehicle(image_out, poses)
        return BevFrame(
            image=image_out,
            valid=valid_out,
            labels=labels,
            camera_ids=self.camera_ids,
            missing=tuple(missing),
            gains={self.camera_ids[i]: gains[i].copy() for i in range(n_cams)},
            planes=dict(planes),
            T_pix_from_world=self.T_pix_from_world,
            seams=seams,
        )

    def _update_gains(
        self,
        bands: list[_Band | None],
        band_samples: list[_BandSamples | None],
        n_cams: int,
        applied: NDArray[np.float64],
    ) -> None:
        """Brown & Lowe gain compensation from the blend zones, per channel, smoothed over time.

        applied: (n_cams, 3) the gains the samples already carry, divided out of their means.
        """
        A = np.zeros((3, n_cams, n_cams))
        b = np.zeros((3, n_cams))
        prior = 1.0 / GAIN_SIGMA_GAIN**2
        for k in range(n_cams):
            A[:, k, k] += prior
            b[:, k] += prior
        inv_noise = 1.0 / GAIN_SIGMA_INTENSITY**2
        for band, samples in zip(bands, band_samples, strict=True):
            if samples is None or band is None or samples.overlap_px < GAIN_MIN_OVERLAP_PX:
                continue
            i, j = band.seam.left_index, band.seam.right_index
            n = samples.overlap_px
            m_l, m_r = samples.mean_left / applied[i], samples.mean_right / applied[j]
            # Brown & Lowe weight both terms by the overlap's size: n (g_i m_i - g_j m_j)^2 / sigma_n^2
            # + n (1 - g)^2 / sigma_g^2 for each camera; these are their normal equations.
            A[:, i, i] += n * (m_l * m_l * inv_noise + prior)
            A[:, j, j] += n * (m_r * m_r * inv_noise + prior)
            A[:, i, j] -= n * m_l * m_r * inv_noise
            A[:, j, i] -= n * m_l * m_r * inv_noise
            b[:, i] += n * prior
            b[:, j] += n * prior
        new = np.stack([np.linalg.solve(A[ch], b[ch]) for ch in range(3)], axis=1)
        new = np.clip(new, *GAIN_LIMITS)
        alpha = self.settings.gain_smoothing
        self._gains = (1.0 - alpha) * self._gains + alpha * new

    def _draw_vehicle(self, image: NDArray[np.uint8], poses: BodyPoses) -> None:
        for body, colour in (("tractor", TRACTOR_BGR), ("trailer", TRAILER_BGR)):
            fp = getattr(self.vehicle.bodies, body).footprint
            corners = np.array(
                [
                    [fp.x_max_m, fp.y_max_m, 0.0],
                    [fp.x_max_m, fp.y_min_m, 0.0],
                    [fp.x_min_m, fp.y_min_m, 0.0],
                    [fp.x_min_m, fp.y_max_m, 0.0],
                ]
            )
            xy = transform_points(poses.T_bev_from(body), corners)[:, :2]
            px = np.round(self._to_px(xy)).astype(np.int32)
            cv2.polylines(image, [px], isClosed=True, color=colour, thickness=OUTLINE_THICKNESS_PX)


def _ground_layout(
    T_bev_from_cameras: list[NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(N, 2) camera positions and (N, 2) ground-projected optical axes in the bev plane."""
    positions = np.array([T[:2, 3] for T in T_bev_from_cameras])
    axes = np.array([ground_axis(T[:3, :3]) for T in T_bev_from_cameras])
    return positions, axes


def _convex_polygon_pixels(
    poly_px: NDArray[np.float64], width: int, height: int
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Rows and columns of the grid pixels whose centres lie inside a convex polygon (N, 2).

    Per pixel row, the polygon's span is where the row's line crosses its edges; the pixels are
    generated from the spans without rasterising the polygon's bounding box.
    """
    y_lo = max(int(np.ceil(poly_px[:, 1].min())), 0)
    y_hi = min(int(np.floor(poly_px[:, 1].max())), height - 1)
    if y_hi < y_lo:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    ys = np.arange(y_lo, y_hi + 1, dtype=np.float64)[:, None]
    p, q = poly_px, np.roll(poly_px, -1, axis=0)
    dy = q[:, 1] - p[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ys - p[:, 1]) / dy
        xs = p[:, 0] + t * (q[:, 0] - p[:, 0])
    crosses = (t >= 0.0) & (t <= 1.0) & (dy != 0.0)
    x_lo = np.where(crosses, xs, np.inf).min(axis=1)
    x_hi = np.where(crosses, xs, -np.inf).max(axis=1)
    c_lo = np.clip(np.ceil(x_lo), 0, width).astype(np.intp)
    c_hi = np.clip(np.floor(x_hi) + 1, 0, width).astype(np.intp)
    lengths = np.maximum(c_hi - c_lo, 0)
    total = int(lengths.sum())
    rows = np.repeat(ys[:, 0].astype(np.intp), lengths)
    starts = np.repeat(c_lo - np.cumsum(lengths) + lengths, lengths)
    cols = starts + np.arange(total, dtype=np.intp)
    return rows, cols


def _sample_band(band: _Band, warped: Mapping[int, _Warped]) -> _BandSamples:
    """Both cameras' samples at the band's pixels (a missing camera gives zeros, invalid)."""

    def side(index: int) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
        if index not in warped:
            n = band.rows.shape[0]
            return np.zeros((n, 3), np.uint8), np.zeros(n, np.bool_)
        w = warped[index]
        # One flat index per pixel: a single gather instead of a two-axis fancy index.
        flat = (band.rows - w.roi.row0) * w.roi.width + (band.cols - w.roi.col0)
        return w.image.reshape(-1, 3).take(flat, axis=0), w.valid.reshape(-1).take(flat) > 0

    left, valid_left = side(band.seam.left_index)
    right, valid_right = side(band.seam.right_index)
    stride = slice(None, None, GAIN_SAMPLE_STRIDE)
    both = valid_left[stride] & valid_right[stride]
    mask = both.view(np.uint8)[:, None]
    mean_left = np.array(cv2.mean(left[stride][:, None, :], mask)[:3])
    mean_right = np.array(cv2.mean(right[stride][:, None, :], mask)[:3])
    # The overlap's size in pixels, of which every GAIN_SAMPLE_STRIDE-th was measured.
    overlap_px = int(np.count_nonzero(both)) * GAIN_SAMPLE_STRIDE
    return _BandSamples(left, right, valid_left, valid_right, overlap_px, mean_left, mean_right)


def _blend(band: _Band, samples: _BandSamples, gains: NDArray[np.float64]) -> _Blended:
    """Feather blending (eq. 3.47) of the two cameras over the band's pixels, after their gains.

    A pixel only one camera sees takes that camera's colour; one neither sees stays black.
    """
    left = _apply_gain(samples.left, gains[band.seam.left_index])
    right = _apply_gain(samples.right, gains[band.seam.right_index])
    both = samples.valid_left & samples.valid_right
    w_l = np.where(both, band.weight_left, samples.valid_left.astype(np.float32))
    w_r = np.where(both, np.float32(1.0) - band.weight_left, samples.valid_right.astype(np.float32))
    # As (n, 1) images: one OpenCV pass computes w_l * left + w_r * right.
    colour = cv2.blendLinear(left[:, None, :], right[:, None, :], w_l[:, None], w_r[:, None])
    seen = samples.valid_left | samples.valid_right
    return _Blended(band.flat, colour[:, 0, :], seen.view(np.uint8) * np.uint8(255))


def _apply_gain(colours: NDArray[np.uint8], gain_bgr: NDArray[np.float64]) -> NDArray[np.uint8]:
    """(n, 3) uint8 colours times their per-channel gains."""
    if np.allclose(gain_bgr, 1.0):
        return colours
    return cv2.LUT(colours[:, None, :], _gain_lut(gain_bgr))[:, 0, :]


def _apply_gain_lut(warped: _Warped, gain_bgr: NDArray[np.float64]) -> None:
    """A camera's warped strips times its per-channel gains, in place."""
    if np.allclose(gain_bgr, 1.0):
        return
    table = _gain_lut(gain_bgr)
    for rows, cols in warped.strips:
        cv2.LUT(warped.image[rows, cols], table, dst=warped.image[rows, cols])


def _gain_lut(gain_bgr: NDArray[np.float64]) -> NDArray[np.uint8]:
    """(256, 1, 3) lookup table multiplying each channel by its gain."""
    levels = np.arange(256, dtype=np.float64)[:, None] * gain_bgr[None, :]
    return np.clip(levels + 0.5, 0, 255).astype(np.uint8).reshape(256, 1, 3)
