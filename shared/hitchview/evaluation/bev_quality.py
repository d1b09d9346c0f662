"""The BEV against the simulator's ground truth: image metrics and the position error of ground marks.

What `hitchview bench quality` (`hitchview.benchmarks.quality`) scores with, and `find_marks` what
`hitchview up`'s monitor does on the live BEV. Against the
ground-truth BEV, on the pixels that are ground (mask) and that the renderer covers:
- mae: mean absolute error of the grey levels (0-255); psnr (dB) from their mean squared error;
- ssim: mean SSIM (Gaussian window, sigma 1.5 px) over those pixels;
- coverage: the fraction of ground pixels the renderer covers;
- marks: the candidate marks, the same in every mode. A mark is a painted square's corner (its
  true position X known to the world, on the terrain), within MARK_MAX_CAMERA_DISTANCE_M (level) of
  a camera, whose TEMPLATE_HALF_PX patch in the ground truth is ground, summed over the moments;
- position_err_cm: the median, over ALL candidates, of |found - true| (cm, in the BEV plane), a
  candidate the mode does not show counting as a failure (an infinite error: the operator does not
  see that ground, or not where it is); null where more than half are unfound;
- position_err_cm_found: the same median over the candidates found in that mode only.
  The search is predicted with this module's own geometry (not the renderer's code):
  for each camera that sees X (in front, inside its image, neither terrain nor an object in the
  way), the ray from the camera centre through X meets that camera's plane in this mode (flat: the
  tractor's; tilted: its own body's; auto: as `planes_for_mode` decides) at a landing point L; the
  camera is kept where the rendered BEV's region at L is its own (or a blend zone it shares). The
  ground truth around X, warped by the local affine distortion of that mapping (its Jacobian along
  the terrain at X, so that a mark stretched onto a wrong plane still matches), is searched within
  +-PREDICTED_SEARCH_HALF_M of L (normalised correlation, sub-pixel); several kept cameras (ghosts
  in a blend zone, or copies a wrong plane duplicates): the best-correlating match. The error is
  that match's position minus X, never L - X: the prediction only seeds and shapes the search, so
  a renderer that puts the mark elsewhere shows it in the error, or loses the mark;
- marks_found: the fraction of candidates found in that mode. A candidate is unfound where no
  camera shows it in that mode (none sees it, its ray misses the plane, e.g. a plane above the
  camera, or every landing lies in another camera's region),
  its search window leaves the grid, the best correlation is below PREDICTED_MIN_SCORE, or the best
  match lies on the window's edge (the mark may be beyond it);
- position_err_cm_common: the same median, over the candidates found in ALL three modes (the same
  marks in each; blind to what a mode loses); marks_common: the fraction of candidates found in all
  three modes.

`score` / `mark_errors_cm` without predictions (callers that have no poses to predict from) search
blind instead: coarse to fine over +-BLIND_SEARCH_HALF_M around X (see the constants).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TypeVar, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.bev.poses import GroundPlane, PlaneMode
from hitchview.bev.renderer import BAND_LABEL, BevFrame, BevRenderer
from hitchview.bev.seams import Seam
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.poses import BodyPoses
from hitchview.core.vocabulary import BodyName
from hitchview.geometry.camera import CameraModel, make_camera
from hitchview.sim.motion import VehiclePose
from hitchview.sim.raycast import intersect_object
from hitchview.sim.worlds import World

FloatArray = NDArray[np.float64]
_ScalarT = TypeVar("_ScalarT", bound=np.generic)

# Predicted search: the window around the predicted landing point (m). The marks repeat every 1.5 m
# and a corner's patch differs from its square's other corners (0.35 m away), so within this window
# the corner matches itself only; a renderer off by more than this loses the mark (unfound).
PREDICTED_SEARCH_HALF_M = 0.3
# The Jacobian of true ground -> rendered BEV: central differences over this step along the terrain
# (m): large against the BEV pixel, small against the terrain's curvature.
JACOBIAN_STEP_M = 0.1
# A warped template needs this fraction of ground (not object, not a body's footprint) pixels.
TEMPLATE_MIN_GROUND = 0.8
# Visibility of a mark from a camera: the segment from the camera towards the mark is sampled this
# many times, up to this far short of the mark, and is blocked where the terrain rises above it by
# more than the tolerance (the ray caster's own terrain is a 5 cm raster: millimetres apart).
OCCLUSION_SAMPLES = 48
OCCLUSION_STOP_SHORT_M = 0.2
OCCLUSION_TOLERANCE_M = 0.02
# Blind search (no predictions), coarse to fine (px of the BEV grid unless _m). The marks repeat (a
# 1.5 m grid of 0.35 m squares), so a small template around a corner matches its neighbours as well
# as itself: the coarse stage matches a large patch of the ground's own texture with the paint
# masked out, which no other place shares, over a window wide enough for flat mode's errors on a
# hill (metres); the fine stage places the corner itself near the coarse result.
COARSE_STEP_PX = 4  # the coarse stage works on a grid this many BEV pixels per side (10 cm)
COARSE_TEMPLATE_HALF_M = 1.0
BLIND_SEARCH_HALF_M = 3.0
# Painted markings (grey 228-232 in the ground truth; grass and gravel stay below) are left out of
# the coarse template, with a margin for the blur.
PAINT_GREY_MIN = 185.0
PAINT_MARGIN_PX = 6
# A coarse template needs this fraction of usable pixels (ground, not paint).
COARSE_MIN_USABLE = 0.5
# The coarse match must correlate this well and beat every other peak farther than the exclusion
# radius by the margin: otherwise the mark is ambiguous (e.g. repeated or ghosted) and not found.
COARSE_MIN_SCORE = 0.5
AMBIGUITY_EXCLUSION_M = 0.5
AMBIGUITY_MARGIN = 0.1
# The corner's own patch (both searches); the blind fine stage searches two coarse cells around the
# coarse match.
TEMPLATE_HALF_PX = 14
FINE_SEARCH_HALF_PX = 2 * COARSE_STEP_PX
MATCH_MIN_SCORE = 0.6
# The predicted search's template is warped as the rendered BEV shows it: true matches correlate
# at 0.9 or more (all but ~1 % over the bench's worlds), while a straight paint edge or other ground
# in the window reaches 0.8 (a copy shown beyond the window must be unfound, not a small error).
PREDICTED_MIN_SCORE = 0.85
# Both images are blurred this much before matching: the renderer's is as sharp as the cameras see.
MATCH_BLUR_PX = 2.0
# Only marks this close (m, level distance) to a camera are scored: the seed's 150 degree 480 px
# pinholes resolve the ground to ~0.1 m at 2 m but to ~0.4 m at 4 m, too coarse to place a corner.
MARK_MAX_CAMERA_DISTANCE_M = 3.5
SSIM_SIGMA_PX = 1.5
SSIM_C1 = (0.01 * 255) ** 2
SSIM_C2 = (0.03 * 255) ** 2
PEAK = 255.0
# A BEV that went through JPEG: uncovered pixels are black but for the codec's ringing at the
# coverage's edge; brighter than this (any channel) counts as covered (the ground is far brighter).
COVERED_MIN_LEVEL = 8


@dataclass(frozen=True)
class Scores:
    mae: float
    psnr: float
    ssim: float
    coverage: float
    mark_errors_cm: NDArray[np.float64]


@dataclass(frozen=True)
class MarkPrediction:
    """Where one camera's copy of a mark should appear in a mode's BEV, in BEV px (column, row).

    landing_px: (2,) the landing point L; jacobian_px: (2, 2) d landing_px / d true_px along the
    terrain (column j: per pixel of true column (j = 0) or row (j = 1)); camera_index: which camera.
    """

    camera_index: int
    landing_px: FloatArray
    jacobian_px: FloatArray


@dataclass(frozen=True)
class ViewCamera:
    """A camera as the bench sees it: where it is (T_bev_from_camera, 4x4), its body, its lens."""

    T_bev_from_camera: FloatArray
    body: BodyName
    model: CameraModel


def _grey(image: NDArray[np.uint8]) -> NDArray[np.float32]:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)


def ssim_map(a: NDArray[np.float32], b: NDArray[np.float32]) -> NDArray[np.float32]:
    """Per-pixel SSIM of two grey images (Gaussian window)."""

    def blur(x: NDArray[np.float32]) -> NDArray[np.float32]:
        # cast: OpenCV's stubs return MatLike (no dtype); the blur keeps float32
        return cast(NDArray[np.float32], cv2.GaussianBlur(x, (0, 0), SSIM_SIGMA_PX))

    mu_a, mu_b = blur(a), blur(b)
    var_a = blur(a * a) - mu_a * mu_a
    var_b = blur(b * b) - mu_b * mu_b
    cov = blur(a * b) - mu_a * mu_b
    # cast: numpy's stubs promote float32 with Python scalars to float64; at run time (NEP 50) the
    # scalars are weak and the map stays float32
    return cast(
        NDArray[np.float32],
        ((2 * mu_a * mu_b + SSIM_C1) * (2 * cov + SSIM_C2))
        / ((mu_a * mu_a + mu_b * mu_b + SSIM_C1) * (var_a + var_b + SSIM_C2)),
    )


# --- the marks and where each mode must show them ------------------------------------------------


def terrain_height_in_bev(world: World, pose: VehiclePose) -> Callable[[FloatArray, FloatArray], FloatArray]:
    """z_bev of the terrain below bev (x, y): the bev frame is the world's, turned and shifted."""
    T_world_from_bev = pose.T_world_from_bev

    def height(x_m: FloatArray, y_m: FloatArray) -> FloatArray:
        x_world = T_world_from_bev[0, 0] * x_m + T_world_from_bev[0, 1] * y_m + T_world_from_bev[0, 3]
        y_world = T_world_from_bev[1, 0] * x_m + T_world_from_bev[1, 1] * y_m + T_world_from_bev[1, 3]
        return np.asarray(world.height_m(x_world, y_world), np.float64) - float(T_world_from_bev[2, 3])

    return height


