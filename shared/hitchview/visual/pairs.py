"""One camera pair (a tractor camera and a trailer camera on the same side): geometry and pose methods.

Eq. 3.13 chains a pair's relative camera rotation into the articulation:
    R_tractor_from_trailer = R_tractor_from_camA @ R_camA_from_camB @ R_camB_from_trailer,
camera A on the tractor, camera B on the trailer. Three ways to measure it, on the same features:

- `essential`: RANSAC on the essential matrix of the undistorted bearings, `recoverPose` (seed
  2.3.1-2.3.2). Uses everything the two cameras see, ground and objects above it.
- `homography`: RANSAC on the ground-plane homography of the bearings that hit the ground, decomposed
  with the plane normal known from the extrinsics (it picks among OpenCV's four solutions).
- `epipolar`: the essential matrix constrained by the hitch: for an articulation R the pair's whole
  relative pose follows from the extrinsics and the hitch geometry (the translation too), so one angle
  is searched (the yaw, roll and pitch held level) by a robust score of the bearings' angular
  distances to their epipolar planes, then refined. One degree of freedom instead of five: a handful
  of correct matches fix it, and far features (objects, scenery) count as much as near ground.
- `topdown`: each camera's image warped onto its own body's ground plane, in a grid centred on the
  hitch with that body's axes. On one plane the two views differ by a planar rigid motion (a rotation
  about the hitch by the articulation yaw), perspective removed, so descriptors match across the
  very different viewpoints of the two bodies. Yaw only: roll and pitch are left to the IMUs.

Every method returns a `PairResult` with its articulation, the standard deviation of its yaw from the
fit's residuals and the spread of its inliers, and counts.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import CameraConfig, VehicleConfig, VisualPairConfig
from hitchview.geometry.camera import CameraModel, make_camera
from hitchview.geometry.rotations import rot_z, rpy_deg_from_matrix
from hitchview.geometry.transforms import invert, transform_points
from hitchview.visual.features import Features, descriptor_distances, detect, match, norm_of

__all__ = ["METHODS", "Method", "PairGeometry", "PairResult", "TopDownGrid", "estimate_pair"]

Method = Literal["topdown", "epipolar", "essential", "homography"]
METHODS: tuple[Method, ...] = ("topdown", "epipolar", "essential", "homography")
Matrix3 = NDArray[np.float64]
FloatArray = NDArray[np.float64]

UP = np.array([0.0, 0.0, 1.0])
# Bearings farther than this from the optical axis are left out of the essential / homography fits:
# normalized image coordinates (tan of the angle) explode towards 90 degrees.
MAX_BEARING_ANGLE_DEG = 75.0
# Pixels whose rays rise more than this above the horizon see sky: no features worth searching.
MAX_ELEVATION_DEG = 12.0
# The top-down grid's validity mask is eroded by this many cells: the warp's edge is a false corner.
TOPDOWN_EDGE_CELLS = 6
# A fitted planar motion with a scale outside 1 +- this is no rigid motion: a wrong fit.
TOPDOWN_MAX_SCALE_ERROR = 0.05
# RANSAC's success probability and iteration cap.
RANSAC_CONFIDENCE = 0.999
RANSAC_MAX_ITERATIONS = 2000
# The constrained searches: each feature's nearest descriptors considered before geometry, guided
# matching within this many RANSAC thresholds of the predicted place, and the runner-up yaw at least
# DISTINCT_PEAK_DEG away must cost this many inliers' worth more (else the answer is ambiguous).
CANDIDATES_PER_FEATURE = 3
SEARCH_FEATURES = 300
# The top-down yaw search's step: at a 5 m lever arm half a step moves a point by less than the
# RANSAC threshold, so the grid cannot step over the answer.
TOPDOWN_STEP_DEG = 0.5
GUIDED_RADIUS_THRESHOLDS = 2.0
DISTINCT_PEAK_DEG = 3.0
# 6: in the simulator's drives the correct answers' margins lie above ~6 (5th percentile), and the
# gross wrong ones (ten-odd inliers on repetitive marks) at 4-6.
MIN_PEAK_MARGIN_INLIERS = 6.0
# Roll and pitch of the top-down method are not observed: this sigma tells the filter so.
UNOBSERVED_SIGMA_DEG = 30.0
# The residual scale of a fit never drops below this share of its RANSAC threshold (a handful of
# inliers can agree by chance far better than the measurement noise).
MIN_RESIDUAL_SHARE = 0.25


@dataclass(frozen=True)
class TopDownGrid:
    """A metric grid on a body's ground plane, hitch-centred, the body's axes (BEV layout).

    Cell (col, row) centre: x = x_max_m - (row + 0.5) m_per_px, y = y_max_m - (col + 0.5) m_per_px.
    """

    x_max_m: float
    y_max_m: float
    m_per_px: float
    width: int
    height: int

    def xy_of_pixels(self, pixels_px: FloatArray) -> FloatArray:
        """(N, 2) hitch-frame (x, y) metres of (N, 2) grid pixels (col, row)."""
        x = self.x_max_m - (pixels_px[:, 1] + 0.5) * self.m_per_px
        y = self.y_max_m - (pixels_px[:, 0] + 0.5) * self.m_per_px
        return np.stack([x, y], axis=-1)

    def cell_centres(self) -> FloatArray:
        """(height, width, 2) hitch-frame (x, y) of every cell."""
        cols, rows = np.meshgrid(np.arange(self.width), np.arange(self.height))
        pixels = np.stack([cols.ravel(), rows.ravel()], axis=-1).astype(np.float64)
        return self.xy_of_pixels(pixels).reshape(self.height, self.width, 2)


@dataclass
class _CameraSide:
    """One camera of a pair at one input scale: its model, warp tables and search masks."""

    config: CameraConfig
    model: CameraModel
    T_camera_from_hitch: NDArray[np.float64]  # 4x4, hitch-centred frame with the body's axes
    image_mask: NDArray[np.uint8]
    topdown_map_x: NDArray[np.float32]
    topdown_map_y: NDArray[np.float32]
    topdown_mask: NDArray[np.uint8]


@dataclass(frozen=True)
class PairResult:
    """One pair's measurement. R_tractor_from_trailer and the sigmas are None when it declined."""

    name: str
    method: Method
    matches: int
    inliers: int
    R_tractor_from_trailer: Matrix3 | None = None
    sigma_yaw_deg: float = math.inf
    sigma_roll_pitch_deg: float = math.inf
    reason: str = ""

    @property
    def valid(self) -> bool:
        return self.R_tractor_from_trailer is not None

    @property
    def yaw_deg(self) -> float:
        if self.R_tractor_from_trailer is None:
            return math.nan
        return rpy_deg_from_matrix(self.R_tractor_from_trailer)[2]

    @property
    def inlier_ratio(self) -> float:
        return self.inliers / self.matches if self.matches else 0.0


