"""The BEV renderer: six raw camera images + two body orientations -> one metric bird's-eye view.

Per frame: body poses and ground planes (poses.py), adaptive seams (seams.py), per camera one remap
of the raw image over only the part of the grid it contributes to (lut.py, cached while its pose
moves less than a threshold), photometric gains from the blend zones, one-camera copies outside
the blend zones and feather blending (eq. 3.47) inside them, then the vehicle's outlines. The grid
is rendered in row blocks, one job each on worker threads: a block remaps, copies and blends all
its pixels while they are in cache, then fills in what the region owners do not see from the
cameras that do (fallback, planned on the main thread before the jobs start), and no two jobs
write the same rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Literal, TypeVar, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.bev.lut import (
    PERSPECTIVE_MIN_W,
    SENTINEL_PX,
    STRIP_MARGIN_PX,
    STRIP_ROWS_PX,
    PlaneTable,
    Roi,
    StripMaps,
    bev_xy_of_pixels,
    body_from_bev_pixels,
    bounded_strips,
    compute_plane_table,
    polygon_spans,
    split_strips,
    strips_cover,
    strips_from_spans,
)
from hitchview.bev.poses import PLANE_MODES, GroundPlane, PlaneMode, planes_for_mode
from hitchview.bev.seams import (
    Seam,
    band_polygon,
    compute_seams,
    default_ring,
    everywhere_polygon,
    ground_axis,
    region_polygon,
    two_camera_seam,
)
from hitchview.closing import Closeable
from hitchview.config.vehicle import CameraConfig, VehicleConfig
from hitchview.core.poses import BodyPoses
from hitchview.core.vocabulary import BODIES, DECODE_SCALES, BodyName
from hitchview.geometry.camera import CameraModel, make_camera
from hitchview.geometry.rotations import angle_between
from hitchview.geometry.transforms import invert, transform_points

_T = TypeVar("_T")
# A camera's frame in a render: used, too old (counts as missing), or absent / not a usable image.
CameraStatus = Literal["present", "stale", "missing"]
# A Roi and strips local to it.
_Strips = tuple[Roi, list[tuple[slice, slice]]]

# Label of blend-zone pixels in the region label image (cameras are 1..N).
BAND_LABEL = 255
# A table is reused while its camera moves less than recompute_threshold x this lever (m), the
# distance at which a rotation below the threshold moves a point by the same amount.
RECOMPUTE_LEVER_M = 10.0
# Remap tables span this much more than their frame needs (BEV px), so that they stay usable while
# the seams move by less (IMU noise on a standing vehicle moves them by hundredths of a pixel).
REUSE_MARGIN_PX = 3
# A camera on its own plane that moved more than this many recompute thresholds since its tables
# were made is moving: its tables are made no wider than its frame needs.
MOVING_FACTOR = 10.0
# Outline colours (BGR): tractor red, trailer blue (seed 3.5.7).
TRACTOR_BGR = (0, 0, 255)
TRAILER_BGR = (255, 0, 0)
OUTLINE_THICKNESS_PX = 2
# Brown & Lowe's gain compensation: intensity noise and gain prior standard deviations.
GAIN_SIGMA_INTENSITY = 10.0
GAIN_SIGMA_GAIN = 0.1
GAIN_LIMITS = (0.5, 2.0)
# Blend-zone pixels both cameras see, fewer than this per seam, give no gain constraint.
GAIN_MIN_OVERLAP_PX = 50
# Region and zone polygons are filled with vertices at 1/2^n pixel precision.
POLYGON_SHIFT_BITS = 4
# Fallback: where each camera sees is known on cells of this many BEV px (a divisor of STRIP_ROWS_PX).
FALLBACK_CELL_PX = 8
# A camera keeps a cell of its region to itself where it sees that cell and this many cells around
# it (its view's edge, and the unseen strip its tables leave there, lie farther away); in the rest
# of its region the best other camera that sees fills what it does not.
FALLBACK_MARGIN_CELLS = 2
# A camera whose view reaches a cell's neighbours but not its centre fills it only where no camera
# sees the centre: its sampling density counts this much.
REACH_WEIGHT = 1e-3
# Runs of fallback cells in a row band closer than this many cells are remapped as one strip.
FALLBACK_GAP_CELLS = 4
# The outline of ground no camera sees (BGR), drawn with the vehicle's.
UNSEEN_BGR = (0, 200, 255)
UNSEEN_THICKNESS_PX = 1
# The decode-scale rule samples the near field every this many BEV px.
NEAR_FIELD_SAMPLE_PX = 4
NS_PER_MS = 1_000_000
# Feather weights stop short of 0 so that a pixel only one camera sees keeps that camera's colour
# in full (blendLinear divides by the sum of the weights).
FEATHER_FLOOR = 0.01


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
    map_step_px: int = 4
    # The grid is rendered in blocks of this many rows (a multiple of the lookup strips' rows), one
    # job each: more blocks than workers balance their load.
    block_rows_px: int = 256
    # Row blocks are worked on in parallel by this many threads.
    worker_threads: int = 2
    # OpenCV's own thread count while a frame renders with several workers (process-wide, restored
    # after the frame; None leaves it alone): nested thread pools compete for the cores (on 2 cores,
    # 2 workers with OpenCV at 1 thread render 10 % faster than 3 workers with OpenCV at 2).
    opencv_threads: int | None = 1
    # A frame older than this behind the newest frame of a render counts as missing.
    max_age_ms: float = 200.0
    # Decode scales are chosen to sample the ground at least as finely as the BEV cell where a
    # camera's region lies within this distance of the vehicle's outline.
    near_field_m: float = 3.0
    # None: each camera's decode scale by that rule; one of DECODE_SCALES forces it (1: full scale).
    decode_scale: int | None = None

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
        if self.block_rows_px < STRIP_ROWS_PX or self.block_rows_px % STRIP_ROWS_PX:
            raise ValueError(f"block_rows_px: expected a positive multiple of {STRIP_ROWS_PX}")
        if self.worker_threads < 1:
            raise ValueError("worker_threads: expected >= 1")
        if self.opencv_threads is not None and self.opencv_threads < 1:
            raise ValueError("opencv_threads: expected >= 1 or None")
        if not self.max_age_ms > 0.0:
            raise ValueError("max_age_ms: expected > 0")
        if self.near_field_m < 0.0:
            raise ValueError("near_field_m: expected >= 0")
        if self.decode_scale is not None and self.decode_scale not in DECODE_SCALES:
            raise ValueError(
                f"decode_scale: expected None or one of {DECODE_SCALES}, got {self.decode_scale!r}"
            )
        if not 0.0 < self.gain_smoothing <= 1.0:
            raise ValueError("gain_smoothing: expected a weight in (0, 1] for the newest gains")


@dataclass
class BevFrame:
    """One rendered BEV.

    image: (H, W, 3) uint8 BGR; valid: (H, W) uint8, 255 where some camera contributed;
    labels: (H, W) uint8, 1 + index into `camera_ids` of the camera each pixel comes from (the
    owner of its region, or the camera that filled what the owner does not see), BAND_LABEL inside
    blend zones, 0 nowhere; missing: cameras whose frame was not used (absent, not an image of
    the camera at one of DECODE_SCALES, or stale); status: per camera present / stale / missing;
    scales: per camera used, the decode scale its frame came at; gains: per camera (3,) BGR gains
    applied; planes: plane used per body. Regions and blend zones are those of the cameras present.
    """

    image: NDArray[np.uint8]
    valid: NDArray[np.uint8]
    labels: NDArray[np.uint8]
    camera_ids: tuple[str, ...]
    missing: tuple[str, ...]
    gains: dict[str, NDArray[np.float64]]
    planes: dict[BodyName, GroundPlane]
    T_pix_from_bev: NDArray[np.float64]
    seams: list[Seam] = field(default_factory=list)
    status: dict[str, CameraStatus] = field(default_factory=dict)
    scales: dict[str, int] = field(default_factory=dict)


@dataclass
class _CameraState:
    config: CameraConfig
    model: CameraModel
    plane_table: PlaneTable | None = None
    # By decode scale: the camera model, and the plane table (scale 1: plane_table), made on first use.
    models: dict[int, CameraModel] = field(default_factory=dict)
    plane_tables: dict[int, PlaneTable] = field(default_factory=dict)
    # (h, w) float32: image px per metre (full scale) the camera samples its own plane with, on
    # plane-table nodes every `coverage_step` table px; 0 where it does not see.
    coverage: NDArray[np.float32] | None = None
    coverage_step: int = 1
    # How many times its tables were remade off its own body's plane (projected onto another's).
    recomputed: int = 0
    # Remap tables over the camera's region and blend zones, and over what it fills for others.
    primary: _MapCache = field(default_factory=lambda: _MapCache())
    fallback: _MapCache = field(default_factory=lambda: _MapCache())

    @property
    def maps_built(self) -> int:
        return self.primary.built


@dataclass
class _MapCache:
    """A camera's last remap tables, one per row block of the grid (None where it has no strips),
    the strips they cover, the pose and plane and decode scale they were made for, and how many
    times they were made."""

    maps: list[StripMaps | None] = field(default_factory=list)
    strips: _Strips | None = None
    source: tuple[NDArray[np.float64], GroundPlane] | None = None
    scale: int = 1
    built: int = 0


@dataclass(frozen=True)
class _CameraSet:
    """The cameras present in a frame (indices) and their ring order; the full ring when none is."""

    present: tuple[int, ...]
    ring: tuple[int, ...]


@dataclass(frozen=True)
class _CameraWork:
    """A camera's part of a frame: its image, gain matrix (3x3, None for unit gains), its strips
    per row block, and how a block's remap tables are made (None: the kept ones are reused)."""

    index: int
    image: NDArray[np.uint8]
    gain: NDArray[np.float64] | None
    parts: list[_Strips | None]
    build: Callable[[Roi, list[tuple[slice, slice]]], StripMaps] | None
    # Where its tables are kept (those of its region and blend zones, or of what it fills for
    # other cameras' regions' owners).
    cache: _MapCache


