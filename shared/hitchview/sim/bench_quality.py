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
- position_err_cm: per ground mark (a painted square's corner, known to the world), the shift of
  the ground truth's patch around it that best matches the rendered BEV (normalised correlation,
  sub-pixel), in cm; the median over marks found (matched = correlation >= MATCH_MIN_SCORE).

Figures are means over a world's moments (position error: the median over all its marks). The last
line of --json output is {"worlds": {WORLD: {MODE: {"mae", "psnr", "ssim", "coverage",
"position_err_cm"}}}}.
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
# Mark matching: template half size and search radius (px of the BEV grid), minimum correlation.
TEMPLATE_HALF_PX = 14
SEARCH_HALF_PX = 32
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
    """Per mark whose search window is all ground: the shift (cm) of best correlation.

    inf where the renderer does not cover the window or nothing correlates well enough; the
    benchmark counts those at the search radius (a censored error), the same marks in every mode.
    """
    a = cv2.GaussianBlur(_grey(rendered), (0, 0), MATCH_BLUR_PX)
    b = cv2.GaussianBlur(_grey(truth), (0, 0), MATCH_BLUR_PX)
    both = (valid > 0) & (truth_mask > 0)
    h, w = both.shape
    errors = []
    for col, row in np.rint(marks_px).astype(int):
        r0, r1 = row - SEARCH_HALF_PX - TEMPLATE_HALF_PX, row + SEARCH_HALF_PX + TEMPLATE_HALF_PX + 1
        c0, c1 = col - SEARCH_HALF_PX - TEMPLATE_HALF_PX, col + SEARCH_HALF_PX + TEMPLATE_HALF_PX + 1
        if r0 < 0 or c0 < 0 or r1 > h or c1 > w or not (truth_mask[r0:r1, c0:c1] > 0).all():
            continue
        if not both[r0:r1, c0:c1].all():
            errors.append(math.inf)  # the renderer does not show the mark's surroundings
            continue
        t = TEMPLATE_HALF_PX
        template = b[row - t : row + t + 1, col - t : col + t + 1]
        score = cv2.matchTemplate(a[r0:r1, c0:c1], template, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(score)
        if best < MATCH_MIN_SCORE:
            errors.append(math.inf)  # not found within the search window
            continue
        # Sub-pixel: a parabola through the peak and its neighbours, per axis.
        dx = bx + (_parabola_peak(score[by, bx - 1 : bx + 2]) if 0 < bx < score.shape[1] - 1 else 0.0)
        dy = by + (_parabola_peak(score[by - 1 : by + 2, bx]) if 0 < by < score.shape[0] - 1 else 0.0)
        errors.append(math.hypot(dx - SEARCH_HALF_PX, dy - SEARCH_HALF_PX) * m_per_px * 100.0)
    return np.array(errors)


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
        errors = np.minimum(errors, SEARCH_HALF_PX * vehicle.bev.m_per_px * 100.0)
        out[mode] = {
            "mae": round(float(np.mean([s.mae for s in scores])), 3),
            "psnr": round(float(np.mean([s.psnr for s in scores])), 3),
            "ssim": round(float(np.mean([s.ssim for s in scores])), 4),
            "coverage": round(float(np.mean([s.coverage for s in scores])), 4),
            "position_err_cm": round(float(np.median(errors)), 3) if errors.size else math.nan,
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
        keys = ("mae", "psnr", "ssim", "coverage", "position_err_cm")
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
