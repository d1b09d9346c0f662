"""`hitchview bench sim`: live ray-cast camera rendering speed of the simulator.

All cameras of the simulated tractor-trailer (six 480x480 pinholes by default) rendered frame after
frame while the vehicle drives a figure of eight, on each world. Only the camera rendering is timed
(not the ground-truth BEV, not the pose on the terrain): that is what limits a live simulation.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass

import numpy as np

from hitchview.config.vehicle import load_vehicle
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


@dataclass(frozen=True)
class SimBenchOptions:
    """frames: timed frames per world; worlds: empty for all; size_px: camera (width, height)."""

    vehicle: str
    frames: int = DEFAULT_FRAMES
    worlds: tuple[str, ...] = ()
    size_px: tuple[int, int] = DEFAULT_SIZE
    threads: int = 2
    json: bool = False


def frame_times_s(world: str, options: SimBenchOptions) -> list[float]:
    """Seconds to render all cameras, per timed frame, of the figure-of-eight scenario on `world`."""
    frames = max(options.frames, 1)
    config = ScenarioConfig(
        world=world,
        vehicle=load_vehicle(options.vehicle),
        manoeuvre=MANOEUVRE,
        duration_s=(frames + WARMUP_FRAMES) * FRAME_INTERVAL_S,
        fps=1.0 / FRAME_INTERVAL_S,
        size=options.size_px,
        threads=options.threads,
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


def main(options: SimBenchOptions) -> int:
    """Time the ray caster on each world, print the figures (and the JSON line); exit status."""
    log = sys.stderr if options.json else sys.stdout
    worlds = options.worlds or WORLD_NAMES
    width, height = options.size_px
    cameras = len(load_vehicle(options.vehicle).cameras)
    print(f"bench sim: {cameras} cameras at {width}x{height}, {MANOEUVRE}, {options.frames} frames", file=log)
    figures: dict[str, dict[str, float]] = {}
    for world in worlds:
        times = frame_times_s(world, options)
        median_s = float(np.median(times))
        figures[world] = {"fps": round(1.0 / median_s, 2), "ms_per_frame": round(1000.0 * median_s, 1)}
        print(
            f"{world}: median {1000 * median_s:.1f} ms/frame ({1.0 / median_s:.1f} fps), "
            f"p90 {1000 * np.percentile(times, 90):.1f} ms, over {len(times)} frames",
            file=log,
        )
    min_fps = min(v["fps"] for v in figures.values())
    print(f"slowest world: {min_fps:.1f} fps", file=log)
    if options.json:
        result = {"worlds": figures, "cameras": cameras, "size": [width, height], "min_fps": min_fps}
        print(json.dumps(result))
    return 0
