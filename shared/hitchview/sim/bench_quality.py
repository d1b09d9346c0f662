"""`hitchview bench quality [--json]`: the BEV renderer against the simulator's ground-truth BEV.

For each world, at fixed moments (the vehicle parked at the world's sites: its start, the seed's
table site where the terrain gives the bodies the tilts of Tables 4.1-4.3, the crest world's ramp
and crest), the sim tractor-trailer's six cameras are ray-cast and the BEV is rendered in the
plane modes flat, tilted and auto from the true world orientations (what ideal IMUs report; no
gain compensation, no vehicle outlines). Against the ground-truth BEV, on the pixels that are
ground (mask) and that the renderer covers:

- mae: mean absolute error of the grey levels (0-255); psnr (dB) from their mean squared error;
- ssim: mean SSIM (Gaussian window, sigma 1.5 px) over those pixels;
- coverage: the fraction of ground pixels the renderer covers;
- position_err_cm: per ground mark (a painted square's corner, known to the world), how far (cm) the
  rendered BEV shows it from where it is. Found coarse to fine: the ground truth's texture around
  the mark, paint masked out (the marks repeat; the ground's texture does not), is matched over
  +-SEARCH_HALF_M (metres: flat mode's errors on a hill) on a 10 cm grid, accepted only when it
  correlates well and no other peak comes close; then the corner's own patch is placed near that
  match (normalised correlation, sub-pixel). The median is over the marks FOUND in that mode only;
  a mark not found (its surroundings not shown, distorted beyond recognition, or ambiguous) has no
  error and takes no part in it;
- marks_found: the fraction of candidate marks (near a camera, on ground in the ground truth: the
  same marks in every mode) that were found. Read position_err_cm with it: a mode that misplaces
  ground badly loses those marks from the median rather than raising it.

Figures are means over a world's moments (position error: the median over all its found marks).
The last line of --json output is {"worlds": {WORLD: {MODE: {"mae", "psnr", "ssim", "coverage",
"position_err_cm", "marks_found"}}}}.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.bev.poses import PLANE_MODES, BodyPoses
from hitchview.bev.renderer import BevRenderer, BevSettings
from hitchview.config.vehicle import VehicleConfig
from hitchview.sim.motion import VehiclePose, pose_on_terrain, start_state
from hitchview.sim.raycast import VehicleRaycaster, ground_truth_bev
from hitchview.sim.worlds import WORLD_NAMES, World, make_world
from hitchview.testing import load_shipped

# Which sites of each world the benchmark uses.
MOMENTS: dict[str, tuple[str, ...]] = {
    "parking": ("start", "table_4_1"),
    "tilted_road": ("start", "table_4_2"),
    "hill": ("start", "table_4_3"),
    "crest": ("onto_ramp", "over_crest"),
}
# Mark matching, coarse to fine (px of the BEV grid unless _m). The marks repeat (a 1.5 m grid of
# 0.35 m squares), so a small template around a corner matches its neighbours as well as itself:
# the coarse stage matches a large patch of the ground's own texture with the paint masked out,
# which no other place shares, over a window wide enough for flat mode's errors on a hill (metres);
# the fine stage places the corner itself near the coarse result.
COARSE_STEP_PX = 4  # the coarse stage works on a grid this many BEV pixels per side (10 cm)
COARSE_TEMPLATE_HALF_M = 1.0
SEARCH_HALF_M = 3.0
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
# Fine stage: the corner's own patch, searched this far around the coarse match (two coarse cells).
TEMPLATE_HALF_PX = 14
FINE_SEARCH_HALF_PX = 2 * COARSE_STEP_PX
MATCH_MIN_SCORE = 0.6
# Both images are blurred this much before matching: the renderer's is as sharp as the cameras see.
MATCH_BLUR_PX = 2.0
# Only marks this close (m, level distance) to a camera are scored: the seed's 150 degree 480 px
# pinholes resolve the ground to ~0.1 m at 2 m but to ~0.4 m at 4 m, too coarse to place a corner.
MARK_MAX_CAMERA_DISTANCE_M = 3.5
SSIM_SIGMA_PX = 1.5
SSIM_C1 = (0.01 * 255) ** 2
SSIM_C2 = (0.03 * 255) ** 2
PEAK = 255.0


@dataclass(frozen=True)
class Scores:
    mae: float
    psnr: float
    ssim: float
    coverage: float
    mark_errors_cm: NDArray[np.float64]


def _grey(image: NDArray[np.uint8]) -> NDArray[np.float32]:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)


def ssim_map(a: NDArray[np.float32], b: NDArray[np.float32]) -> NDArray[np.float32]:
    """Per-pixel SSIM of two grey images (Gaussian window)."""

    def blur(x: NDArray[np.float32]) -> NDArray[np.float32]:
        return cv2.GaussianBlur(x, (0, 0), SSIM_SIGMA_PX)

    mu_a, mu_b = blur(a), blur(b)
    var_a = blur(a * a) - mu_a * mu_a
    var_b = blur(b * b) - mu_b * mu_b
    cov = blur(a * b) - mu_a * mu_b
    return ((2 * mu_a * mu_b + SSIM_C1) * (2 * cov + SSIM_C2)) / (
        (mu_a * mu_a + mu_b * mu_b + SSIM_C1) * (var_a + var_b + SSIM_C2)
    )


def mark_pixels(world: World, vehicle: VehicleConfig, pose: VehiclePose) -> NDArray[np.float64]:
    """(M, 2) BEV (column, row) of the world's marks near a camera, for the vehicle at `pose`."""
    T_bev_from_world = np.linalg.inv(pose.T_world_from_bev)
    bev_xy = world.marks_xy @ T_bev_from_world[:2, :2].T + T_bev_from_world[:2, 3]
    cameras_xy = np.array(
        [(pose.T_bev_from(cam.body) @ cam.T_body_from_camera)[:2, 3] for cam in vehicle.cameras]
    )
    distance = np.linalg.norm(bev_xy[:, None, :] - cameras_xy[None, :, :], axis=-1).min(axis=1)
    bev_xy = bev_xy[distance <= MARK_MAX_CAMERA_DISTANCE_M]
    return bev_xy @ vehicle.bev.T_pix_from_world[:2, :2].T + vehicle.bev.T_pix_from_world[:2, 2]


