"""`hitchview demo`: what the stack can do today, on the built-in simulated vehicles.

Until the services and the simulator land (steps 3-6), the demo runs every part that exists:
the vehicle configurations, BEVs rendered from ray-cast scenes at the seed's Table 4.1-4.3
orientations in every plane mode (with their marker accuracy), and the orientation fusion bench.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from hitchview import testing
from hitchview.bev.poses import PLANE_MODES, BodyPoses
from hitchview.bev.renderer import BevFrame, BevRenderer, BevSettings
from hitchview.config.vehicle import vehicle_to_json
from hitchview.fusion.bench import run_bench

DEMO_VEHICLES = ("sim", "wheel-loader")
DEMO_FUSION_MINUTES = 3.0
# Markers for the accuracy figures: spacing, and radius per vehicle (small lenses see little).
MARKER_SPACING_M = 1.5
MARKER_RADIUS_M = {"sim": 0.2, "wheel-loader": 0.15}
SUPERSAMPLE = {"sim": 2, "wheel-loader": 1}
MATCH_RADIUS_M = 0.3


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="run the stack's parts on the built-in simulated vehicles")
    parser.add_argument("--out", default="out/demo", help="folder for the demo's images and figures")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {"vehicles": {}, "bev": {}}
    for name in DEMO_VEHICLES:
        vehicle = testing.load_shipped(name)
        shown = vehicle_to_json(vehicle)
        (out / f"{name}.vehicle.json").write_text(json.dumps(shown, indent=1))
        summary["vehicles"][name] = {
            "cameras": len(shown["cameras"]),
            "bev_px": [vehicle.bev.width, vehicle.bev.height],
        }
        print(
            f"vehicle {name}: {len(vehicle.cameras)} cameras, BEV {vehicle.bev.width}x{vehicle.bev.height} px"
        )
        scene = testing.marker_grid(vehicle, MARKER_SPACING_M, MARKER_RADIUS_M[name], 0.5)
        renderer = BevRenderer(vehicle, BevSettings(gain_compensation=False))
        for case, (tractor_rpy, trailer_rpy) in testing.SEED_ORIENTATIONS_DEG.items():
            bodies = testing.true_body_transforms(vehicle, tractor_rpy, trailer_rpy)
            images = {
                cam.id: testing.raycast_plane_image(
                    vehicle, cam.id, bodies[cam.body], scene, SUPERSAMPLE[name]
                ).image
                for cam in vehicle.cameras
            }
            poses = BodyPoses.from_imu_rpy_deg(vehicle, tractor_rpy, trailer_rpy)
            for mode in PLANE_MODES:
                frame = renderer.render(images, poses, mode)
                path = out / f"bev_{name}_{case}_{mode}.png"
                cv2.imwrite(str(path), frame.image)
                err_cm = _marker_median_cm(frame, scene, vehicle.bev.m_per_px)
                summary["bev"][f"{name}/{case}/{mode}"] = {"marker_median_cm": err_cm, "image": path.name}
                print(f"  {case:22s} {mode:6s} marker median error {err_cm:6.2f} cm -> {path}")
    print(f"fusion: a {DEMO_FUSION_MINUTES:g}-minute simulated figure-8 with injected yaw drift ...")
    summary["fusion"] = run_bench(minutes=DEMO_FUSION_MINUTES)
    print("  " + json.dumps(summary["fusion"]))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"demo figures in {out / 'summary.json'}")
    return 0


def _marker_median_cm(frame: BevFrame, scene: testing.MarkerScene, m_per_px: float) -> float:
    score = testing.score_markers(frame, scene, m_per_px, MATCH_RADIUS_M)
    return round(float(np.median(score.error_cm[score.matched])), 2) if score.matched.any() else float("nan")
