"""`hitchview bench sim`: live ray-cast camera rendering speed of the simulator.

All cameras of the simulated tractor-trailer (six 480x480 pinholes by default) rendered frame after
frame while the vehicle drives a figure of eight, on each world. Only the camera rendering is timed
(not the ground-truth BEV, not the pose on the terrain): that is what limits a live simulation.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from hitchview.config.vehicle import SIM_VEHICLE_NAME, load_vehicle
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.sim.worlds import WORLD_NAMES

DEFAULT_FRAMES = 30
DEFAULT_SIZE = (480, 480)
MANOEUVRE = "figure8"
# Frames are this far apart in scenario time: the vehicle moves ~0.3 m and turns a few degrees
# between frames, as at a 10 Hz camera rate.
FRAME_INTERVAL_S = 0.1
# Frames rendered (and not timed) before the timed ones: first-touch page faults and thread pool start.
WARMUP_FRAMES = 1


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected WxH, e.g. 480x480") from exc
    if width <= 0 or height <= 0:
        raise argparse.ArgumentTypeError(f"size {text!r}: width and height must be positive")
    return width, height


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sim", help="live ray-cast camera rendering speed")
    parser.add_argument("--frames", type=int, default=DEFAULT_FRAMES, help="timed frames per world")
    parser.add_argument(
        "--world", choices=WORLD_NAMES, action="append", help="world to render (repeatable; default: all)"
    )
    parser.add_argument("--size", type=_size, default=DEFAULT_SIZE, help="camera image size WxH")
    parser.add_argument(
        "--vehicle", default=SIM_VEHICLE_NAME, help="vehicle file: a path or a shipped vehicle's name"
    )
    parser.add_argument("--threads", type=int, default=2, help="render threads")
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of figures")
    parser.set_defaults(func=run)


def frame_times_s(world: str, args: argparse.Namespace) -> list[float]:
    """Seconds to render all cameras, per timed frame, of the figure-of-eight scenario on `world`."""
    frames = max(args.frames, 1)
    config = ScenarioConfig(
        world=world,
        vehicle=load_vehicle(args.vehicle),
        manoeuvre=MANOEUVRE,
        duration_s=(frames + WARMUP_FRAMES) * FRAME_INTERVAL_S,
        fps=1.0 / FRAME_INTERVAL_S,
        size=tuple(args.size),
        threads=args.threads,
    )
    scenario = Scenario(config)
    times = []
    try:
        for index in range(frames + WARMUP_FRAMES):
            pose = scenario.pose_at_ns(scenario.stamp_ns(index))
            t0 = time.perf_counter()
            scenario.raycaster.render(pose)
            if index >= WARMUP_FRAMES:
                times.append(time.perf_counter() - t0)
    finally:
        scenario.close()
    return times


def run(args: argparse.Namespace) -> int:
    log = sys.stderr if args.json else sys.stdout
    worlds = args.world or list(WORLD_NAMES)
    width, height = args.size
    cameras = len(load_vehicle(args.vehicle).cameras)
    print(f"bench sim: {cameras} cameras at {width}x{height}, {MANOEUVRE}, {args.frames} frames", file=log)
    figures: dict[str, dict[str, float]] = {}
    for world in worlds:
        times = frame_times_s(world, args)
        median_s = float(np.median(times))
        figures[world] = {"fps": round(1.0 / median_s, 2), "ms_per_frame": round(1000.0 * median_s, 1)}
        print(
            f"{world}: median {1000 * median_s:.1f} ms/frame ({1.0 / median_s:.1f} fps), "
            f"p90 {1000 * np.percentile(times, 90):.1f} ms, over {len(times)} frames",
            file=log,
        )
    min_fps = min(v["fps"] for v in figures.values())
    print(f"slowest world: {min_fps:.1f} fps", file=log)
    if args.json:
        result = {"worlds": figures, "cameras": cameras, "size": [width, height], "min_fps": min_fps}
        print(json.dumps(result))
    return 0
