"""`hitchview bench quality`: the BEV renderer against the simulator's ground-truth BEV.

For each world, at fixed moments (the vehicle parked at the world's sites: its start, the seed's
table site where the terrain gives the bodies the tilts of Tables 4.1-4.3, the crest world's ramp
and crest, the bare world's start: it has no marks, so its position errors are null), the sim
tractor-trailer's six cameras are ray-cast and the BEV is rendered in the plane modes flat, tilted
and auto from the true world orientations (what ideal IMUs report; no gain compensation, no vehicle
outlines) and scored against the ground-truth BEV. The figures are
`hitchview.evaluation.bev_quality`'s (its docstring defines each).

Figures are means over a world's moments (the position errors: medians over all its moments'
marks). The last line of --json output is {"worlds": {WORLD: {MODE: {"mae", "psnr", "ssim",
"coverage", "position_err_cm", "position_err_cm_found", "position_err_cm_common", "marks_found",
"marks_common"}}}}.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import Final, TypedDict

import numpy as np

from hitchview.bev.poses import PLANE_MODES, PlaneMode, planes_for_mode
from hitchview.bev.renderer import BevRenderer, BevSettings
from hitchview.config.vehicle import SIM_VEHICLE_NAME, VehicleConfig, load_vehicle
from hitchview.evaluation.bev_quality import (
    FloatArray,
    Scores,
    bev_px,
    candidate_marks,
    ideal_poses,
    in_view,
    mark_points_in_bev,
    predict_marks,
    score,
    terrain_height_in_bev,
    unoccluded,
    view_cameras,
)
from hitchview.sim.motion import pose_on_terrain, start_state
from hitchview.sim.raycast import VehicleRaycaster, ground_truth_bev
from hitchview.sim.worlds import WORLD_NAMES, make_world

# Which sites of each world the benchmark uses.
MOMENTS: dict[str, tuple[str, ...]] = {
    "parking": ("start", "table_4_1"),
    "tilted_road": ("start", "table_4_2"),
    "hill": ("start", "table_4_3"),
    "crest": ("onto_ramp", "over_crest"),
    # No marks to find: only the image scores count there (position errors are None).
    "bare": ("start",),
}


@dataclass(frozen=True)
class QualityBenchOptions:
    """worlds: the worlds to score (empty: all); seed: the worlds' random seed; json: the last line."""

    worlds: tuple[str, ...] = ()
    seed: int = 0
    json: bool = False


class ModeFigures(TypedDict):
    """One world's figures in one plane mode (None: no finite median)."""

    mae: float
    psnr: float
    ssim: float
    coverage: float
    position_err_cm: float | None
    position_err_cm_found: float | None
    position_err_cm_common: float | None
    marks: int
    marks_found: float
    marks_common: float


def _median(values: FloatArray) -> float | None:
    """The median rounded to 0.1 mm; None (JSON null) for no values or an infinite median."""
    if not values.size:
        return None
    median = float(np.median(values))
    return round(median, 3) if math.isfinite(median) else None


def _cm(value: float | None) -> str:
    return "   n/a" if value is None else f"{value:6.2f}"