def mark_points_in_bev(world: World, vehicle: VehicleConfig, pose: VehiclePose) -> FloatArray:
    """(M, 3) bev positions, on the terrain, of the world's marks near a camera, vehicle at `pose`."""
    T_bev_from_world = np.linalg.inv(pose.T_world_from_bev)
    bev_xy = world.marks_xy @ T_bev_from_world[:2, :2].T + T_bev_from_world[:2, 3]
    cameras_xy = np.array(
        [(pose.T_bev_from(cam.body) @ cam.T_body_from_camera)[:2, 3] for cam in vehicle.cameras]
    )
    distance = np.linalg.norm(bev_xy[:, None, :] - cameras_xy[None, :, :], axis=-1).min(axis=1)
    bev_xy = bev_xy[distance <= MARK_MAX_CAMERA_DISTANCE_M]
    z = terrain_height_in_bev(world, pose)(bev_xy[:, 0], bev_xy[:, 1])
    return np.column_stack([bev_xy, z])


def bev_px(T_pix_from_bev: FloatArray, xy_m: FloatArray) -> FloatArray:
    """(..., 2) BEV (column, row) of bev (..., 2) x, y (m); T_pix_from_bev is the grid's 3x3."""
    return xy_m @ T_pix_from_bev[:2, :2].T + T_pix_from_bev[:2, 2]