@dataclass(frozen=True)
class PairThresholds:
    """Exit conditions (seed 3.4.2) and RANSAC thresholds, from the estimator's settings."""

    min_matches: int
    min_inliers: int
    min_inlier_ratio: float
    ransac_threshold_px: float
    topdown_ransac_threshold_m: float
    ratio_test: float
    cross_check: bool


def _hitch_in_body(vehicle: VehicleConfig, body: str) -> FloatArray:
    hitch = vehicle.hitch
    if body == "tractor":
        return np.array(hitch.position_in_tractor_m, dtype=np.float64)
    return -np.array(hitch.trailer_origin_in_hitch_m, dtype=np.float64)


@dataclass
class PairGeometry:
    """What is computed once per pair and input scale: extrinsics, the top-down grid and tables."""

    config: VisualPairConfig
    tractor: _CameraSide
    trailer: _CameraSide
    grid: TopDownGrid
    # (hitch in the tractor, trailer origin in the hitch), metres: the pair's translation follows.
    hitch: tuple[FloatArray, FloatArray]
    image_factor: float = 1.0

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def R_tractor_from_camA(self) -> Matrix3:
        return self.tractor.config.R_body_from_camera

    @property
    def R_trailer_from_camB(self) -> Matrix3:
        return self.trailer.config.R_body_from_camera

    def articulation_of(self, R_camA_from_camB: Matrix3) -> Matrix3:
        """Eq. 3.13: R_tractor_from_trailer of the pair's relative camera rotation."""
        return np.asarray(self.R_tractor_from_camA @ R_camA_from_camB @ self.R_trailer_from_camB.T)

    def camera_rotation_of(self, R_tractor_from_trailer: Matrix3) -> Matrix3:
        """The inverse of articulation_of: R_camA_from_camB."""
        return np.asarray(self.R_tractor_from_camA.T @ R_tractor_from_trailer @ self.R_trailer_from_camB)

    @classmethod
    def build(
        cls,
        vehicle: VehicleConfig,
        pair: VisualPairConfig,
        *,
        image_factor: float,
        topdown_m_per_px: float,
        topdown_half_length_m: float,
        topdown_lateral_m: tuple[float, float],
    ) -> PairGeometry:
        """Tables for images resized by image_factor (0.5: decoded at half size): the grid on the pair's
        side, both cameras' warps and masks."""
        cam_a, cam_b = vehicle.camera(pair.tractor_camera), vehicle.camera(pair.trailer_camera)
        side = 1.0 if cam_a.position_m[1] + cam_b.position_m[1] > 0.0 else -1.0
        near_m, far_m = topdown_lateral_m
        y_lo, y_hi = (near_m, far_m) if side > 0 else (-far_m, -near_m)
        width = math.ceil((y_hi - y_lo) / topdown_m_per_px)
        height = math.ceil(2.0 * topdown_half_length_m / topdown_m_per_px)
        grid = TopDownGrid(topdown_half_length_m, y_hi, topdown_m_per_px, width, height)
        sides = [
            _camera_side(cam, _hitch_in_body(vehicle, cam.body), grid, image_factor, side)
            for cam in (cam_a, cam_b)
        ]
        hitch = (
            np.array(vehicle.hitch.position_in_tractor_m, dtype=np.float64),
            np.array(vehicle.hitch.trailer_origin_in_hitch_m, dtype=np.float64),
        )
        return cls(pair, sides[0], sides[1], grid, hitch, image_factor)


