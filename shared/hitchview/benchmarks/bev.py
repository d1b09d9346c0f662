"""`hitchview bench bev`: the renderer against the seed's method on the same inputs.

Six 1920x1080 fisheye cameras (the wheel loader), a 1000x1000 px BEV, a new orientation every
frame (articulation sweeping +-35 degrees, both bodies' roll and pitch changing), seams, blending
and gain compensation on. The renderer's frames and the baseline's alternate in a few rounds over
the run.
"""

from __future__ import annotations

import json
import math
import resource
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import cv2
import numpy as np

from hitchview.bev.baseline import SeedBevRenderer
from hitchview.bev.poses import BodyPoses
from hitchview.bev.renderer import BevRenderer, BevSettings, opencv_thread_limit
from hitchview.config.vehicle import load_vehicle
from hitchview.testing import WHEEL_LOADER, marker_grid, raycast_plane_image, true_body_transforms

DEFAULT_FRAMES = 120
DEFAULT_BASELINE_FRAMES = 20
ARTICULATION_AMPLITUDE_DEG = 35.0
ROLL_AMPLITUDE_DEG = 4.0
PITCH_AMPLITUDE_DEG = 3.0
# The renderer's and the baseline's frames alternate in this many rounds.
BENCH_ROUNDS = 4
# Per-camera brightness differences so that gain compensation has work to do.
CAMERA_BRIGHTNESS = (1.0, 0.9, 1.12, 0.95, 1.05, 0.88)
# The host's speed at the renderer's core operation, printed beside the figures: the same code's fps
# has differed twofold between hosts of one 2-core machine kind, and within minutes on one host.
HOST_REFERENCE_SOURCE_PX = (480, 640)
HOST_REFERENCE_GRID_PX = 1000
HOST_REFERENCE_REPEATS = 15


@dataclass(frozen=True)
class BevBenchOptions:
    """What `bench bev` runs: frames of the renderer and of the seed's method, on which vehicle."""

    frames: int = DEFAULT_FRAMES
    baseline_frames: int = DEFAULT_BASELINE_FRAMES
    vehicle: Path = WHEEL_LOADER
    # Print the figures as one JSON object on the last line of stdout, the rest on stderr.
    json: bool = False