def mark_pixels(world: World, vehicle: VehicleConfig, pose: VehiclePose) -> FloatArray:
    """(M, 2) BEV (column, row) of the world's marks near a camera, for the vehicle at `pose`."""
    return bev_px(vehicle.bev.T_pix_from_bev, mark_points_in_bev(world, vehicle, pose)[:, :2])


def candidate_marks(truth_mask: NDArray[np.uint8], marks_px: FloatArray) -> NDArray[np.bool_]:
    """(M,) whether each mark is a candidate: its TEMPLATE_HALF_PX patch lies on ground in the grid.

    Depends on the ground truth only: the same marks in every mode.
    """
    t = TEMPLATE_HALF_PX
    h, w = truth_mask.shape
    ground = truth_mask > 0
    keep = np.zeros(len(marks_px), bool)
    for k, (col, row) in enumerate(np.rint(marks_px).astype(int)):
        if t <= row < h - t and t <= col < w - t:
            keep[k] = bool(ground[row - t : row + t + 1, col - t : col + t + 1].all())
    return keep


def view_cameras(vehicle: VehicleConfig, pose: VehiclePose) -> list[ViewCamera]:
    """The vehicle's cameras where they truly are at `pose` (config order)."""
    return [
        ViewCamera(
            pose.T_bev_from(cam.body) @ cam.T_body_from_camera,
            cam.body,
            make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height, cam.fov_deg),
        )
        for cam in vehicle.cameras
    ]


def in_view(camera: ViewCamera, points_in_bev: FloatArray) -> NDArray[np.bool_]:
    """(M,) whether each bev point (M, 3) is in front of the camera and inside its image."""
    T_camera_from_bev = np.linalg.inv(camera.T_bev_from_camera)
    points_in_camera = points_in_bev @ T_camera_from_bev[:3, :3].T + T_camera_from_bev[:3, 3]
    _, valid = camera.model.project(points_in_camera, inside_image_only=True)
    return valid