def _camera_side(
    config: CameraConfig, hitch_in_body_m: FloatArray, grid: TopDownGrid, image_factor: float, side: float
) -> _CameraSide:
    full = make_camera(
        config.model, config.K_matrix, config.D_vector, config.width, config.height, config.fov_deg
    )
    model = full if image_factor == 1.0 else full.scaled(image_factor)
    T_body_from_hitch = np.eye(4)
    T_body_from_hitch[:3, 3] = hitch_in_body_m
    T_camera_from_hitch = invert(config.T_body_from_camera) @ T_body_from_hitch
    # Top-down warp: every grid cell on the plane z = 0 of the body, into the camera.
    xy = grid.cell_centres().reshape(-1, 2)
    points_in_hitch = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)
    points_in_camera = transform_points(T_camera_from_hitch, points_in_hitch)
    pixels, valid = model.project(points_in_camera, inside_image_only=True)
    map_xy = np.where(valid[:, None], pixels, -1.0).astype(np.float32).reshape(grid.height, grid.width, 2)
    kernel = np.ones((2 * TOPDOWN_EDGE_CELLS + 1, 2 * TOPDOWN_EDGE_CELLS + 1), np.uint8)
    valid_cells = valid.reshape(grid.height, grid.width).astype(np.uint8) * 255
    topdown_mask = np.asarray(cv2.erode(valid_cells, kernel), dtype=np.uint8)
    image_mask = _image_mask(config, model, T_camera_from_hitch, grid, side)
    return _CameraSide(
        config,
        model,
        T_camera_from_hitch,
        image_mask,
        np.ascontiguousarray(map_xy[..., 0]),
        np.ascontiguousarray(map_xy[..., 1]),
        topdown_mask,
    )


def _image_mask(
    config: CameraConfig,
    model: CameraModel,
    T_camera_from_hitch: NDArray[np.float64],
    grid: TopDownGrid,
    side: float,
) -> NDArray[np.uint8]:
    """Pixels that look towards the shared ground: within the azimuths of the grid's far corners as
    seen from the camera, no higher than MAX_ELEVATION_DEG above the horizon (objects and scenery
    beyond the shared ground carry the rotation where the ground is sampled coarsely)."""
    cols, rows = np.meshgrid(
        np.arange(model.width, dtype=np.float64), np.arange(model.height, dtype=np.float64)
    )
    rays, valid = model.unproject(np.stack([cols, rows], axis=-1).reshape(-1, 2))
    R_hitch_from_camera = T_camera_from_hitch[:3, :3].T
    rays_in_hitch = rays @ R_hitch_from_camera.T
    camera_in_hitch = -R_hitch_from_camera @ T_camera_from_hitch[:3, 3]
    x_lo = grid.x_max_m - grid.height * grid.m_per_px
    y_lo = grid.y_max_m - grid.width * grid.m_per_px
    corners = np.array(
        [[grid.x_max_m, y_lo], [grid.x_max_m, grid.y_max_m], [x_lo, y_lo], [x_lo, grid.y_max_m]]
    )
    corner_azimuths = np.arctan2(corners[:, 1] - camera_in_hitch[1], corners[:, 0] - camera_in_hitch[0])
    # The camera faces sideways: measure azimuths from its own side's normal so that none wraps.
    facing = math.copysign(math.pi / 2.0, side)
    relative = np.angle(np.exp(1j * (corner_azimuths - facing)))
    azimuth = np.angle(np.exp(1j * (np.arctan2(rays_in_hitch[:, 1], rays_in_hitch[:, 0]) - facing)))
    elevation = np.arcsin(np.clip(rays_in_hitch[:, 2], -1.0, 1.0))
    inside = (
        valid
        & (azimuth >= relative.min())
        & (azimuth <= relative.max())
        & (elevation <= math.radians(MAX_ELEVATION_DEG))
    )
    return inside.reshape(model.height, model.width).astype(np.uint8) * 255


# ---- the methods --------------------------------------------------------------------------------


def _declined(name: str, method: Method, matches: int, inliers: int, reason: str) -> PairResult:
    return PairResult(name, method, matches, inliers, reason=reason)