@dataclass(frozen=True)
class _ZoneWork:
    """A blend zone of a frame: its seam's cameras, its number in `zone_ids` (1 + seam index), its
    bounding Roi per row block, and the left camera's feather weight a col + b row + c as (a, b, c)
    before it is clipped to [0, 1]."""

    left: int
    right: int
    zone_id: int
    parts: list[Roi | None]
    ramp_from_bev_px: tuple[float, float, float]


@dataclass(frozen=True)
class _Remapped:
    """A camera's remapped strips within a row block: image (roi, 3) and valid (roi)."""

    roi: Roi
    image: NDArray[np.uint8]
    valid: NDArray[np.uint8]


@dataclass(frozen=True)
class _Overlap:
    """Gain statistics of a blend zone within a row block: pixels both cameras see, and their means."""

    left: int
    right: int
    pixels: int
    mean_left: NDArray[np.float64]
    mean_right: NDArray[np.float64]


@dataclass
class _FrameTargets:
    """A frame's outputs that its row-block jobs fill (image, valid, labels where a fallback
    camera fills: each job only its own rows) and the label images they read (regions, and each
    blend zone's number)."""

    image: NDArray[np.uint8]
    valid: NDArray[np.uint8]
    labels: NDArray[np.uint8]
    zone_ids: NDArray[np.uint8]