def unoccluded(
    world: World, pose: VehiclePose, camera: ViewCamera, points_in_bev: FloatArray
) -> NDArray[np.bool_]:
    """(M,) whether neither the terrain nor an object stands between the camera and each point."""
    height = terrain_height_in_bev(world, pose)
    centre_in_bev = camera.T_bev_from_camera[:3, 3]
    offset = points_in_bev - centre_in_bev
    length_m = np.linalg.norm(offset, axis=1)
    # Samples (M, S) along each segment, stopping short of the mark, where ray and ground meet.
    stop = np.clip(1.0 - OCCLUSION_STOP_SHORT_M / np.maximum(length_m, 1e-9), 0.0, 1.0)
    fractions = np.linspace(0.0, 1.0, OCCLUSION_SAMPLES)[None, :] * stop[:, None]
    samples = centre_in_bev + fractions[..., None] * offset[:, None, :]
    ground_z = height(samples[..., 0], samples[..., 1])
    clear: NDArray[np.bool_] = (samples[..., 2] > ground_z - OCCLUSION_TOLERANCE_M).all(axis=1)
    # Objects live in the world frame.
    T_world_from_bev = pose.T_world_from_bev
    centre_in_world = T_world_from_bev[:3, :3] @ centre_in_bev + T_world_from_bev[:3, 3]
    directions_in_world = (offset / length_m[:, None]) @ T_world_from_bev[:3, :3].T
    for obj in world.objects:
        distance_m = intersect_object(obj, centre_in_world, directions_in_world.astype(np.float32))
        clear &= ~(distance_m < length_m - OCCLUSION_STOP_SHORT_M)
    return clear


def land_on_plane(centre_in_bev: FloatArray, points_in_bev: FloatArray, plane: GroundPlane) -> FloatArray:
    """(..., 3) where the rays from the camera centre (3,) through points (..., 3) meet the plane.

    NaN where a ray runs parallel to the plane or meets it behind the camera: that camera's image
    shows the point nowhere on that plane.
    """
    n = plane.normal_in_bev
    direction = points_in_bev - centre_in_bev
    along = direction @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (n @ (plane.origin_in_bev - centre_in_bev)) / along
    t = np.where(np.isfinite(t) & (t > 0.0), t, np.nan)
    return centre_in_bev + t[..., None] * direction


def _band_cameras(seams: Sequence[Seam], xy_m: FloatArray) -> tuple[int, int]:
    """The two cameras of the blend zone nearest bev (x, y): the seam ray nearest the point."""
    best, pair = math.inf, (-1, -1)
    for seam in seams:
        direction = seam.direction_xy / np.linalg.norm(seam.direction_xy)
        rel = xy_m - seam.start_xy
        along = float(rel @ direction)
        distance = float(np.linalg.norm(rel - max(along, 0.0) * direction))
        if distance < best:
            best, pair = distance, (seam.left_index, seam.right_index)
    return pair


