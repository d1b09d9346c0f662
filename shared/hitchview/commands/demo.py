"""`hitchview demo`: the stack's pipeline on the built-in simulated vehicle, in one process.

A simulated drive (ray-cast cameras, IMUs as J1939 frames, ground truth) is written to an MCAP
file that Foxglove opens; each frame also goes through the live system's chain: J1939 decoding of
the CAN frames received so far, the articulation filter, and the tilted-plane BEV from the fused
orientation, scored against the ground-truth BEV. Until the services land (step 6) this is the
stack without Zenoh between its parts; `make compose-test` runs the real `docker compose up`.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TypedDict

import cv2
import numpy as np

from hitchview.adapters.fusion import fused_orientation, poses_from_fused_orientation
from hitchview.bev.renderer import BevRenderer, BevSettings
from hitchview.can.j1939 import ImuDecoder, frame_stamp_ns, imu_mounts
from hitchview.config.vehicle import SIM_VEHICLE_NAME, load_vehicle
from hitchview.core.vocabulary import NS_PER_S
from hitchview.errors import ConfigError
from hitchview.evaluation.bev_quality import mark_pixels, score
from hitchview.fusion.filter import ArticulationFilter, Status
from hitchview.geometry.rotations import angle_between, rpy_deg_from_matrix
from hitchview.sim.motion import MANOEUVRES
from hitchview.sim.recording import write_mcap
from hitchview.sim.scenario import Scenario, ScenarioConfig, SimFrame
from hitchview.sim.worlds import WORLD_NAMES

# A banked, climbing road: both bodies tilt, so the tilted planes matter, and the ground stays
# close to planar under each body (on `hill` the terrain curves away under the low sim cameras).
DEMO_WORLD = "tilted_road"
DEMO_MANOEUVRE = "figure8"
DEMO_DURATION_S = 8.0
DEMO_FPS = 5.0
# BEV images are written for the first scored frame and every n-th after (all are scored).
SAVE_EVERY_N_FRAMES = 10


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "demo", help="simulate a drive and run it through decoding, fusion and the BEV, scored against truth"
    )
    parser.add_argument("--out", default="out/demo", help="folder for the MCAP, BEV images and summary")
    parser.add_argument("--world", choices=WORLD_NAMES, default=DEMO_WORLD, help="simulated world")
    parser.add_argument("--manoeuvre", choices=MANOEUVRES, default=DEMO_MANOEUVRE, help="scripted manoeuvre")
    parser.add_argument("--duration", type=float, default=DEMO_DURATION_S, help="seconds of driving")
    parser.add_argument("--fps", type=float, default=DEMO_FPS, help="camera frames per second")
    parser.set_defaults(func=run)


class _FrameRow(TypedDict):
    """One scored frame, as frames.json holds it."""

    t_s: float
    articulation_true_deg: float
    articulation_fused_deg: float
    articulation_error_deg: float
    bev_mae: float
    bev_coverage: float
    mark_median_err_cm: float
    status: Status


class _Pipeline:
    """CAN frames -> IMU samples -> articulation filter -> BEV, one camera frame at a time."""

    def __init__(self, scenario: Scenario, out: Path) -> None:
        vehicle = scenario.vehicle
        self.vehicle = vehicle
        self.scenario = scenario
        self.out = out
        self.frames_can = scenario.can_frames()
        self.next_can = 0
        self.decoder = ImuDecoder(imu_mounts(vehicle))
        self.filter = ArticulationFilter()
        self.renderer = BevRenderer(vehicle, BevSettings(plane_mode="tilted"))
        self.rows: list[_FrameRow] = []

    def on_frame(self, frame: SimFrame) -> None:
        # Everything the CAN bus delivered up to the camera frame's capture time.
        while self.next_can < len(self.frames_can):
            message = self.frames_can[self.next_can]
            if frame_stamp_ns(message) > frame.stamp_ns:
                break
            self.next_can += 1
            sample = self.decoder.feed(message)
            if sample is not None:
                self.filter.process_imu(sample)
        fused = self.filter.output(frame.stamp_ns)
        if fused is None:
            return
        # Through the message, as the bev-renderer receives it.
        poses = poses_from_fused_orientation(self.vehicle, fused_orientation(fused))
        bev = self.renderer.render(frame.images, poses)
        marks = mark_pixels(self.scenario.world, self.vehicle, frame.pose)
        scores = score(
            bev.image, bev.valid, frame.truth_bev, frame.truth_mask, marks, self.vehicle.bev.m_per_px
        )
        found = scores.mark_errors_cm[np.isfinite(scores.mark_errors_cm)]
        true_yaw = rpy_deg_from_matrix(frame.pose.R_tractor_from_trailer)[2]
        self.rows.append(
            {
                "t_s": (frame.stamp_ns - self.scenario.config.start_stamp_ns) / NS_PER_S,
                "articulation_true_deg": true_yaw,
                "articulation_fused_deg": fused.yaw_rel_deg,
                "articulation_error_deg": math.degrees(
                    angle_between(fused.R_tractor_from_trailer, frame.pose.R_tractor_from_trailer)
                ),
                "bev_mae": scores.mae,
                "bev_coverage": scores.coverage,
                "mark_median_err_cm": float(np.median(found)) if found.size else math.nan,
                "status": fused.status,
            }
        )
        if (len(self.rows) - 1) % SAVE_EVERY_N_FRAMES == 0:
            side_by_side = np.concatenate([bev.image, frame.truth_bev], axis=1)
            cv2.imwrite(str(self.out / f"bev_{frame.index:04d}.png"), side_by_side)


def run(args: argparse.Namespace) -> int:
    if not args.duration > 0.0 or not args.fps > 0.0:
        raise ConfigError("--duration and --fps: expected positive numbers")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    vehicle = load_vehicle(SIM_VEHICLE_NAME)
    scenario = Scenario(
        ScenarioConfig(
            world=args.world,
            vehicle=vehicle,
            manoeuvre=args.manoeuvre,
            duration_s=args.duration,
            fps=args.fps,
        )
    )
    pipeline = _Pipeline(scenario, out)
    mcap_path = out / "drive.mcap"
    print(
        f"demo: {vehicle.name} on {args.world}, {args.manoeuvre}, {args.duration:g} s at {args.fps:g} fps "
        f"({scenario.frame_count} frames x {len(vehicle.cameras)} cameras) -> {mcap_path}"
    )
    try:
        stats = write_mcap(scenario, mcap_path, on_frame=pipeline.on_frame)
    finally:
        scenario.close()
        pipeline.renderer.close()
    rows = pipeline.rows
    summary = {
        "mcap": str(mcap_path),
        "frames": stats.frames,
        "sim_frames_per_s": round(stats.frames_per_s, 2),
        "articulation_error_deg_max": max(r["articulation_error_deg"] for r in rows),
        "bev_mae_median": float(np.median([r["bev_mae"] for r in rows])),
        "bev_coverage_median": float(np.median([r["bev_coverage"] for r in rows])),
        "mark_median_err_cm": float(np.nanmedian([r["mark_median_err_cm"] for r in rows])),
        "frames_scored": len(rows),
    }
    (out / "frames.json").write_text(json.dumps(rows, indent=1))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    for row in rows[:: max(len(rows) // 5, 1)]:
        print(
            f"  t={row['t_s']:5.1f} s  articulation true {row['articulation_true_deg']:6.2f} deg, fused "
            f"{row['articulation_fused_deg']:6.2f} deg  BEV MAE {row['bev_mae']:5.1f}, "
            f"marks {row['mark_median_err_cm']:5.1f} cm"
        )
    print("demo: " + json.dumps(summary))
    print(f"demo: BEV | ground truth side by side in {out}/bev_*.png; open {mcap_path} in Foxglove")
    return 0