def _exit_reason(matches: int, inliers: int, thresholds: PairThresholds) -> str:
    if matches < thresholds.min_matches:
        return f"{matches} matches < min_matches {thresholds.min_matches}"
    if inliers < thresholds.min_inliers:
        return f"{inliers} inliers < min_inliers {thresholds.min_inliers}"
    if inliers < thresholds.min_inlier_ratio * matches:
        return f"inlier ratio {inliers / matches:.2f} < min_inlier_ratio {thresholds.min_inlier_ratio}"
    return ""


def topdown_images(
    geometry: PairGeometry, gray_a: NDArray[np.uint8], gray_b: NDArray[np.uint8]
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Both cameras' grey images warped onto their bodies' planes (grid layout)."""
    out = []
    for side, gray in ((geometry.tractor, gray_a), (geometry.trailer, gray_b)):
        warped = cv2.remap(
            gray, side.topdown_map_x, side.topdown_map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        out.append(np.asarray(warped, dtype=np.uint8))
    return out[0], out[1]


def _rigid_2d(points_b: FloatArray, points_a: FloatArray) -> tuple[Matrix3, FloatArray]:
    """Least-squares rotation (2, 2) and translation (2,) with points_a = R points_b + t (Kabsch)."""
    ca, cb = points_a.mean(axis=0), points_b.mean(axis=0)
    H = (points_b - cb).T @ (points_a - ca)
    U, _, Vt = np.linalg.svd(H)
    d = float(np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0)
    R = Vt.T @ np.diag([1.0, d]) @ U.T
    return R, ca - R @ cb


def _rotation_errors_sq(
    xy_a: NDArray[np.floating[Any]], xy_b: NDArray[np.floating[Any]], yaws_rad: FloatArray
) -> NDArray[np.floating[Any]]:
    """(K, ...) squared distances (m^2) between points in A and points in B rotated about the hitch
    by each yaw; xy_a and xy_b (..., 2)."""
    shape = (-1,) + (1,) * (xy_a.ndim - 1)
    c = np.cos(yaws_rad).reshape(shape).astype(xy_a.dtype)
    s = np.sin(yaws_rad).reshape(shape).astype(xy_a.dtype)
    ax, ay, bx, by = xy_a[..., 0], xy_a[..., 1], xy_b[..., 0], xy_b[..., 1]
    dx = ax - (c * bx - s * by)
    dy = ay - (s * bx + c * by)
    return np.asarray(dx * dx + dy * dy)


def _candidates(a: Features, b: Features, norm: int, k: int) -> NDArray[np.int64]:
    """(len(a), k) indices into b: each feature's k nearest descriptors (no ratio test; a feature
    with fewer repeats its nearest)."""
    k = min(k, len(b))
    out = np.zeros((len(a), k), np.int64)
    for ms in cv2.BFMatcher(norm).knnMatch(a.descriptors, b.descriptors, k=k):
        if ms:
            out[ms[0].queryIdx] = [m.trainIdx for m in ms] + [ms[0].trainIdx] * (k - len(ms))
    return out


def _search_yaw(cost_of: Callable[[FloatArray], FloatArray]) -> tuple[float, float]:
    """The yaw (rad) of least cost on the search grid refined within a step, and the least cost of
    the yaws at least DISTINCT_PEAK_DEG away (the runner-up: how distinct the answer is)."""
    step = math.radians(TOPDOWN_STEP_DEG)
    yaws = np.arange(-math.radians(EPIPOLAR_SEARCH_DEG), math.radians(EPIPOLAR_SEARCH_DEG) + step / 2, step)
    costs = cost_of(yaws)
    coarse = float(yaws[int(np.argmin(costs))])
    far = np.abs(yaws - coarse) >= math.radians(DISTINCT_PEAK_DEG)
    runner_up = float(costs[far].min()) if np.any(far) else math.inf
    fine = np.linspace(coarse - step, coarse + step, EPIPOLAR_REFINE_SAMPLES)
    return float(fine[int(np.argmin(cost_of(fine)))]), runner_up


def _guided_matches(
    xy_a: FloatArray,
    xy_b: FloatArray,
    a: Features,
    b: Features,
    yaw_rad: float,
    radius_m: float,
    ratio: float,
    norm: int,
    candidates: NDArray[np.int64],
) -> NDArray[np.int64]:
    """(M, 2) matches near their predicted place: each feature of a against the features of b within
    radius_m of where the yaw puts it, the best descriptor there. It must pass Lowe's ratio among
    those neighbours, or be one of the feature's nearest descriptors overall (`candidates`, (Na, k)):
    a lone neighbour is no evidence by its place alone."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    predicted_b = xy_a @ np.array([[c, -s], [s, c]])  # R(yaw)^T applied to each row
    # |p - q|^2 = |p|^2 + |q|^2 - 2 p.q: one matrix product instead of an (Na, Nb, 2) difference.
    distance_sq = (
        (predicted_b**2).sum(axis=1)[:, None] + (xy_b**2).sum(axis=1)[None, :] - 2.0 * predicted_b @ xy_b.T
    )
    rows, cols = np.nonzero(distance_sq <= radius_m**2)
    if len(rows) == 0:
        return np.zeros((0, 2), np.int64)
    d = descriptor_distances(a.descriptors[rows], b.descriptors[cols], norm)
    order = np.lexsort((d, rows))
    rows, cols, d = rows[order], cols[order], d[order]
    first = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    has_second = np.r_[first[1:], len(rows)] - first > 1
    second = np.where(has_second, d[np.minimum(first + 1, len(d) - 1)], np.inf)
    best_rows, best_cols = rows[first], cols[first]
    among_nearest = np.any(candidates[best_rows] == best_cols[:, None], axis=1)
    keep = (has_second & (d[first] < ratio * second)) | among_nearest
    return np.stack([best_rows[keep], best_cols[keep]], axis=1).astype(np.int64)