def predict_marks(
    points_in_bev: FloatArray,
    cameras: Sequence[ViewCamera],
    sees: NDArray[np.bool_],
    planes: Mapping[BodyName, GroundPlane],
    labels: NDArray[np.uint8],
    seams: Sequence[Seam],
    T_pix_from_bev: FloatArray,
    height_in_bev: Callable[[FloatArray, FloatArray], FloatArray],
) -> list[list[MarkPrediction]]:
    """Per mark, the copies of it a mode's BEV shows: one MarkPrediction per camera that shows it.

    points_in_bev: (M, 3) the marks on the terrain; sees: (N, M) whether camera k sees mark m;
    planes: the mode's plane per body; labels: (H, W) the rendered frame's regions (1 + camera
    index, BAND_LABEL in blend zones, whose two cameras come from `seams`); height_in_bev: the
    terrain's z_bev at bev (x, y), to take the Jacobian's offsets along the terrain.
    """
    # cast: numpy's stubs type inv() as floating[Any]; float64 in, float64 out
    T_bev_from_pix = cast(FloatArray, np.linalg.inv(T_pix_from_bev))
    marks_px = bev_px(T_pix_from_bev, points_in_bev[:, :2])
    # The mark and four neighbours a JACOBIAN_STEP_M away along the BEV pixel axes, on the terrain:
    # (M, 5, 3), order centre, +column, -column, +row, -row.
    step_px = JACOBIAN_STEP_M / float(np.sqrt(abs(np.linalg.det(T_bev_from_pix[:2, :2]))))
    offsets_px = np.array([[0.0, 0.0], [step_px, 0.0], [-step_px, 0.0], [0.0, step_px], [0.0, -step_px]])
    stencil_px = marks_px[:, None, :] + offsets_px[None, :, :]
    stencil_xy = bev_px(T_bev_from_pix, stencil_px)
    stencil = np.concatenate(
        [stencil_xy, height_in_bev(stencil_xy[..., 0], stencil_xy[..., 1])[..., None]], -1
    )
    # The centre keeps the mark's own point: the stencil only serves the differences.
    stencil[:, 0] = points_in_bev
    h, w = labels.shape
    out: list[list[MarkPrediction]] = [[] for _ in range(len(points_in_bev))]
    for k, camera in enumerate(cameras):
        landed = land_on_plane(camera.T_bev_from_camera[:3, 3], stencil, planes[camera.body])
        landed_px = bev_px(T_pix_from_bev, landed[..., :2])
        for m in np.flatnonzero(sees[k] & np.isfinite(landed_px).all(axis=(1, 2))):
            landing = landed_px[m, 0]
            col, row = (int(v) for v in np.rint(landing))
            if not (0 <= col < w and 0 <= row < h):
                continue
            label = int(labels[row, col])
            # Outside the blend zones the region's own camera shows it; inside, either of the two.
            own = label == k + 1
            if not (own or (label == BAND_LABEL and k in _band_cameras(seams, landed[m, 0, :2]))):
                continue
            jacobian = np.column_stack(
                [
                    (landed_px[m, 1] - landed_px[m, 2]) / (2.0 * step_px),
                    (landed_px[m, 3] - landed_px[m, 4]) / (2.0 * step_px),
                ]
            )
            out[m].append(MarkPrediction(k, landing, jacobian))
    return out


# --- finding the marks in a rendered BEV ---------------------------------------------------------


def mark_errors_cm(
    rendered: NDArray[np.uint8],
    valid: NDArray[np.uint8],
    truth: NDArray[np.uint8],
    truth_mask: NDArray[np.uint8],
    marks_px: FloatArray,
    m_per_px: float,
    predictions: Sequence[Sequence[MarkPrediction]] | None = None,
) -> FloatArray:
    """Per candidate mark (`candidate_marks`, in order), |found - true| (cm); inf where unfound.

    marks_px: (M, 2) true BEV (column, row); predictions: per mark (aligned with marks_px) where the
    rendered BEV should show it (module docstring), or None for the blind search (an unfound mark
    there: too little usable ground around it for the coarse template, no peak correlating well
    enough, an ambiguous one, or the best match on the search window's edge).
    """
    matcher = _MarkMatcher(rendered, valid, truth, truth_mask, m_per_px)
    errors: list[float] = []
    for m in np.flatnonzero(candidate_marks(truth_mask, marks_px)):
        if predictions is None:
            error_px = matcher.blind_error_px(*(int(v) for v in np.rint(marks_px[m])))
        else:
            error_px = matcher.predicted_error_px(marks_px[m], predictions[int(m)])
        errors.append(error_px * m_per_px * 100.0)
    return np.array(errors, dtype=np.float64)