class BevRenderer(Closeable):
    """Renders BEV frames for one vehicle; keeps per-camera tables, gains and worker threads."""

    def __init__(self, vehicle: VehicleConfig, settings: BevSettings | None = None) -> None:
        self.vehicle = vehicle
        self.settings = settings or BevSettings()
        self.grid = vehicle.bev
        self.T_pix_from_bev = vehicle.bev.T_pix_from_bev
        # cast: numpy's stubs type inv() as floating[Any]; float64 in, float64 out
        self.T_bev_from_pix = cast("NDArray[np.float64]", np.linalg.inv(self.T_pix_from_bev))
        self._cameras = [
            _CameraState(
                cam, make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height, cam.fov_deg)
            )
            for cam in vehicle.cameras
        ]
        for state in self._cameras:
            state.models[1] = state.model
            for scale in DECODE_SCALES[1:]:
                state.models[scale] = state.model.scaled(1.0 / scale)
        # Per camera: its decode scale for each frame size it accepts.
        self._scale_of_size = [
            {(m.height, m.width): scale for scale, m in sorted(s.models.items(), reverse=True)}
            for s in self._cameras
        ]
        self.camera_ids = tuple(cam.id for cam in vehicle.cameras)
        self._decode_scales: dict[str, int] | None = None
        self.near_field_px_per_cell: dict[str, float] = {}
        # How many times the decode scales and the camera sets' plans were worked out.
        self.decode_scale_computations = 0
        self.camera_sets_built = 0
        self._camera_set: _CameraSet | None = None
        self._cells = (-(-vehicle.bev.height // FALLBACK_CELL_PX), -(-vehicle.bev.width // FALLBACK_CELL_PX))
        self._gains = np.ones((len(self._cameras), 3))
        self._gains_estimated = False
        self._pool: ThreadPoolExecutor | None = None
        self._ring = self._ring_order()
        H = self.grid.height
        self._row_bounds = [*range(0, H, self.settings.block_rows_px), H]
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
        return xy @ self.T_pix_from_bev[:2, :2].T + self.T_pix_from_bev[:2, 2]

    def _plane_table(self, index: int, scale: int = 1) -> PlaneTable:
        """The camera's fixed table on its own body's plane for images at 1/scale, made on first use."""
        state = self._cameras[index]
        if scale != 1:
            if scale not in state.plane_tables:
                state.plane_tables[scale] = self._plane_table(index).scaled(scale)
            return state.plane_tables[scale]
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

    def _motion_rad(
        self,
        source: tuple[NDArray[np.float64], GroundPlane] | None,
        T_bev_from_camera: NDArray[np.float64],
        plane: GroundPlane,
    ) -> float:
        """How far the camera and its plane moved since `source`, as an angle (inf without one).

        Translations move with the rotations about the hitch: a shift counts as the rotation that
        moves a point RECOMPUTE_LEVER_M away by as much.
        """
        if source is None:
            return math.inf
        T_then, plane_then = source
        shift_m = max(
            math.dist(T_then[:3, 3].tolist(), T_bev_from_camera[:3, 3].tolist()),
            abs(float(plane_then.normal_in_bev @ (plane.origin_in_bev - plane_then.origin_in_bev))),
        )
        return max(
            angle_between(T_then[:3, :3], T_bev_from_camera[:3, :3]),
            plane_then.tilt_to(plane),
            shift_m / RECOMPUTE_LEVER_M,
        )

    def _plan_camera(
        self,
        index: int,
        image: NDArray[np.uint8],
        scale: int,
        requests: list[tuple[bool, _Strips, Callable[[], _Strips | None]]],
        T_bev_from_camera: NDArray[np.float64],
        planes: Mapping[BodyName, GroundPlane],
        T_bev_from_bodies: Mapping[BodyName, NDArray[np.float64]],
        body_plane_px: Mapping[BodyName, NDArray[np.float64]],
        recomputed: set[int],
    ) -> list[_CameraWork]:
        """The camera's work over the strips covering its polygons (its region and blend zones),
        and over the cells it fills for other cameras.

        requests: (fallback, needed, widened) per kind of work: the strips needed, and a function
        making them a little wider (REUSE_MARGIN_PX), as tables of a standing camera are made,
        so that seams moving by less keep them. Kept tables are reused while the camera moved
        less than the threshold and they span the needed strips. T_bev_from_bodies: per body;
        body_plane_px: per body on its own plane, body_from_bev_pixels; scale: the image's
        decode scale; recomputed: the cameras whose tables this frame has remade off their own
        body's plane so far (counted once a frame).
        """
        state = self._cameras[index]
        plane = planes[state.config.body]
        own_plane = plane.body == state.config.body
        threshold = math.radians(self.settings.recompute_threshold_deg)
        works: list[_CameraWork] = []
        rebuilt: list[tuple[_MapCache, _Strips]] = []
        for fallback, needed, widened in requests:
            cache = state.fallback if fallback else state.primary
            source = cache.source if cache.scale == scale else None
            motion_rad = self._motion_rad(source, T_bev_from_camera, plane)
            if cache.strips is not None and motion_rad < threshold and strips_cover(*cache.strips, *needed):
                parts = [None if m is None else (m.roi, m.strips) for m in cache.maps]
                works.append(_CameraWork(index, image, None, parts, None, cache))
                continue
            tiles = needed
            if not (own_plane and math.isfinite(motion_rad) and motion_rad >= MOVING_FACTOR * threshold):
                # Unlike a moving one (whose tables, made quickly from its plane table, the next
                # frame will not reuse), a standing camera's tables are made to last.
                tiles = widened() or needed
            cache.maps = [None] * (len(self._row_bounds) - 1)
            cache.strips, cache.source, cache.scale = tiles, (T_bev_from_camera.copy(), plane), scale
            cache.built += 1
            rebuilt.append((cache, tiles))
        if not rebuilt:
            return works
        # A camera's view of its own body's plane is fixed: its table moves affinely on that
        # plane, and perspectively onto another body's (plane to plane through its centre).
        table = self._plane_table(index, scale)
        A = self._table_from_bev_px(index, T_bev_from_camera, plane, T_bev_from_bodies, body_plane_px)
        if not own_plane and index not in recomputed:
            state.recomputed += 1
            recomputed.add(index)
        for cache, (tiles_roi, tiles_strips) in rebuilt:
            parts = split_strips(tiles_roi, tiles_strips, self._row_bounds)
            build = partial(table.strip_maps, A, map_step_px=self.settings.map_step_px)
            works.append(_CameraWork(index, image, None, parts, build, cache))
        return works

    def _table_from_bev_px(
        self,
        index: int,
        T_bev_from_camera: NDArray[np.float64],
        plane: GroundPlane,
        T_bev_from_bodies: Mapping[BodyName, NDArray[np.float64]],
        body_plane_px: Mapping[BodyName, NDArray[np.float64]],
    ) -> NDArray[np.float64]:
        """BEV pixel -> the camera's plane-table pixel: (2, 3) affine on its own body's plane
        (body_plane_px: body_from_bev_pixels per body on its own plane), (3, 3) perspective on
        another body's."""
        state = self._cameras[index]
        table = self._plane_table(index)
        body = state.config.body
        if plane.body == body:
            return table.affine_from_body(body_plane_px[body])
        return table.perspective_from_bev_pixels(
            T_bev_from_bodies[body], T_bev_from_camera, plane, self.T_bev_from_pix
        )

    def _widened_strips(
        self,
        groups: list[list[NDArray[np.float64]]],
        spans: list[tuple[NDArray[np.int64], NDArray[np.int64]]],
        n: int,
    ) -> _Strips | None:
        """Strips covering the polygons of groups[n] with REUSE_MARGIN_PX more margin than a frame
        needs; the first call of a frame finds every group's spans (into `spans`) in one pass."""
        if not spans:
            margin_px = STRIP_MARGIN_PX + REUSE_MARGIN_PX
            spans.append(polygon_spans(groups, self.grid.width, self.grid.height, margin_px, STRIP_ROWS_PX))
        c0, c1 = spans[0]
        return strips_from_spans(c0[n], c1[n], self.grid.height, STRIP_ROWS_PX)

    def _cell_strips(self, cells: NDArray[np.uint8], cameras: Sequence[int]) -> dict[int, _Strips]:
        """Per camera i (with any), strips over the cells (Hc, Wc) equal to i + 1: per band of
        STRIP_ROWS_PX rows, one strip per run of its cells in it (runs less than
        FALLBACK_GAP_CELLS apart merged), spanning only the rows of the band that the run's cells
        occupy (only whole cells are filled: no margin is needed). All cameras in one pass."""
        per_strip = STRIP_ROWS_PX // FALLBACK_CELL_PX
        Hc, Wc = cells.shape
        H, W = self.grid.height, self.grid.width
        bands = -(-H // STRIP_ROWS_PX)
        ids = np.array(cameras, np.uint8) + 1
        # Per camera, its cells padded by a column each side: (cameras, bands, per_strip, Wc + 2).
        padded = np.zeros((len(ids), bands * per_strip, Wc + 2), bool)
        np.equal(cells[None, :, :], ids[:, None, None], out=padded[:, :Hc, 1:-1])
        by_band = padded.reshape(len(ids) * bands, per_strip, Wc + 2)
        # cast: numpy's stubs type any(axis=...) as bool | array; on a 3-D array it is an array
        in_band = cast("NDArray[np.bool_]", by_band.any(axis=1))
        # Runs of cells: where a (camera, band) switches on and off (columns of the unpadded cells).
        band_on, start = np.nonzero(in_band[:, 1:] & ~in_band[:, :-1])
        _, stop = np.nonzero(~in_band[:, 1:] & in_band[:, :-1])
        if band_on.size == 0:
            return {}
        # Merge runs of one band whose gap is short: a remap call costs more than a few pixels.
        new_run = np.ones(band_on.size, bool)
        new_run[1:] = (band_on[1:] != band_on[:-1]) | (start[1:] - stop[:-1] >= FALLBACK_GAP_CELLS)
        firsts = np.nonzero(new_run)[0]
        lasts = np.append(firsts[1:], band_on.size) - 1
        band, c_start, c_stop = band_on[firsts], start[firsts], stop[lasts]
        # The rows of its band each run's cells occupy: cells per cell row, counted along columns.
        counts = np.zeros((len(ids) * bands, per_strip, Wc + 3), np.int32)
        np.cumsum(by_band, axis=2, dtype=np.int32, out=counts[:, :, 1:])
        # Padded column c + 1 holds cell column c: run [c_start, c_stop) is padded [c_start + 1, c_stop + 1).
        rows_used = (counts[band, :, c_stop + 1] - counts[band, :, c_start + 1]) > 0
        first_row = np.argmax(rows_used, axis=1)
        last_row = per_strip - 1 - np.argmax(rows_used[:, ::-1], axis=1)
        camera, r0 = np.divmod(band, bands)
        r0 *= STRIP_ROWS_PX
        spans = np.stack(
            [
                r0 + first_row * FALLBACK_CELL_PX,
                np.minimum(r0 + (last_row + 1) * FALLBACK_CELL_PX, H),
                c_start * FALLBACK_CELL_PX,
                np.minimum(c_stop * FALLBACK_CELL_PX, W),
            ],
            axis=1,
        ).tolist()
        # Runs come camera by camera (nonzero's row-major order), each camera's in row order.
        bounds = np.searchsorted(camera, np.arange(len(ids) + 1)).tolist()
        return {
            cameras[n]: bounded_strips(spans[bounds[n] : bounds[n + 1]])
            for n in range(len(ids))
            if bounds[n + 1] > bounds[n]
        }

    def _plan_zone(
        self, k: int, seam: Seam, c0: NDArray[np.int64], c1: NDArray[np.int64]
    ) -> _ZoneWork | None:
        """A blend zone's bounding Rois per row block, from its column spans [c0, c1) per strip (of
        STRIP_ROWS_PX rows), and its feather ramp."""
        used = c1 > c0
        if not used.any():
            return None
        # The strips each row block starts with (blocks start on strip boundaries).
        starts = np.array(self._row_bounds[:-1]) // STRIP_ROWS_PX
        col0 = np.minimum.reduceat(np.where(used, c0, self.grid.width), starts).tolist()
        col1 = np.maximum.reduceat(np.where(used, c1, 0), starts).tolist()
        strip = np.arange(len(c0))
        first = np.minimum.reduceat(np.where(used, strip, len(c0)), starts).tolist()
        last = np.maximum.reduceat(np.where(used, strip, -1), starts).tolist()
        H = self.grid.height
        parts = [
            Roi(a, f * STRIP_ROWS_PX, z - a, min((g + 1) * STRIP_ROWS_PX, H) - f * STRIP_ROWS_PX)
            if z > a
            else None
            for a, z, f, g in zip(col0, col1, first, last, strict=True)
        ]
        # The left camera's weight: the signed distance from the seam over the zone's width, 0.5 on
        # the seam, affine in the pixel's (col, row).
        n, T = seam.normal_xy / self.settings.blend_width_m, self.T_bev_from_pix
        ramp = (float(n @ T[:2, 0]), float(n @ T[:2, 1]), float(0.5 + n @ (T[:2, 2] - seam.start_xy)))
        return _ZoneWork(seam.left_index, seam.right_index, k + 1, parts, ramp)

    def _submit(
        self, jobs: Sequence[Callable[[], _T]], order: Sequence[int] | None = None
    ) -> list[Callable[[], _T]]:
        """The jobs started on the worker threads in `order` (or run here, with a single worker):
        per job, in the jobs' order, a function waiting for its result."""
        if self.settings.worker_threads == 1 or len(jobs) < 2:
            done = [job() for job in jobs]
            return [partial(lambda result: result, result) for result in done]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.settings.worker_threads, thread_name_prefix="bev")
        pool = self._pool
        futures = {k: pool.submit(jobs[k]) for k in (order if order is not None else range(len(jobs)))}
        return [futures[k].result for k in range(len(jobs))]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # -- rendering ------------------------------------------------------------------------------------

    def render(
        self,
        images: Mapping[str, NDArray[np.uint8] | None],
        poses: BodyPoses,
        plane_mode: PlaneMode | None = None,
        stamps_ns: Mapping[str, int] | None = None,
    ) -> BevFrame:
        """Render one BEV from BGR images by camera id (any subset; missing ones stay empty).

        A camera's image may come at any of DECODE_SCALES (e.g. decoded at the scale
        `decode_scales` chose). stamps_ns: capture times by camera id; a frame more than
        `max_age_ms` older than the newest one counts as missing (status "stale").
        """
        limit = self.settings.opencv_threads if self.settings.worker_threads > 1 else None
        if limit is None:
            return self._render(images, poses, plane_mode, stamps_ns)
        with opencv_thread_limit(limit):
            return self._render(images, poses, plane_mode, stamps_ns)

    def camera_status(
        self, images: Mapping[str, NDArray[np.uint8] | None], stamps_ns: Mapping[str, int] | None = None
    ) -> tuple[dict[str, CameraStatus], dict[int, int]]:
        """Per camera id its status, and per camera index used, its image's decode scale."""
        status: dict[str, CameraStatus] = {}
        scales: dict[int, int] = {}
        for i, state in enumerate(self._cameras):
            image = images.get(state.config.id)
            scale = None if image is None else self._scale_of_size[i].get(image.shape[:2])
            if scale is None or image is None or image.ndim != 3 or image.shape[2] != 3:
                status[state.config.id] = "missing"
            else:
                status[state.config.id] = "present"
                scales[i] = scale
        if stamps_ns:
            stamped = [stamps_ns[self.camera_ids[i]] for i in scales if self.camera_ids[i] in stamps_ns]
            newest = max(stamped, default=0)
            max_age_ns = self.settings.max_age_ms * NS_PER_MS
            for i in list(scales):
                stamp = stamps_ns.get(self.camera_ids[i])
                if stamp is not None and newest - stamp > max_age_ns:
                    status[self.camera_ids[i]] = "stale"
                    del scales[i]
        return status, scales

    def _camera_set_for(self, present: tuple[int, ...]) -> _CameraSet:
        """The plan of a set of cameras: made when the set changes, kept while it stays."""
        if self._camera_set is None or self._camera_set.present != present:
            ring = tuple(i for i in self._ring if i in present) or tuple(self._ring)
            self._camera_set = _CameraSet(present, ring)
            self.camera_sets_built += 1
        return self._camera_set

    def _regions(
        self, ring: tuple[int, ...], T_cams: list[NDArray[np.float64]]
    ) -> tuple[list[Seam], dict[int, NDArray[np.float64]]]:
        """The seams of a ring of cameras and each one's region polygon (bev xy)."""
        positions, axes = _ground_layout(T_cams)
        if len(ring) >= 3:
            seams = compute_seams(ring, positions, axes)
            return seams, {
                seam.left_index: region_polygon(seams[k - 1], seam) for k, seam in enumerate(seams)
            }
        if len(ring) == 2:
            seam, polygon_i, polygon_j = two_camera_seam(ring[0], ring[1], positions, axes)
            return [seam], {ring[0]: polygon_i, ring[1]: polygon_j}
        return [], {ring[0]: everywhere_polygon()} if ring else {}

    def _render(
        self,
        images: Mapping[str, NDArray[np.uint8] | None],
        poses: BodyPoses,
        plane_mode: PlaneMode | None,
        stamps_ns: Mapping[str, int] | None,
    ) -> BevFrame:
        settings = self.settings
        mode = plane_mode or settings.plane_mode
        planes = planes_for_mode(poses, mode, math.radians(settings.auto_tilt_threshold_deg))
        H, W = self.grid.height, self.grid.width
        T_cams = self.camera_poses(poses)
        n_cams = len(self._cameras)
        status, scales = self.camera_status(images, stamps_ns)
        present = tuple(sorted(scales))
        camera_set = self._camera_set_for(present)
        seams, regions_xy = self._regions(camera_set.ring, T_cams)

        labels = np.zeros((H, W), np.uint8)
        region_px = {cam: self._to_px(poly) for cam, poly in regions_xy.items()}
        for cam, poly in region_px.items():
            _fill_polygon(labels, poly, cam + 1)
        # Blend-zone polygons, one per seam (None without blending), shared by labels and strips.
        band_px: list[NDArray[np.float64] | None] = [
            self._to_px(band_polygon(seam, settings.blend_width_m)) if settings.blend_width_m > 0.0 else None
            for seam in seams
        ]
        zone_ids = np.zeros((H, W), np.uint8)
        zone_polys: dict[int, NDArray[np.float64]] = {}
        for k, band in enumerate(band_px):
            if band is not None:
                _fill_polygon(labels, band, BAND_LABEL)
                _fill_polygon(zone_ids, band, k + 1)
                zone_polys[k] = band
        # Each camera works on its region and the blend zones beside it.
        camera_polys = [
            [region_px[i]]
            + [
                zone_polys[k]
                for k, seam in enumerate(seams)
                if i in (seam.left_index, seam.right_index) and k in zone_polys
            ]
            for i in present
        ]
        # Every camera's and zone's strips in one pass over all their polygons' edges.
        zone_keys = list(zone_polys)
        c0, c1 = polygon_spans(
            camera_polys + [[zone_polys[k]] for k in zone_keys], W, H, STRIP_MARGIN_PX, STRIP_ROWS_PX
        )
        zones = [
            zone
            for n, k in enumerate(zone_keys)
            if (zone := self._plan_zone(k, seams[k], c0[len(present) + n], c1[len(present) + n])) is not None
        ]
        # Each body on its own plane: BEV pixels to body (x, y), shared by its cameras' tables.
        T_bev_from_bodies = {body: poses.T_bev_from(body) for body in BODIES}
        own_body_px = {}
        for body, T_bev_from_body in T_bev_from_bodies.items():
            own_plane = GroundPlane.of_body(T_bev_from_body, body)
            own_body_px[body] = body_from_bev_pixels(T_bev_from_body, own_plane, self.T_bev_from_pix)
        frame_images: dict[int, NDArray[np.uint8]] = {}
        for i in present:
            image = images[self._cameras[i].config.id]
            assert image is not None
            frame_images[i] = image
        plan = partial(
            self._plan_camera,
            T_bev_from_bodies=T_bev_from_bodies,
            body_plane_px=own_body_px,
            planes=planes,
            recomputed=set(),
        )
        cameras: list[_CameraWork] = []
        widened_spans: list[tuple[NDArray[np.int64], NDArray[np.int64]]] = []
        for n, i in enumerate(present):
            needed = strips_from_spans(c0[n], c1[n], H, STRIP_ROWS_PX)
            if needed is not None:
                widened = partial(self._widened_strips, camera_polys, widened_spans, n)
                cameras += plan(i, frame_images[i], scales[i], [(False, needed, widened)], T_cams[i])

        ones = np.ones((n_cams, 3))
        compose = partial(self._compose, cameras, zones, labels, zone_ids)
        # The overlaps of this frame's composition update the gains (the first frame's, below,
        # have already).
        update_gains = settings.gain_compensation and self._gains_estimated
        if not settings.gain_compensation:
            gains = ones
        elif self._gains_estimated:
            # Each camera's gains, estimated up to the frame before (and smoothed over time anyway),
            # are applied right after its remap, while its pixels are in cache.
            gains = self._gains.copy()
        else:
            # The first frame estimates its gains before it is composed with them; the second pass
            # reuses the remap tables the first one made.
            overlaps = [overlap for wait in compose(ones, [], None)[1] for overlap in wait()]
            self._update_gains(overlaps, ones)
            self._gains_estimated = True
            gains = self._gains.copy()
            cameras = [replace(cam, build=None) for cam in cameras]
            compose = partial(self._compose, cameras, zones, labels, zone_ids)
        # The cells that the owners of their regions do not see, planned before the workers start:
        # planning here while they compose would hold the GIL that each of their OpenCV calls
        # takes back on return (measured: 5-9 % more CPU a frame). Each block fills them right after it is
        # composed, from the cameras that see them, where the composition left them empty.
        fallback_cells, unseen_cells = self._plan_fallback(
            present, scales, region_px, T_cams, planes, T_bev_from_bodies, own_body_px
        )
        fills: list[_CameraWork] = []
        fill_strips = {} if fallback_cells is None else self._cell_strips(fallback_cells, present)
        for i, cells in fill_strips.items():
            # Not widened: at a constant pose the cells repeat exactly and the tables are kept;
            # cameras that move change their cells with the seams anyway.
            fills += plan(i, frame_images[i], scales[i], [(True, cells, lambda: None)], T_cams[i])
        targets, waits = compose(gains, fills, fallback_cells if fills else None)
        overlaps = [overlap for wait in waits for overlap in wait()]
        if update_gains:
            self._update_gains(overlaps, gains)

        if settings.draw_vehicle:
            self._draw_unseen(targets.image, unseen_cells)
            self._draw_vehicle(targets.image, poses)
        return BevFrame(
            image=targets.image,
            valid=targets.valid,
            labels=targets.labels,
            camera_ids=self.camera_ids,
            missing=tuple(cam_id for cam_id, st in status.items() if st != "present"),
            gains={self.camera_ids[i]: gains[i].copy() for i in range(n_cams)},
            planes=dict(planes),
            T_pix_from_bev=self.T_pix_from_bev,
            seams=seams,
            status=status,
            scales={self.camera_ids[i]: scale for i, scale in scales.items()},
        )

    @property
    def decode_scales(self) -> dict[str, int]:
        """Per camera id, the decode scale its frames need (worked out once, on first use).

        The coarsest of DECODE_SCALES at which the image still samples the ground at least as
        finely as the BEV cell (one image pixel per cell or more, in every direction) wherever
        the camera's region lies within `near_field_m` of the vehicle's outline and the camera
        sees; `decode_scale` set forces one. Worked out on each camera's own plane with the
        vehicle straight and level, where every plane mode puts it on the same plane.
        """
        if self._decode_scales is None:
            self._decode_scales, self.near_field_px_per_cell = self._choose_decode_scales()
            self.decode_scale_computations += 1
        return dict(self._decode_scales)

    def _choose_decode_scales(self) -> tuple[dict[str, int], dict[str, float]]:
        """Decode scales by camera id, and the finest-direction image px per BEV cell (full scale)
        each camera's near field is sampled with at its coarsest (inf where it sees none of it)."""
        straight = BodyPoses.from_relative(self.vehicle, (0.0, 0.0), np.eye(3))
        T_cams = self.camera_poses(straight)
        _, regions_xy = self._regions(tuple(self._ring), T_cams)
        H, W = self.grid.height, self.grid.width
        outline = np.zeros((H, W), np.uint8)
        for body in BODIES:
            corners = getattr(self.vehicle.bodies, body).footprint.corners_in_body
            _fill_polygon(
                outline, self._to_px(transform_points(straight.T_bev_from(body), corners)[:, :2]), 255
            )
        # BEV px from the outline (0 on and inside it).
        distance_px = cv2.distanceTransform(cv2.bitwise_not(outline), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        near = distance_px <= self.settings.near_field_m / self.grid.m_per_px
        step = NEAR_FIELD_SAMPLE_PX
        # One BEV cell along columns and rows, in bev metres.
        cell_xy = self.T_bev_from_pix[:2, :2].T
        scales: dict[str, int] = {}
        px_per_cell: dict[str, float] = {}
        for i, state in enumerate(self._cameras):
            region = np.zeros((H, W), np.uint8)
            _fill_polygon(region, self._to_px(regions_xy[i]), 255)
            rows, cols = np.nonzero((region[::step, ::step] > 0) & near[::step, ::step])
            xy = np.stack(bev_xy_of_pixels(self.T_bev_from_pix, cols * step, rows * step), axis=-1)
            T_bev_from_body = straight.T_bev_from(state.config.body)
            plane = GroundPlane.of_body(T_bev_from_body, state.config.body)
            T_camera_from_bev = invert(T_cams[i])
            projected = []
            for offset in (np.zeros(2), cell_xy[0], cell_xy[1]):
                p = xy + offset
                points = np.column_stack([p, plane.height_at(p[:, 0], p[:, 1])])
                pixels, ok = state.model.project(
                    transform_points(T_camera_from_bev, points), inside_image_only=True
                )
                projected.append((pixels, ok))
            seen = projected[0][1] & projected[1][1] & projected[2][1]
            # d(u, v) / d(BEV column, row) per sample: the smaller singular value is the image
            # pixels per cell along the direction the image samples most coarsely.
            J = np.stack([projected[1][0] - projected[0][0], projected[2][0] - projected[0][0]], axis=-1)[
                seen
            ]
            finest = float(np.linalg.svd(J, compute_uv=False)[:, -1].min()) if len(J) else math.inf
            px_per_cell[state.config.id] = finest
            if self.settings.decode_scale is not None:
                scales[state.config.id] = self.settings.decode_scale
            else:
                scales[state.config.id] = max((s for s in DECODE_SCALES if s <= finest), default=1)
        return scales, px_per_cell

    def _coverage(self, index: int) -> NDArray[np.float32]:
        """The camera's sampling density on its own plane's table nodes (see _CameraState.coverage)."""
        state = self._cameras[index]
        if state.coverage is None:
            table = self._plane_table(index)
            step = max(FALLBACK_CELL_PX // (2 * self.settings.plane_table_scale), 1)
            nodes = table.map_px[::step, ::step].astype(np.float64)
            seen = (nodes[..., 0] > SENTINEL_PX / 2).astype(np.uint8)
            density = np.zeros(seen.shape, np.float32)
            if min(seen.shape) >= 2:
                # The smaller singular value of d(u, v) / d(node column, row), per metre.
                du_dr, du_dc = np.gradient(nodes[..., 0])
                dv_dr, dv_dc = np.gradient(nodes[..., 1])
                frob = du_dr**2 + du_dc**2 + dv_dr**2 + dv_dc**2
                det = du_dc * dv_dr - du_dr * dv_dc
                sigma_min = np.sqrt(
                    np.maximum(0.5 * (frob - np.sqrt(np.maximum(frob**2 - 4.0 * det**2, 0.0))), 0.0)
                )
                node_m = step * self.grid.m_per_px * self.settings.plane_table_scale
                # Differences reach the neighbours: a node counts where they all see.
                inner = cv2.erode(seen, np.ones((3, 3), np.uint8)) > 0
                density = np.where(inner, sigma_min / node_m, 0.0).astype(np.float32)
            state.coverage, state.coverage_step = density, step
        return state.coverage

    def _plan_fallback(
        self,
        present: tuple[int, ...],
        scales: Mapping[int, int],
        region_px: Mapping[int, NDArray[np.float64]],
        T_cams: list[NDArray[np.float64]],
        planes: Mapping[BodyName, GroundPlane],
        T_bev_from_bodies: Mapping[BodyName, NDArray[np.float64]],
        own_body_px: Mapping[BodyName, NDArray[np.float64]],
    ) -> tuple[NDArray[np.uint8] | None, NDArray[np.uint8]]:
        """Per cell of FALLBACK_CELL_PX (Hc, Wc): 1 + the camera that fills what the owner of the
        cell's region does not see (0: none; None without cameras), and 255 where no camera sees.

        Where each camera sees comes from its view of its own plane, warped (on the cells) as its
        plane table is; the pixels filled are those its own tables see and the owner's do not.
        The best other camera is the one sampling the ground most finely there.
        """
        Hc, Wc = self._cells
        if not present:
            return None, np.full((Hc, Wc), 255, np.uint8)
        F = FALLBACK_CELL_PX
        # Cell (col, row) centre in BEV px.
        T_px_from_cell = np.array([[F, 0.0, 0.5 * (F - 1)], [0.0, F, 0.5 * (F - 1)], [0.0, 0.0, 1.0]])
        owner = np.zeros((Hc, Wc), np.uint8)
        for i in present:
            _fill_polygon(owner, (region_px[i] - 0.5 * (F - 1)) / F, i + 1)
        full_size = 2 * FALLBACK_MARGIN_CELLS + 1
        full_kernel = np.ones((full_size, full_size), np.uint8)
        reach_kernel = np.ones((3, 3), np.uint8)
        needs = np.zeros((Hc, Wc), bool)
        seen_any = np.zeros((Hc, Wc), np.uint8)
        densities = []
        for i in present:
            state = self._cameras[i]
            density = self._coverage(i)
            A = self._table_from_bev_px(
                i, T_cams[i], planes[state.config.body], T_bev_from_bodies, own_body_px
            )
            M = A @ T_px_from_cell
            # Table px to coverage nodes (w, for a perspective, untouched).
            M[:2] /= state.coverage_step
            flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
            if M.shape[0] == 2:
                in_cells = cv2.warpAffine(density, M, (Wc, Hc), flags=flags, borderValue=0.0)
            else:
                in_cells = cv2.warpPerspective(density, M, (Wc, Hc), flags=flags, borderValue=0.0)
                w = M[2, 0] * np.arange(Wc)[None, :] + M[2, 1] * np.arange(Hc)[:, None] + M[2, 2]
                in_cells[w <= PERSPECTIVE_MIN_W] = 0.0
            densities.append(in_cells)
            seen = cv2.compare(in_cells, 0.0, cv2.CMP_GT)  # type: ignore[call-overload]  # cv2 takes a scalar src2, its stubs do not
            cv2.bitwise_or(seen_any, seen, dst=seen_any)
            mine = owner == i + 1
            needs |= mine & (cv2.erode(seen, full_kernel) == 0)
        # Cells in no region (the polygon through the seams' start points, under the vehicle).
        needs |= owner == 0
        # The best other camera for each cell that needs one (few): where it sees the cell itself
        # its density counts, where its view only reaches a neighbour REACH_WEIGHT of that.
        need_at = np.flatnonzero(needs)
        owner_at = owner.reshape(-1)[need_at]
        fallback: NDArray[np.uint8] = np.zeros(Hc * Wc, np.uint8)  # (Hc * Wc,), then (Hc, Wc)
        best_score = np.zeros(need_at.size, np.float32)
        for n, i in enumerate(present):
            centre = densities[n].reshape(-1)[need_at]
            reach = cv2.dilate(densities[n], reach_kernel).reshape(-1)[need_at] * REACH_WEIGHT
            score = np.where(centre > 0.0, centre, reach) / scales[i]
            better = (score > best_score) & (owner_at != i + 1)
            best_score[better] = score[better]
            fallback[need_at[better]] = i + 1
        fallback = fallback.reshape(Hc, Wc)
        return fallback, cv2.compare(seen_any, 0, cv2.CMP_EQ)  # type: ignore[call-overload]  # cv2 takes a scalar src2, its stubs do not

    def _draw_unseen(self, image: NDArray[np.uint8], unseen_cells: NDArray[np.uint8]) -> None:
        """Outline the ground no camera sees (traced on the fallback cells)."""
        contours, _ = cv2.findContours(unseen_cells, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
        if not contours:
            return
        F = FALLBACK_CELL_PX
        scaled = [np.round(c.astype(np.float64) * F + 0.5 * (F - 1)).astype(np.int32) for c in contours]
        cv2.polylines(image, scaled, isClosed=True, color=UNSEEN_BGR, thickness=UNSEEN_THICKNESS_PX)

    def _compose(
        self,
        cameras: list[_CameraWork],
        zones: list[_ZoneWork],
        labels: NDArray[np.uint8],
        zone_ids: NDArray[np.uint8],
        gains: NDArray[np.float64],
        fills: list[_CameraWork],
        fallback_cells: NDArray[np.uint8] | None,
    ) -> tuple[_FrameTargets, list[Callable[[], list[_Overlap]]]]:
        """The frame's image and validity over the cameras' regions and blend zones, then what the
        fills' cameras see where the region owners did not (fallback_cells: (Hc, Wc), 1 + the
        camera filling each FALLBACK_CELL_PX cell; None without fills), and the blend zones' gain
        statistics, by row blocks on the worker threads: the targets, and per block a function
        waiting for its job (and its overlaps)."""
        H, W = self.grid.height, self.grid.width
        targets = _FrameTargets(np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint8), labels, zone_ids)
        work = self._with_gains(cameras, gains)
        fill_work = self._with_gains(fills, gains)
        blocks = range(len(self._row_bounds) - 1)
        # A block costs about as much as the pixels its cameras remap.
        cost = [
            sum(part[0].width * part[0].height for cam in work + fill_work if (part := cam.parts[b]))
            for b in blocks
        ]
        # Costliest first, so that the last ones to finish are short.
        order = sorted(blocks, key=lambda b: -cost[b])
        jobs = [
            partial(self._compose_block, b, work, zones, targets, fill_work, fallback_cells) for b in blocks
        ]
        return targets, self._submit(jobs, order)

    def _with_gains(self, cameras: list[_CameraWork], gains: NDArray[np.float64]) -> list[_CameraWork]:
        return [
            replace(cam, gain=None if (gains[cam.index] == 1.0).all() else np.diag(gains[cam.index]))
            for cam in cameras
        ]

    def _compose_block(
        self,
        b: int,
        cameras: list[_CameraWork],
        zones: list[_ZoneWork],
        targets: _FrameTargets,
        fills: list[_CameraWork],
        fallback_cells: NDArray[np.uint8] | None,
    ) -> list[_Overlap]:
        """Row block b: each camera's strips remapped, its own region copied, then the blend zones,
        then the fills where the composition left pixels empty."""
        remapped: dict[int, _Remapped] = {}
        for cam in cameras:
            got = self._remap_part(b, cam)
            if got is None:
                continue
            remapped[cam.index] = got
            rows, cols = got.roi.slices
            # The camera's own region, where it sees.
            own = cv2.compare(targets.labels[rows, cols], cam.index + 1, cv2.CMP_EQ)  # type: ignore[call-overload]  # cv2 takes a scalar src2, its stubs do not
            cv2.bitwise_and(own, got.valid, dst=own)
            cv2.copyTo(got.image, own, targets.image[rows, cols])
            cv2.bitwise_or(targets.valid[rows, cols], own, dst=targets.valid[rows, cols])
        overlaps = []
        for zone in zones:
            roi = zone.parts[b]
            if roi is not None:
                overlap = _blend_zone(zone, roi, remapped, targets)
                if overlap is not None:
                    overlaps.append(overlap)
        filling = [cam for cam in fills if cam.parts[b] is not None] if fallback_cells is not None else []
        if not filling:
            return overlaps
        assert fallback_cells is not None
        # The filling camera of each of the block's pixels, made here: the fills' strips slice it.
        r0, r1 = self._row_bounds[b], self._row_bounds[b + 1]
        block = Roi(0, r0, self.grid.width, r1 - r0)
        fallback_ids = _cells_over(fallback_cells, block)
        for cam in filling:
            if (got := self._remap_part(b, cam)) is None:
                continue
            at, ids = got.roi.slices, fallback_ids[block.sub(got.roi)]
            fill = cv2.compare(ids, cam.index + 1, cv2.CMP_EQ)  # type: ignore[call-overload]  # cv2 takes a scalar src2, its stubs do not
            cv2.bitwise_and(fill, got.valid, dst=fill)
            # Not where the composition left a pixel valid (255 - 255 saturates to 0).
            cv2.subtract(fill, targets.valid[at], dst=fill)
            cv2.copyTo(got.image, fill, targets.image[at])
            cv2.bitwise_or(targets.valid[at], fill, dst=targets.valid[at])
            # The label where filled is the filling camera's, as fallback_ids holds it there.
            cv2.copyTo(ids, fill, targets.labels[at])
        return overlaps

    def _maps_part(self, b: int, cam: _CameraWork) -> StripMaps | None:
        """The camera's remap tables in row block b (made first where needed); None where it has
        no strips there."""
        part = cam.parts[b]
        if part is None:
            return None
        if cam.build is not None:
            cam.cache.maps[b] = cam.build(*part)
        return cam.cache.maps[b]

    def _remap_part(self, b: int, cam: _CameraWork) -> _Remapped | None:
        """The camera's strips in row block b remapped (tables made first where needed), gains
        applied; None where it has none there."""
        maps = self._maps_part(b, cam)
        if maps is None:
            return None
        image = np.empty((maps.roi.height, maps.roi.width, 3), np.uint8)
        maps.remap(cam.image, image)
        if cam.gain is not None:
            cv2.transform(image, cam.gain, dst=image)
        return _Remapped(maps.roi, image, maps.valid)

    def _update_gains(self, overlaps: list[_Overlap], applied: NDArray[np.float64]) -> None:
        """Brown & Lowe gain compensation from the blend zones, per channel, smoothed over time.

        applied: (n_cams, 3) the gains the overlaps' means already carry, divided out of them.
        """
        n_cams = len(self._cameras)
        # One overlap per seam: its pieces from the row blocks pooled.
        pooled: dict[tuple[int, int], list[NDArray[np.float64]]] = {}
        for o in overlaps:
            sums = pooled.setdefault((o.left, o.right), [np.zeros(1), np.zeros(3), np.zeros(3)])
            sums[0] += o.pixels
            sums[1] += o.pixels * o.mean_left
            sums[2] += o.pixels * o.mean_right
        A = np.zeros((3, n_cams, n_cams))
        b = np.zeros((3, n_cams))
        prior = 1.0 / GAIN_SIGMA_GAIN**2
        for k in range(n_cams):
            A[:, k, k] += prior
            b[:, k] += prior
        inv_noise = 1.0 / GAIN_SIGMA_INTENSITY**2
        for (i, j), (count, sum_left, sum_right) in pooled.items():
            n = float(count[0])
            if n < GAIN_MIN_OVERLAP_PX:
                continue
            m_l, m_r = sum_left / n / applied[i], sum_right / n / applied[j]
            # Brown & Lowe weight both terms by the overlap's size: n (g_i m_i - g_j m_j)^2 / sigma_n^2
            # + n (1 - g)^2 / sigma_g^2 for each camera; these are their normal equations.
            A[:, i, i] += n * (m_l * m_l * inv_noise + prior)
            A[:, j, j] += n * (m_r * m_r * inv_noise + prior)
            A[:, i, j] -= n * m_l * m_r * inv_noise
            A[:, j, i] -= n * m_l * m_r * inv_noise
            b[:, i] += n * prior
            b[:, j] += n * prior
        new = np.linalg.solve(A, b[..., None])[..., 0].T
        new = np.clip(new, *GAIN_LIMITS)
        alpha = self.settings.gain_smoothing
        self._gains = (1.0 - alpha) * self._gains + alpha * new

    def _draw_vehicle(self, image: NDArray[np.uint8], poses: BodyPoses) -> None:
        outlines: tuple[tuple[BodyName, tuple[int, int, int]], ...] = (
            ("tractor", TRACTOR_BGR),
            ("trailer", TRAILER_BGR),
        )
        for body, colour in outlines:
            corners = getattr(self.vehicle.bodies, body).footprint.corners_in_body
            xy = transform_points(poses.T_bev_from(body), corners)[:, :2]
            px = np.round(self._to_px(xy)).astype(np.int32)
            cv2.polylines(image, [px], isClosed=True, color=colour, thickness=OUTLINE_THICKNESS_PX)


@contextmanager
def opencv_thread_limit(threads: int) -> Iterator[None]:
    """OpenCV's thread count set to `threads` inside the block (process-wide), restored after it."""
    previous = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        yield
    finally:
        cv2.setNumThreads(previous)


def _ground_layout(
    T_bev_from_cameras: list[NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(N, 2) camera positions and (N, 2) ground-projected optical axes in the bev plane."""
    positions = np.array([T[:2, 3] for T in T_bev_from_cameras])
    axes = np.array([ground_axis(T[:3, :3]) for T in T_bev_from_cameras])
    return positions, axes


def _cells_over(cells: NDArray[np.uint8], roi: Roi) -> NDArray[np.uint8]:
    """(roi.height, roi.width): the value of the FALLBACK_CELL_PX cell (of cells (Hc, Wc)) each
    BEV pixel of roi lies in."""
    F = FALLBACK_CELL_PX
    i0, j0 = roi.row0 // F, roi.col0 // F
    i1, j1 = -(-(roi.row0 + roi.height) // F), -(-(roi.col0 + roi.width) // F)
    block = cells[i0:i1, j0:j1]
    # cast: OpenCV's stubs return MatLike (no dtype); resize keeps uint8
    fine = cast(
        "NDArray[np.uint8]",
        cv2.resize(block, (block.shape[1] * F, block.shape[0] * F), interpolation=cv2.INTER_NEAREST),
    )
    r, c = roi.row0 - i0 * F, roi.col0 - j0 * F
    return fine[r : r + roi.height, c : c + roi.width]


def _fill_polygon(image: NDArray[np.uint8], poly_px: NDArray[np.float64], value: int) -> None:
    """Fill a convex polygon (N, 2) of BEV pixel coordinates, at sub-pixel vertex precision."""
    scale = 1 << POLYGON_SHIFT_BITS
    vertices = np.round(poly_px * scale).astype(np.int32)
    cv2.fillConvexPoly(image, vertices, value, cv2.LINE_8, POLYGON_SHIFT_BITS)


def _blend_zone(
    zone: _ZoneWork, roi: Roi, remapped: Mapping[int, _Remapped], targets: _FrameTargets
) -> _Overlap | None:
    """Feather blending (eq. 3.47) of the zone's two cameras over its pixels in `roi` (one row block).

    The zone's pixels are gathered into one row, blended there and put back, so that the work
    is on them alone, not on the zone's slanted bounding box. A pixel only one camera sees takes
    that camera's colour; one neither sees stays black. Returns the pixels both see and their
    means, for the gains, or None where there are none.
    """
    sides = [remapped.get(zone.left), remapped.get(zone.right)]
    for side in sides:
        if side is not None:
            roi = roi.intersection(side.roi)
    if roi.empty or (sides[0] is None and sides[1] is None):
        return None
    rows, cols = roi.slices
    points = cv2.findNonZero(cv2.compare(targets.zone_ids[rows, cols], zone.zone_id, cv2.CMP_EQ))  # type: ignore[call-overload]  # cv2 takes a scalar src2, its stubs do not
    if points is None:
        return None
    # (1, n, 2) roi-local (col, row) of the zone's pixels, in row order.
    points = points.reshape(1, -1, 2)
    n = points.shape[1]
    points_int16 = points.astype(np.int16)
    colours: list[NDArray[np.uint8]] = []
    valids: list[NDArray[np.uint8]] = []
    for side in sides:
        if side is None:
            colours.append(np.zeros((1, n, 3), np.uint8))
            valids.append(np.zeros((1, n), np.uint8))
            continue
        # Nearest-neighbour remap at integer points: a gather in OpenCV.
        at = cv2.add(points_int16, (roi.col0 - side.roi.col0, roi.row0 - side.roi.row0, 0, 0))
        # cast: OpenCV's stubs return MatLike (no dtype); remap keeps the uint8 of image and valid
        # (types quoted in the per-frame casts: subscripting one costs microseconds at run time)
        colours.append(cast("NDArray[np.uint8]", cv2.remap(side.image, at, None, cv2.INTER_NEAREST)))
        valids.append(cast("NDArray[np.uint8]", cv2.remap(side.valid, at, None, cv2.INTER_NEAREST)))
    # Both cameras' feather weights, clipped, each only where its camera sees: blendLinear
    # divides by the weights' sum. Both ramps come from one pass (OpenCV's 2 -> 2 channel
    # transform is its fast one).
    a, b, c = zone.ramp_from_bev_px
    c += a * roi.col0 + b * roi.row0
    ramps = cv2.transform(points.astype(np.float32), np.array([[a, b, c], [-a, -b, 1.0 - c]]))
    np.clip(ramps, FEATHER_FLOOR, 1.0 - FEATHER_FLOOR, out=ramps)
    weights = [
        cv2.multiply(np.ascontiguousarray(ramps[..., k]), valid, scale=1.0 / 255.0, dtype=cv2.CV_32F)
        for k, valid in enumerate(valids)
    ]
    # cast: OpenCV's stubs return MatLike (no dtype); blendLinear keeps the colours' uint8
    colour = cast("NDArray[np.uint8]", cv2.blendLinear(colours[0], colours[1], weights[0], weights[1]))
    flat = (points[0, :, 1] + roi.row0) * targets.image.shape[1] + (points[0, :, 0] + roi.col0)
    # Pixels as 3-byte items: one element per pixel for numpy's scatter.
    # np.put: a third faster than an indexed assignment for 3-byte items.
    np.put(_as_pixels(targets.image), flat, _as_pixels(colour))
    np.put(targets.valid.reshape(-1), flat, cv2.bitwise_or(valids[0], valids[1])[0])
    both = cv2.bitwise_and(valids[0], valids[1])
    pixels = cv2.countNonZero(both)
    if pixels == 0:
        return None
    means = [np.array(cv2.mean(colour, both)[:3]) for colour in colours]
    return _Overlap(zone.left, zone.right, pixels, means[0], means[1])


def _as_pixels(image: NDArray[np.uint8]) -> NDArray[np.void]:
    """A contiguous (..., 3) uint8 image viewed as a flat array of 3-byte pixels."""
    return image.reshape(-1, 3).view(np.dtype((np.void, 3)))[:, 0]