def estimate_topdown(
    geometry: PairGeometry, features_a: Features, features_b: Features, thresholds: PairThresholds, norm: int
) -> PairResult:
    """The articulation yaw as the rotation about the hitch between the two top-down views.

    Both grids are hitch-centred, so on one plane the views differ by a rotation about their origin
    alone: a yaw search over each feature's nearest descriptors (repetitive marks defeat a ratio test
    before geometry), then matching guided by that yaw, then the least-squares rotation of the inliers.
    """
    name = geometry.name
    if len(features_a) < thresholds.min_matches or len(features_b) < thresholds.min_matches:
        n = min(len(features_a), len(features_b))
        return _declined(name, "topdown", 0, 0, f"{n} features < min_matches {thresholds.min_matches}")
    grid = geometry.grid
    all_a, all_b = grid.xy_of_pixels(features_a.points_px), grid.xy_of_pixels(features_b.points_px)
    candidates = _candidates(features_a, features_b, norm, CANDIDATES_PER_FEATURE)
    threshold_m = thresholds.topdown_ransac_threshold_m
    # The search needs a few hundred features, not all: an even subset, in float32.
    subset = np.linspace(0, len(features_a) - 1, min(len(features_a), SEARCH_FEATURES)).astype(np.int64)
    cand_a = all_a[subset, None, :].astype(np.float32)
    cand_b = all_b[candidates[subset]].astype(np.float32)

    def cost_of(yaws: FloatArray) -> FloatArray:
        # Each feature of A counts once, with its best candidate (MSAC: capped squared error).
        best_sq = _rotation_errors_sq(cand_a, cand_b, yaws).min(axis=-1)
        return np.asarray(np.minimum(best_sq, threshold_m**2).sum(axis=-1))

    yaw, runner_up = _search_yaw(cost_of)
    pairs = _guided_matches(
        all_a,
        all_b,
        features_a,
        features_b,
        yaw,
        GUIDED_RADIUS_THRESHOLDS * threshold_m,
        thresholds.ratio_test,
        norm,
        candidates,
    )
    n = len(pairs)
    xy_a, xy_b = all_a[pairs[:, 0]], all_b[pairs[:, 1]]
    inliers = _rotation_errors_sq(xy_a, xy_b, np.array([yaw]))[0] < threshold_m**2
    count = int(inliers.sum())
    reason = _exit_reason(n, count, thresholds)
    best_cost = float(cost_of(np.array([yaw]))[0])
    if not reason and runner_up - best_cost < MIN_PEAK_MARGIN_INLIERS * threshold_m**2:
        reason = "ambiguous: another yaw explains the views about as well"
    if reason:
        return _declined(name, "topdown", n, count, reason)
    # Least-squares rotation about the origin: yaw = atan2(sum b x a, sum b . a).
    a_in, b_in = xy_a[inliers], xy_b[inliers]
    yaw = math.atan2(
        float(np.sum(b_in[:, 0] * a_in[:, 1] - b_in[:, 1] * a_in[:, 0])), float(np.sum(b_in * a_in))
    )
    residuals_sq = _rotation_errors_sq(a_in, b_in, np.array([yaw]))[0]
    # Var(yaw) of a rotation about the origin: sigma_point^2 / sum of squared lever arms (the 2-D
    # residual has two components, hence the 1/2).
    sigma_point_m = max(float(np.sqrt(np.mean(residuals_sq) / 2.0)), MIN_RESIDUAL_SHARE * threshold_m)
    lever_m2 = float(np.sum(b_in**2))
    sigma_yaw_deg = math.degrees(sigma_point_m / math.sqrt(max(lever_m2, 1e-12)))
    return PairResult(
        name,
        "topdown",
        n,
        count,
        rot_z(yaw),
        sigma_yaw_deg=sigma_yaw_deg,
        sigma_roll_pitch_deg=UNOBSERVED_SIGMA_DEG,
    )