class _MarkMatcher:
    """The mark searches on one rendered BEV (see the constants above)."""

    def __init__(
        self,
        rendered: NDArray[np.uint8],
        valid: NDArray[np.uint8],
        truth: NDArray[np.uint8],
        truth_mask: NDArray[np.uint8],
        m_per_px: float,
    ) -> None:
        # Uncovered pixels get noise (seeded: deterministic) rather than a constant, so that they
        # correlate with nothing and add no edges of their own.
        rng = np.random.default_rng(0)
        truth_grey = _grey(truth)
        ground = truth_mask > 0
        level_mean = float(truth_grey[ground].mean()) if ground.any() else 0.0
        level_std = float(truth_grey[ground].std()) if ground.any() else 1.0

        def noise(shape: tuple[int, ...]) -> NDArray[np.float32]:
            return (rng.standard_normal(shape) * level_std + level_mean).astype(np.float32)

        def fill(image: NDArray[np.float32], usable: NDArray[np.bool_]) -> NDArray[np.float32]:
            return np.where(usable, image, noise(image.shape)).astype(np.float32)

        covered = valid > 0
        self.ground = ground
        self.ground_share = ground.astype(np.float32)
        # cast: OpenCV's stubs return MatLike (no dtype); the blurs keep float32
        self.fine_rendered = fill(
            cast(NDArray[np.float32], cv2.GaussianBlur(_grey(rendered), (0, 0), MATCH_BLUR_PX)), covered
        )
        self.fine_truth = cv2.GaussianBlur(truth_grey, (0, 0), MATCH_BLUR_PX)
        self.predicted_search_half = round(PREDICTED_SEARCH_HALF_M / m_per_px)

        def coarse(image: NDArray[np.float32]) -> NDArray[np.float32]:
            # Blur first: the coarse grid samples the texture without aliasing it.
            blurred = cv2.GaussianBlur(image, (0, 0), 0.5 * COARSE_STEP_PX)
            # cast: OpenCV's stubs return MatLike (no dtype); INTER_AREA keeps float32
            return cast(
                NDArray[np.float32],
                cv2.resize(
                    blurred, None, fx=1 / COARSE_STEP_PX, fy=1 / COARSE_STEP_PX, interpolation=cv2.INTER_AREA
                ),
            )

        def coarse_all(usable: NDArray[np.bool_]) -> NDArray[np.bool_]:
            share = cv2.resize(
                usable.astype(np.float32),
                None,
                fx=1 / COARSE_STEP_PX,
                fy=1 / COARSE_STEP_PX,
                interpolation=cv2.INTER_AREA,
            )
            return share > 1.0 - 1e-6

        self.coarse_rendered = fill(coarse(_grey(rendered)), coarse_all(covered))
        self.coarse_truth = coarse(truth_grey)
        margin = np.ones((2 * PAINT_MARGIN_PX + 1, 2 * PAINT_MARGIN_PX + 1), np.uint8)
        paint = cv2.dilate((truth_grey >= PAINT_GREY_MIN).astype(np.uint8), margin) > 0
        self.coarse_usable = coarse_all(ground & ~paint)
        self.coarse_template_half = round(COARSE_TEMPLATE_HALF_M / (m_per_px * COARSE_STEP_PX))
        self.coarse_search_half = round(BLIND_SEARCH_HALF_M / (m_per_px * COARSE_STEP_PX))
        self.exclusion = round(AMBIGUITY_EXCLUSION_M / (m_per_px * COARSE_STEP_PX))

    # -- predicted ------------------------------------------------------------------------------------

    def predicted_error_px(self, mark_px: FloatArray, predictions: Sequence[MarkPrediction]) -> float:
        """|found - true| (px) of the best-correlating predicted copy of the mark; inf if none is found."""
        best_score, best_error = -math.inf, math.inf
        for prediction in predictions:
            match = self._predicted(mark_px, prediction)
            if match is not None and match[1] > best_score:
                best_score = match[1]
                best_error = float(np.hypot(*(match[0] - mark_px)))
        return best_error

    def _predicted(self, mark_px: FloatArray, prediction: MarkPrediction) -> tuple[FloatArray, float] | None:
        """Sub-pixel BEV (column, row) of the mark's warped patch near the landing point, and its score."""
        t, s = TEMPLATE_HALF_PX, self.predicted_search_half
        size = 2 * t + 1
        try:
            true_from_rendered = np.linalg.inv(prediction.jacobian_px)
        except np.linalg.LinAlgError:
            return None
        # Template pixel q (0..2t per axis) shows the truth at mark + J^-1 (q - t): the patch as the
        # rendered BEV shows it around the landing point, to first order. The template's centre is
        # the mark itself, at its sub-pixel position.
        M = np.hstack([true_from_rendered, (mark_px - true_from_rendered @ np.array([t, t]))[:, None]])
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        template = cv2.warpAffine(
            self.fine_truth, M, (size, size), flags=flags, borderMode=cv2.BORDER_REPLICATE
        )
        ground = cv2.warpAffine(self.ground_share, M, (size, size), flags=flags, borderValue=0.0)
        if float(ground.mean()) < TEMPLATE_MIN_GROUND:
            return None
        col, row = (int(v) for v in np.rint(prediction.landing_px))
        h, w = self.ground.shape
        r0, r1 = row - s - t, row + s + t + 1
        c0, c1 = col - s - t, col + s + t + 1
        if r0 < 0 or c0 < 0 or r1 > h or c1 > w:
            return None
        window = self.fine_rendered[r0:r1, c0:c1]
        if ground.min() > 1.0 - 1e-6:
            scores = cv2.matchTemplate(window, template, cv2.TM_CCOEFF_NORMED)
        else:
            usable = (ground > 1.0 - 1e-6).astype(np.float32)
            scores = cv2.matchTemplate(window, template, cv2.TM_CCOEFF_NORMED, mask=usable)
        # cast: OpenCV's stubs return MatLike (no dtype); matchTemplate's scores are float32
        scores = cast(NDArray[np.float32], np.nan_to_num(scores, nan=-1.0, posinf=-1.0, neginf=-1.0))
        _, best, _, (bx, by) = cv2.minMaxLoc(scores)
        on_edge = bx in (0, scores.shape[1] - 1) or by in (0, scores.shape[0] - 1)
        if best < PREDICTED_MIN_SCORE or on_edge:
            return None
        dx = bx + _parabola_peak(scores[by, bx - 1 : bx + 2])
        dy = by + _parabola_peak(scores[by - 1 : by + 2, bx])
        return np.array([c0 + t + dx, r0 + t + dy]), float(best)

    # -- blind ----------------------------------------------------------------------------------------

    def blind_error_px(self, col: int, row: int) -> float:
        """The mark's displacement (px) found by the blind coarse-to-fine search; inf if not found."""
        seed = self._coarse(col, row)
        if seed is None:
            return math.inf
        fine = self._fine(col, row, *seed)
        return math.inf if fine is None else math.hypot(fine[0] - col, fine[1] - row)

    def _coarse(self, col: int, row: int) -> tuple[int, int] | None:
        """BEV pixel (column, row) of the unambiguous coarse match of the mark's surroundings."""
        t, s = self.coarse_template_half, self.coarse_search_half
        # The coarse cell holding the mark's pixel centre.
        cc, cr = col // COARSE_STEP_PX, row // COARSE_STEP_PX
        hc, wc = self.coarse_truth.shape
        template = _patch(self.coarse_truth, cc, cr, t)
        usable = _patch(self.coarse_usable, cc, cr, t)
        if template is None or usable is None or usable.mean() < COARSE_MIN_USABLE:
            return None
        r0, c0 = max(cr - s - t, 0), max(cc - s - t, 0)
        r1, c1 = min(cr + s + t + 1, hc), min(cc + s + t + 1, wc)
        scores = cv2.matchTemplate(
            self.coarse_rendered[r0:r1, c0:c1], template, cv2.TM_CCOEFF_NORMED, mask=usable.astype(np.float32)
        )
        scores = np.nan_to_num(scores, nan=-1.0, posinf=-1.0, neginf=-1.0)
        _, best, _, (bx, by) = cv2.minMaxLoc(scores)
        on_edge = bx in (0, scores.shape[1] - 1) or by in (0, scores.shape[0] - 1)
        if best < COARSE_MIN_SCORE or on_edge:
            return None
        others = scores.copy()
        e = self.exclusion
        others[max(by - e, 0) : by + e + 1, max(bx - e, 0) : bx + e + 1] = -1.0
        if best - float(others.max()) < AMBIGUITY_MARGIN:
            return None
        # Back to BEV pixels: the matched cell's centre, offset as the mark within its own cell.
        return (
            (c0 + bx + t - cc) * COARSE_STEP_PX + col,
            (r0 + by + t - cr) * COARSE_STEP_PX + row,
        )

    def _fine(self, col: int, row: int, seed_col: int, seed_row: int) -> tuple[float, float] | None:
        """Sub-pixel BEV (column, row) where the corner's own patch matches best near the seed."""
        t, f = TEMPLATE_HALF_PX, FINE_SEARCH_HALF_PX
        h, w = self.ground.shape
        r0, r1 = seed_row - f - t, seed_row + f + t + 1
        c0, c1 = seed_col - f - t, seed_col + f + t + 1
        template = _patch(self.fine_truth, col, row, t)
        if r0 < 0 or c0 < 0 or r1 > h or c1 > w or template is None:
            return None
        # cast: OpenCV's stubs return MatLike (no dtype); matchTemplate's scores are float32
        scores = cast(
            NDArray[np.float32],
            cv2.matchTemplate(self.fine_rendered[r0:r1, c0:c1], template, cv2.TM_CCOEFF_NORMED),
        )
        _, best, _, (bx, by) = cv2.minMaxLoc(scores)
        if best < MATCH_MIN_SCORE:
            return None
        # Sub-pixel: a parabola through the peak and its neighbours, per axis.
        dx = bx + (_parabola_peak(scores[by, bx - 1 : bx + 2]) if 0 < bx < scores.shape[1] - 1 else 0.0)
        dy = by + (_parabola_peak(scores[by - 1 : by + 2, bx]) if 0 < by < scores.shape[0] - 1 else 0.0)
        return c0 + t + dx, r0 + t + dy