def mark_errors_cm(
    rendered: NDArray[np.uint8],
    valid: NDArray[np.uint8],
    truth: NDArray[np.uint8],
    truth_mask: NDArray[np.uint8],
    marks_px: NDArray[np.float64],
    m_per_px: float,
) -> NDArray[np.float64]:
    """Per candidate mark, the distance (cm) from where it is to where the rendered BEV shows it.

    Candidates: marks whose fine template lies on ground inside the grid (the same marks in every
    mode, as they depend on the ground truth only). inf where the mark is not found: too little
    usable ground around it for the coarse template, no peak correlating well enough, an ambiguous
    one (another peak almost as good), or the best match on the search window's edge (the mark may
    lie beyond it).
    """
    matcher = _MarkMatcher(rendered, valid, truth, truth_mask, m_per_px)
    errors = [matcher.error_px(col, row) for col, row in np.rint(marks_px).astype(int)]
    return np.array([e * m_per_px * 100.0 for e in errors if e is not None], dtype=np.float64)


class _MarkMatcher:
    """The two stages of the mark search on one rendered BEV (see the constants above)."""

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
        self.fine_rendered = fill(cv2.GaussianBlur(_grey(rendered), (0, 0), MATCH_BLUR_PX), covered)
        self.fine_truth = cv2.GaussianBlur(truth_grey, (0, 0), MATCH_BLUR_PX)

        def coarse(image: NDArray[np.float32]) -> NDArray[np.float32]:
            # Blur first: the coarse grid samples the texture without aliasing it.
            blurred = cv2.GaussianBlur(image, (0, 0), 0.5 * COARSE_STEP_PX)
            return cv2.resize(
                blurred, None, fx=1 / COARSE_STEP_PX, fy=1 / COARSE_STEP_PX, interpolation=cv2.INTER_AREA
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
        self.coarse_search_half = round(SEARCH_HALF_M / (m_per_px * COARSE_STEP_PX))
        self.exclusion = round(AMBIGUITY_EXCLUSION_M / (m_per_px * COARSE_STEP_PX))

    def error_px(self, col: int, row: int) -> float | None:
        """The mark's displacement (px); inf if not found; None if it is no candidate."""
        t = TEMPLATE_HALF_PX
        h, w = self.ground.shape
        if (
            not (t <= row < h - t and t <= col < w - t)
            or not self.ground[row - t : row + t + 1, col - t : col + t + 1].all()
        ):
            return None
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
        scores = cv2.matchTemplate(self.fine_rendered[r0:r1, c0:c1], template, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(scores)
        if best < MATCH_MIN_SCORE:
            return None
        # Sub-pixel: a parabola through the peak and its neighbours, per axis.
        dx = bx + (_parabola_peak(scores[by, bx - 1 : bx + 2]) if 0 < bx < scores.shape[1] - 1 else 0.0)
        dy = by + (_parabola_peak(scores[by - 1 : by + 2, bx]) if 0 < by < scores.shape[0] - 1 else 0.0)
        return c0 + t + dx, r0 + t + dy


def _patch(image: NDArray, col: int, row: int, half: int) -> NDArray | None:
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
    marks_px: NDArray[np.float64],
    m_per_px: float,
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
        mark_errors_cm=mark_errors_cm(rendered, valid, truth, truth_mask, marks_px, m_per_px),
    )


def render_bev(
    renderer: BevRenderer, images: dict[str, NDArray[np.uint8]], pose: VehiclePose, mode: str
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """The renderer's BEV from the true world orientations (ideal IMUs)."""
    poses = BodyPoses.from_imu_rpy_deg(renderer.vehicle, pose.tractor_rpy_deg, pose.trailer_rpy_deg)
    frame = renderer.render(images, poses, mode)  # type: ignore[arg-type]
    return frame.image, frame.valid


def run_world(world_name: str, vehicle: VehicleConfig, seed: int) -> dict[str, dict[str, float]]:
    world = make_world(world_name, seed)
    raycaster = VehicleRaycaster(world, vehicle)
    renderer = BevRenderer(vehicle, BevSettings(gain_compensation=False, draw_vehicle=False))
    per_mode: dict[str, list[Scores]] = {mode: [] for mode in PLANE_MODES}
    for site in MOMENTS[world_name]:
        pose = pose_on_terrain(world, vehicle, start_state(vehicle, world.sites[site]))
        images = raycaster.render(pose)
        truth, mask = ground_truth_bev(world, vehicle, pose)
        marks = mark_pixels(world, vehicle, pose)
        for mode in PLANE_MODES:
            image, valid = render_bev(renderer, images, pose, mode)
            per_mode[mode].append(score(image, valid, truth, mask, marks, vehicle.bev.m_per_px))
    raycaster.close()
    out: dict[str, dict[str, float]] = {}
    for mode, scores in per_mode.items():
        errors = np.concatenate([s.mark_errors_cm for s in scores])
        found = np.isfinite(errors)
        out[mode] = {
            "mae": round(float(np.mean([s.mae for s in scores])), 3),
            "psnr": round(float(np.mean([s.psnr for s in scores])), 3),
            "ssim": round(float(np.mean([s.ssim for s in scores])), 4),
            "coverage": round(float(np.mean([s.coverage for s in scores])), 4),
            # Over the marks found only: an unfound mark has no error to take part in a median.
            "position_err_cm": round(float(np.median(errors[found])), 3) if found.any() else math.nan,
            "marks": int(errors.size),
            "marks_found": round(float(found.mean()), 3) if errors.size else 0.0,
        }
    return out


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "quality", help="BEV (flat/tilted/auto) against the simulator's ground truth"
    )
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of the figures")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--world", action="append", choices=WORLD_NAMES, help="only these worlds (repeatable)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    vehicle = load_shipped("sim")
    started = time.perf_counter()
    worlds: dict[str, dict[str, dict[str, float]]] = {}
    for world_name in args.world or WORLD_NAMES:
        worlds[world_name] = run_world(world_name, vehicle, args.seed)
        for mode, figures in worlds[world_name].items():
            print(
                f"{world_name:12s} {mode:7s} mae {figures['mae']:6.2f}  psnr {figures['psnr']:6.2f} dB  "
                f"ssim {figures['ssim']:.3f}  coverage {figures['coverage']:.3f}  "
                f"position {figures['position_err_cm']:7.2f} cm (median of {figures['marks']} marks, "
                f"{100 * figures['marks_found']:.0f}% found)"
            )
    print(f"elapsed {time.perf_counter() - started:.1f} s")
    if args.json:
        keys = ("mae", "psnr", "ssim", "coverage", "position_err_cm", "marks_found")
        print(
            json.dumps(
                {
                    "worlds": {
                        w: {m: {k: f[k] for k in keys} for m, f in modes.items()}
                        for w, modes in worlds.items()
                    }
                }
            )
        )
    return 0