def _normalized(geometry_side: _CameraSide, points_px: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Undistorted normalized coordinates (N, 2) of pixels, valid within MAX_BEARING_ANGLE_DEG."""
    rays, valid = geometry_side.model.unproject(points_px)
    valid &= rays[:, 2] > math.cos(math.radians(MAX_BEARING_ANGLE_DEG))
    with np.errstate(invalid="ignore", divide="ignore"):
        xy = rays[:, :2] / rays[:, 2:3]
    return xy, valid


def _bearing_sigma_deg(rms_rad: float, count: int, rays_xy: FloatArray) -> float:
    """Yaw sigma of a rotation fitted to `count` bearings with residual rms_rad: rms / (sqrt(n) spread)."""
    spread_rad = float(np.sqrt(np.mean(np.sum((rays_xy - rays_xy.mean(axis=0)) ** 2, axis=1))))
    return math.degrees(rms_rad / (math.sqrt(count) * max(spread_rad, 1e-6)))


def estimate_essential(
    geometry: PairGeometry, features_a: Features, features_b: Features, thresholds: PairThresholds, norm: int
) -> PairResult:
    """RANSAC on the essential matrix of undistorted bearings, recoverPose, chained by eq. 3.13."""
    name = geometry.name
    pairs = match(features_a, features_b, norm, thresholds.ratio_test, thresholds.cross_check)
    xy_a, ok_a = _normalized(geometry.tractor, features_a.points_px[pairs[:, 0]])
    xy_b, ok_b = _normalized(geometry.trailer, features_b.points_px[pairs[:, 1]])
    ok = ok_a & ok_b
    xy_a, xy_b = xy_a[ok], xy_b[ok]
    n = len(xy_a)
    if n < max(thresholds.min_matches, 5):
        return _declined(name, "essential", n, 0, _exit_reason(n, 0, thresholds) or "too few bearings")
    focal_px = float(geometry.tractor.model.K[0, 0])
    threshold = thresholds.ransac_threshold_px / focal_px
    E, mask = cv2.findEssentialMat(
        xy_a,
        xy_b,
        np.eye(3),
        method=cv2.RANSAC,
        prob=RANSAC_CONFIDENCE,
        threshold=threshold,
        maxIters=RANSAC_MAX_ITERATIONS,
    )
    if E is None or E.shape != (3, 3):
        return _declined(name, "essential", n, 0, "no essential matrix found")
    count, R_b_from_a, _, pose_mask = cv2.recoverPose(E, xy_a, xy_b, np.eye(3), mask=mask.copy())
    inliers = pose_mask.ravel() > 0
    reason = _exit_reason(n, int(count), thresholds)
    if reason:
        return _declined(name, "essential", n, int(count), reason)
    R_camA_from_camB = np.asarray(R_b_from_a, dtype=np.float64).T
    rms = _sampson_rms(np.asarray(E, dtype=np.float64), xy_a[inliers], xy_b[inliers])
    sigma = _bearing_sigma_deg(max(rms, MIN_RESIDUAL_SHARE * threshold), int(count), xy_a[inliers])
    return PairResult(
        name,
        "essential",
        n,
        int(count),
        geometry.articulation_of(R_camA_from_camB),
        sigma_yaw_deg=sigma,
        sigma_roll_pitch_deg=sigma,
    )


def _sampson_rms(E: Matrix3, xy_a: FloatArray, xy_b: FloatArray) -> float:
    """RMS Sampson distance (normalized units ~ radians) of correspondences to the epipolar geometry."""
    a = np.concatenate([xy_a, np.ones((len(xy_a), 1))], axis=1)
    b = np.concatenate([xy_b, np.ones((len(xy_b), 1))], axis=1)
    Ea, Etb = a @ E.T, b @ E
    num = np.sum(b * Ea, axis=1) ** 2
    den = Ea[:, 0] ** 2 + Ea[:, 1] ** 2 + Etb[:, 0] ** 2 + Etb[:, 1] ** 2
    return float(np.sqrt(np.mean(num / np.maximum(den, 1e-18))))


def estimate_homography(
    geometry: PairGeometry, features_a: Features, features_b: Features, thresholds: PairThresholds, norm: int
) -> PairResult:
    """RANSAC on the ground-plane homography, decomposed; the solution whose normal is the plane's."""
    name = geometry.name
    pairs = match(features_a, features_b, norm, thresholds.ratio_test, thresholds.cross_check)
    xy_a, ok_a = _normalized(geometry.tractor, features_a.points_px[pairs[:, 0]])
    xy_b, ok_b = _normalized(geometry.trailer, features_b.points_px[pairs[:, 1]])
    R_a_from_hitch = geometry.tractor.T_camera_from_hitch[:3, :3]
    # Only bearings below the horizon can be on the ground.
    down_a = np.concatenate([np.nan_to_num(xy_a), np.ones((len(xy_a), 1))], axis=1) @ R_a_from_hitch
    ok = ok_a & ok_b & (down_a[:, 2] < 0.0)
    xy_a, xy_b = xy_a[ok], xy_b[ok]
    n = len(xy_a)
    if n < max(thresholds.min_matches, 4):
        return _declined(
            name, "homography", n, 0, _exit_reason(n, 0, thresholds) or "too few ground bearings"
        )
    focal_px = float(geometry.tractor.model.K[0, 0])
    threshold = thresholds.ransac_threshold_px / focal_px
    H, mask = cv2.findHomography(
        xy_a, xy_b, cv2.RANSAC, threshold, maxIters=RANSAC_MAX_ITERATIONS, confidence=RANSAC_CONFIDENCE
    )
    if H is None:
        return _declined(name, "homography", n, 0, "no homography found")
    inliers = mask.ravel() > 0
    count = int(inliers.sum())
    reason = _exit_reason(n, count, thresholds)
    if reason:
        return _declined(name, "homography", n, count, reason)
    _, rotations, _, normals = cv2.decomposeHomographyMat(H, np.eye(3))
    # The ground's normal in camera A, pointing from the camera to the plane (OpenCV: n.X = d > 0).
    expected = R_a_from_hitch @ -UP
    best = int(np.argmax([float(np.ravel(nrm) @ expected) for nrm in normals]))
    R_camA_from_camB = np.asarray(rotations[best], dtype=np.float64).T
    projected = cv2.perspectiveTransform(xy_a[inliers].reshape(-1, 1, 2), H).reshape(-1, 2)
    rms = float(np.sqrt(np.mean(np.sum((projected - xy_b[inliers]) ** 2, axis=1) / 2.0)))
    sigma = _bearing_sigma_deg(max(rms, MIN_RESIDUAL_SHARE * threshold), count, xy_a[inliers])
    return PairResult(
        name,
        "homography",
        n,
        count,
        geometry.articulation_of(R_camA_from_camB),
        sigma_yaw_deg=sigma,
        sigma_roll_pitch_deg=sigma,
    )


def estimate_pair(
    method: Method,
    geometry: PairGeometry,
    features_a: Features,
    features_b: Features,
    thresholds: PairThresholds,
    norm: int,
) -> PairResult:
    if method == "epipolar":
        return estimate_epipolar(geometry, features_a, features_b, thresholds, norm, geometry.hitch)
    if method == "topdown":
        return estimate_topdown(geometry, features_a, features_b, thresholds, norm)
    if method == "essential":
        return estimate_essential(geometry, features_a, features_b, thresholds, norm)
    return estimate_homography(geometry, features_a, features_b, thresholds, norm)


def pair_features(
    method: Method,
    geometry: PairGeometry,
    detector: cv2.Feature2D,
    gray_a: NDArray[np.uint8],
    gray_b: NDArray[np.uint8],
) -> tuple[Features, Features]:
    """Features of both cameras where the method looks: the top-down images, or the images' masks."""
    if method == "topdown":
        top_a, top_b = topdown_images(geometry, gray_a, gray_b)
        return detect(detector, top_a, geometry.tractor.topdown_mask), detect(
            detector, top_b, geometry.trailer.topdown_mask
        )
    return detect(detector, gray_a, geometry.tractor.image_mask), detect(
        detector, gray_b, geometry.trailer.image_mask
    )


__all__ += ["PairThresholds", "norm_of", "pair_features", "topdown_images"]


# ---- the hitch-constrained epipolar method ----------------------------------------------------

# The yaw search: +-EPIPOLAR_SEARCH_DEG in steps of EPIPOLAR_STEP_DEG, then refined within a step.
EPIPOLAR_SEARCH_DEG = 60.0
EPIPOLAR_STEP_DEG = 0.25
EPIPOLAR_REFINE_SAMPLES = 21
# Below this parallax (the angle between the two bearings of a match) a point is at infinity for
# the cheirality test: its triangulated depths carry no sign.
PARALLAX_AT_INFINITY_DEG = 0.5
# Finite-difference step of the error's derivative in yaw (for the yaw's sigma).
YAW_DERIVATIVE_STEP_RAD = 1e-4


def _T_camA_from_camB(
    geometry: PairGeometry, vehicle_hitch: tuple[FloatArray, FloatArray], yaw_rad: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rotations (K, 3, 3) and translations (K, 3) of camera B in camera A for articulation yaws (K,)."""
    hitch_in_tractor, trailer_in_hitch = vehicle_hitch
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    R = np.zeros((len(yaw_rad), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    T_a = geometry.tractor.config.T_body_from_camera
    T_b = geometry.trailer.config.T_body_from_camera
    R_a_T = T_a[:3, :3].T
    # camera B in the tractor: R (o + p_B) + h; rotation R_tractor_from_trailer R_trailer_from_B.
    position_b = np.einsum("kij,j->ki", R, trailer_in_hitch + T_b[:3, 3]) + hitch_in_tractor
    R_a_from_b = np.einsum("ij,kjl,lm->kim", R_a_T, R, T_b[:3, :3])
    t_a_from_b = (position_b - T_a[:3, 3]) @ R_a_T.T
    return R_a_from_b, t_a_from_b


def _epipolar_errors(
    rays_a: FloatArray, rays_b: FloatArray, R_a_from_b: NDArray[np.float64], t_a_from_b: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Signed angular distances (K, N) of bearings in A to the epipolar planes of their matches in B,
    and (K, N) whether the match triangulates in front of both cameras (or lies at infinity)."""
    g = np.einsum("kij,nj->kni", R_a_from_b, rays_b)
    t = t_a_from_b[:, None, :]
    normal = np.cross(np.broadcast_to(t, g.shape), g)
    norm = np.maximum(np.linalg.norm(normal, axis=-1), 1e-12)
    error = np.einsum("ni,kni->kn", rays_a, normal) / norm
    b = np.einsum("ni,kni->kn", rays_a, g)
    d = np.einsum("ni,ki->kn", rays_a, t_a_from_b)
    e = np.einsum("kni,ki->kn", g, t_a_from_b)
    denominator = np.maximum(1.0 - b * b, 1e-12)
    depth_a = (d - b * e) / denominator
    depth_b = (b * d - e) / denominator
    at_infinity = b > math.cos(math.radians(PARALLAX_AT_INFINITY_DEG))
    return error, at_infinity | ((depth_a > 0.0) & (depth_b > 0.0))


def _msac_cost(
    errors: NDArray[np.float64], in_front: NDArray[np.bool_], threshold: float
) -> NDArray[np.float64]:
    capped = np.where(in_front, np.minimum(errors * errors, threshold * threshold), threshold * threshold)
    return np.sum(capped, axis=-1)


def estimate_epipolar(
    geometry: PairGeometry,
    features_a: Features,
    features_b: Features,
    thresholds: PairThresholds,
    norm: int,
    hitch: tuple[FloatArray, FloatArray],
) -> PairResult:
    """The articulation yaw whose hitch-determined epipolar geometry the matched bearings fit best."""
    name = geometry.name
    pairs = match(features_a, features_b, norm, thresholds.ratio_test, thresholds.cross_check)
    rays_a, ok_a = geometry.tractor.model.unproject(features_a.points_px[pairs[:, 0]])
    rays_b, ok_b = geometry.trailer.model.unproject(features_b.points_px[pairs[:, 1]])
    ok = ok_a & ok_b
    rays_a, rays_b = rays_a[ok], rays_b[ok]
    n = len(rays_a)
    if n < thresholds.min_matches:
        return _declined(name, "epipolar", n, 0, _exit_reason(n, 0, thresholds))
    threshold = thresholds.ransac_threshold_px / float(geometry.tractor.model.K[0, 0])
    step = math.radians(EPIPOLAR_STEP_DEG)
    yaws = np.arange(-math.radians(EPIPOLAR_SEARCH_DEG), math.radians(EPIPOLAR_SEARCH_DEG) + step / 2, step)
    errors, in_front = _epipolar_errors(rays_a, rays_b, *_T_camA_from_camB(geometry, hitch, yaws))
    coarse = float(yaws[int(np.argmin(_msac_cost(errors, in_front, threshold)))])
    fine = np.linspace(coarse - step, coarse + step, EPIPOLAR_REFINE_SAMPLES)
    errors, in_front = _epipolar_errors(rays_a, rays_b, *_T_camA_from_camB(geometry, hitch, fine))
    best = int(np.argmin(_msac_cost(errors, in_front, threshold)))
    inliers = in_front[best] & (np.abs(errors[best]) < threshold)
    count = int(inliers.sum())
    reason = _exit_reason(n, count, thresholds)
    if reason:
        return _declined(name, "epipolar", n, count, reason)
    # Least squares on the inliers: one Gauss-Newton step from the grid's best, then its sigma.
    yaw = float(fine[best])
    probe = np.array([yaw - YAW_DERIVATIVE_STEP_RAD, yaw, yaw + YAW_DERIVATIVE_STEP_RAD])
    e, _ = _epipolar_errors(rays_a[inliers], rays_b[inliers], *_T_camA_from_camB(geometry, hitch, probe))
    J = (e[2] - e[0]) / (2.0 * YAW_DERIVATIVE_STEP_RAD)
    information = float(J @ J)
    if information > 0.0:
        yaw -= float(J @ e[1]) / information
    e, _ = _epipolar_errors(
        rays_a[inliers], rays_b[inliers], *_T_camA_from_camB(geometry, hitch, np.array([yaw]))
    )
    rms = max(float(np.sqrt(np.mean(e[0] ** 2))), MIN_RESIDUAL_SHARE * threshold)
    sigma_yaw_deg = math.degrees(rms / math.sqrt(max(information, 1e-18)))
    return PairResult(
        name,
        "epipolar",
        n,
        count,
        rot_z(yaw),
        sigma_yaw_deg=sigma_yaw_deg,
        sigma_roll_pitch_deg=UNOBSERVED_SIGMA_DEG,
    )