def _patch(image: NDArray[_ScalarT], col: int, row: int, half: int) -> NDArray[_ScalarT] | None:
    """The (2 half + 1)^2 patch centred on (col, row); None where it would leave the image."""
    h, w = image.shape
    if col - half < 0 or row - half < 0 or col + half >= w or row + half >= h:
        return None
    return np.ascontiguousarray(image[row - half : row + half + 1, col - half : col + half + 1])


def _parabola_peak(three: NDArray[np.float32]) -> float:
    """Offset (-0.5..0.5) of the vertex of the parabola through (-1, 0, 1) -> three, 0 if not a peak."""
    lo, mid, hi = (float(v) for v in three)
    denom = lo - 2.0 * mid + hi
    return 0.5 * (lo - hi) / denom if denom < 0.0 else 0.0


def score(
    rendered: NDArray[np.uint8],
    valid: NDArray[np.uint8],
    truth: NDArray[np.uint8],
    truth_mask: NDArray[np.uint8],
    marks_px: FloatArray,
    m_per_px: float,
    predictions: Sequence[Sequence[MarkPrediction]] | None = None,
) -> Scores:
    """Compare a rendered BEV with the ground truth (module docstring)."""
    ground = truth_mask > 0
    both = ground & (valid > 0)
    a, b = _grey(rendered), _grey(truth)
    diff = (a - b)[both]
    mse = float(np.mean(diff * diff)) if diff.size else math.nan
    return Scores(
        mae=float(np.mean(np.abs(diff))) if diff.size else math.nan,
        psnr=10.0 * math.log10(PEAK * PEAK / mse) if mse > 0 else math.inf,
        ssim=float(np.mean(ssim_map(a, b)[both])) if diff.size else math.nan,
        coverage=float(both.sum() / max(int(ground.sum()), 1)),
        mark_errors_cm=mark_errors_cm(rendered, valid, truth, truth_mask, marks_px, m_per_px, predictions),
    )