def run_world(world_name: str, vehicle: VehicleConfig, seed: int) -> dict[str, ModeFigures]:
    world = make_world(world_name, seed)
    raycaster = VehicleRaycaster(world, vehicle)
    renderer = BevRenderer(vehicle, BevSettings(gain_compensation=False, draw_vehicle=False))
    auto_threshold_rad = math.radians(renderer.settings.auto_tilt_threshold_deg)
    T_pix_from_bev = vehicle.bev.T_pix_from_bev
    per_mode: dict[PlaneMode, list[Scores]] = {mode: [] for mode in PLANE_MODES}
    for site in MOMENTS[world_name]:
        pose = pose_on_terrain(world, vehicle, start_state(vehicle, world.sites[site]))
        images = raycaster.render(pose)
        truth, mask = ground_truth_bev(world, vehicle, pose)
        # The candidates: the same marks in every mode.
        points_in_bev = mark_points_in_bev(world, vehicle, pose)
        marks_px = bev_px(T_pix_from_bev, points_in_bev[:, :2])
        keep = candidate_marks(mask, marks_px)
        points_in_bev, marks_px = points_in_bev[keep], marks_px[keep]
        cameras = view_cameras(vehicle, pose)
        sees = np.array(
            [in_view(c, points_in_bev) & unoccluded(world, pose, c, points_in_bev) for c in cameras]
        )
        height_in_bev = terrain_height_in_bev(world, pose)
        poses = ideal_poses(vehicle, pose)
        for mode in PLANE_MODES:
            frame = renderer.render(images, poses, mode)
            planes = planes_for_mode(poses, mode, auto_threshold_rad)
            predictions = predict_marks(
                points_in_bev,
                cameras,
                sees,
                planes,
                frame.labels,
                frame.seams,
                T_pix_from_bev,
                height_in_bev,
            )
            per_mode[mode].append(
                score(frame.image, frame.valid, truth, mask, marks_px, vehicle.bev.m_per_px, predictions)
            )
    raycaster.close()
    renderer.close()
    # Per mode, every moment's candidates in the same order: found in all modes is element-wise.
    errors = {mode: np.concatenate([s.mark_errors_cm for s in scores]) for mode, scores in per_mode.items()}
    common = np.logical_and.reduce([np.isfinite(e) for e in errors.values()])
    out: dict[str, ModeFigures] = {}
    for mode, scores in per_mode.items():
        found = np.isfinite(errors[mode])
        count = int(errors[mode].size)
        out[mode] = {
            "mae": round(float(np.mean([s.mae for s in scores])), 3),
            "psnr": round(float(np.mean([s.psnr for s in scores])), 3),
            "ssim": round(float(np.mean([s.ssim for s in scores])), 4),
            "coverage": round(float(np.mean([s.coverage for s in scores])), 4),
            # Unfound marks are infinite errors: a mode that loses ground is not better for it.
            "position_err_cm": _median(errors[mode]),
            "position_err_cm_found": _median(errors[mode][found]),
            # Over the marks found in every mode: the same marks for each.
            "position_err_cm_common": _median(errors[mode][common]),
            "marks": count,
            "marks_found": round(float(found.mean()), 3) if count else 0.0,
            "marks_common": round(float(common.mean()), 3) if count else 0.0,
        }
    return out


def main(options: QualityBenchOptions) -> int:
    """Score every world in every plane mode, print a line each (and the JSON line); exit status."""
    vehicle = load_vehicle(SIM_VEHICLE_NAME)
    started = time.perf_counter()
    worlds: dict[str, dict[str, ModeFigures]] = {}
    for world_name in options.worlds or WORLD_NAMES:
        worlds[world_name] = run_world(world_name, vehicle, options.seed)
        for mode, figures in worlds[world_name].items():
            print(
                f"{world_name:12s} {mode:7s} mae {figures['mae']:6.2f}  psnr {figures['psnr']:6.2f} dB  "
                f"ssim {figures['ssim']:.3f}  coverage {figures['coverage']:.3f}  "
                f"position {_cm(figures['position_err_cm'])} cm, "
                f"found {_cm(figures['position_err_cm_found'])} cm "
                f"({100 * figures['marks_found']:.0f}% of {figures['marks']} marks), "
                f"common {_cm(figures['position_err_cm_common'])} cm "
                f"({100 * figures['marks_common']:.0f}% found in all modes)"
            )
    print(f"elapsed {time.perf_counter() - started:.1f} s")
    if options.json:
        keys: Final = (
            "mae",
            "psnr",
            "ssim",
            "coverage",
            "position_err_cm",
            "position_err_cm_found",
            "position_err_cm_common",
            "marks_found",
            "marks_common",
        )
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