def orientation(k: int, frames: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """World roll/pitch/yaw (deg) of tractor and trailer at frame k: all changing every frame."""
    phase = 2.0 * math.pi * k / frames
    tractor = (ROLL_AMPLITUDE_DEG * math.sin(3 * phase), PITCH_AMPLITUDE_DEG * math.cos(2 * phase), 0.0)
    trailer = (
        -ROLL_AMPLITUDE_DEG * math.sin(2 * phase),
        PITCH_AMPLITUDE_DEG * math.sin(3 * phase),
        ARTICULATION_AMPLITUDE_DEG * math.sin(phase),
    )
    return tractor, trailer


def baseline_schedule(frames: int, baseline_frames: int, rounds: int) -> list[int]:
    """How many baseline frames follow each of the renderer's frames (frames entries).

    The two alternate in `rounds` rounds over the run, so that both see the machine alike, each
    in its steady state as on a vehicle: only a round's first frame starts with the caches full
    of the other's data.
    """
    rounds = max(min(rounds, frames, baseline_frames), 1)
    schedule = [0] * frames
    for r in range(rounds):
        last = (r + 1) * frames // rounds - 1
        schedule[last] = (r + 1) * baseline_frames // rounds - r * baseline_frames // rounds
    return schedule


def host_remap_ns_per_px(repeats: int = HOST_REFERENCE_REPEATS) -> float:
    """Median time per output pixel of a single-threaded bilinear 3-channel remap from an in-cache image.

    A fixed-point remap of a HOST_REFERENCE_GRID_PX square grid that enlarges a 640x480 image 1.6-2.1x,
    small enough to stay in cache; OpenCV's thread count is restored afterwards.
    """
    rng = np.random.default_rng(0)
    source = rng.integers(0, 256, (*HOST_REFERENCE_SOURCE_PX, 3), dtype=np.uint8)
    n = HOST_REFERENCE_GRID_PX
    rows, cols = np.mgrid[0:n, 0:n].astype(np.float32)
    scale = (np.array(HOST_REFERENCE_SOURCE_PX, np.float32) - 2.0) / n
    map1, map2 = cv2.convertMaps(cols * scale[1], rows * scale[0], cv2.CV_16SC2)
    seconds = []
    with opencv_thread_limit(1):
        for _ in range(max(repeats, 1)):
            t0 = time.perf_counter()
            cv2.remap(source, map1, map2, cv2.INTER_LINEAR)
            seconds.append(time.perf_counter() - t0)
    return float(np.median(seconds)) * 1e9 / (n * n)


def run_bench(options: BevBenchOptions, out: TextIO | None = None, err: TextIO | None = None) -> dict:
    """Runs the benchmark, prints its figures (to `out`, or to `err` with a JSON line on `out`;
    sys.stdout and sys.stderr by default) and returns them."""
    out = out or sys.stdout
    err = err or sys.stderr
    vehicle = load_vehicle(options.vehicle)
    log = err if options.json else out
    print(f"bench bev: {vehicle.name}, {len(vehicle.cameras)} cameras, preparing inputs ...", file=log)
    bodies = true_body_transforms(vehicle, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    scene = marker_grid(vehicle, 1.0, 0.2, 0.5)
    images = {}
    for k, cam in enumerate(vehicle.cameras):
        gain = CAMERA_BRIGHTNESS[k % len(CAMERA_BRIGHTNESS)]
        image = raycast_plane_image(vehicle, cam.id, bodies[cam.body], scene, supersample=1).image
        images[cam.id] = np.clip(image.astype(np.float32) * gain, 0, 255).astype(np.uint8)
    host_before_ns = host_remap_ns_per_px()
    renderer = BevRenderer(vehicle, BevSettings(plane_mode="tilted", gain_compensation=True))
    baseline = SeedBevRenderer(vehicle)
    frames = max(options.frames, 1)
    baseline_frames = max(options.baseline_frames, 1)
    schedule = baseline_schedule(frames, baseline_frames, BENCH_ROUNDS)
    times, cpu_times, base_times = [], [], []
    for k in range(frames):
        poses = BodyPoses.from_imu_rpy_deg(vehicle, *orientation(k, frames))
        t0, c0 = time.perf_counter(), time.process_time()
        renderer.render(images, poses)
        times.append(time.perf_counter() - t0)
        cpu_times.append(time.process_time() - c0)
        for _ in range(schedule[k]):
            t0 = time.perf_counter()
            baseline.render(images, poses)
            base_times.append(time.perf_counter() - t0)
    renderer.close()
    host_after_ns = host_remap_ns_per_px()
    fps = 1.0 / float(np.median(times))
    baseline_fps = 1.0 / float(np.median(base_times))
    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    cam0 = vehicle.cameras[0]
    figures = {
        "fps": round(fps, 1),
        "baseline_fps": round(baseline_fps, 2),
        "ratio": round(fps / baseline_fps, 1),
        "frames": frames,
        "bev_px": [vehicle.bev.width, vehicle.bev.height],
        "inputs": f"{len(images)}x{cam0.width}x{cam0.height} {cam0.model}",
        "peak_rss_mb": round(peak_rss_mb, 1),
    }
    print(
        f"renderer: median {1000 * np.median(times):.1f} ms/frame ({fps:.1f} fps, p90 "
        f"{1000 * np.percentile(times, 90):.1f} ms, CPU {1000 * np.median(cpu_times):.1f} ms on "
        f"{renderer.settings.worker_threads} worker threads) over {frames} frames\n"
        f"seed's method: median {1000 * np.median(base_times):.1f} ms/frame ({baseline_fps:.2f} fps) "
        f"over {len(base_times)} frames\nratio {fps / baseline_fps:.1f}x, peak RSS {peak_rss_mb:.0f} MB\n"
        f"host: bilinear remap {host_before_ns:.2f} ns/px before, {host_after_ns:.2f} ns/px after "
        f"(one thread, in cache; compare figures only between runs on hosts alike in this)",
        file=log,
    )
    if options.json:
        print(json.dumps(figures), file=out)
    return figures