@dataclass(frozen=True)
class MarksFound:
    """The ground marks searched for in one BEV: how many were candidates, the errors of those found."""

    candidates: int
    errors_cm: FloatArray  # (found,) |found - true| in the BEV plane, cm

    @property
    def found(self) -> int:
        return len(self.errors_cm)


def covered_pixels(rendered: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """(h, w) 255 where a decoded BEV image shows ground, 0 where no camera covered it."""
    return np.where(rendered.max(axis=2) > COVERED_MIN_LEVEL, 255, 0).astype(np.uint8)


def find_marks(
    world: World,
    vehicle: VehicleConfig,
    pose: VehiclePose,
    rendered: NDArray[np.uint8],
    truth: NDArray[np.uint8],
    truth_mask: NDArray[np.uint8],
) -> MarksFound:
    """The world's marks near the vehicle at its true `pose`, searched blind in a BEV image as the
    stack published it (no poses of the renderer's: its coverage read from the image itself)."""
    marks = mark_pixels(world, vehicle, pose)
    errors = mark_errors_cm(
        rendered, covered_pixels(rendered), truth, truth_mask, marks, vehicle.bev.m_per_px
    )
    return MarksFound(len(errors), errors[np.isfinite(errors)])


def ideal_poses(vehicle: VehicleConfig, pose: VehiclePose) -> BodyPoses:
    """The renderer's body poses from the true world orientations (ideal IMUs)."""
    return BodyPoses.from_imu_rpy_deg(vehicle, pose.tractor_rpy_deg, pose.trailer_rpy_deg)


def render_frame(
    renderer: BevRenderer, images: dict[str, NDArray[np.uint8]], pose: VehiclePose, mode: PlaneMode
) -> BevFrame:
    """The renderer's BEV frame from the true world orientations (ideal IMUs)."""
    return renderer.render(images, ideal_poses(renderer.vehicle, pose), mode)


def render_bev(
    renderer: BevRenderer, images: dict[str, NDArray[np.uint8]], pose: VehiclePose, mode: str
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """The renderer's BEV image and valid mask from the true world orientations (ideal IMUs)."""
    frame = render_frame(renderer, images, pose, mode)  # type: ignore[arg-type]
    return frame.image, frame.valid
