"""`hitchview bench bev`: the renderer against the seed's method on the same inputs.

Six 1920x1080 fisheye cameras (the wheel loader), a 1000x1000 px BEV, seams, blending and gain
compensation on. The orientation sweep moves every body angle by a fixed step each frame (so every
camera moves past the reuse threshold every frame, whatever the number of frames), the trailer
tilting relative to the tractor. Measured in one run: each plane mode on the same sweep against
the seed's method in that mode (their frames alternate in a few rounds, and each mode's ratio is
taken against the seed's frames of its own rounds: the host's speed drifts by up to 2x within
minutes), a floor (a renderer holding poses of the sweep still, every table reused: what a rigid
vehicle's surround view costs; its frames alternate with the headline mode's sweep), and the frame
cost with decoding six JPEG frames at full scale and at the decode scales the renderer chose.
"""

from __future__ import annotations

import functools
import json
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.adapters.images import decode_image, encode_jpeg
from hitchview.benchmarks.host import cpu_times, steal_share
from hitchview.bev.baseline import SeedBevRenderer
from hitchview.bev.poses import PLANE_MODES, PlaneMode
from hitchview.bev.renderer import BevRenderer, BevSettings, opencv_thread_limit
from hitchview.config.vehicle import WHEEL_LOADER_NAME, VehicleConfig, load_vehicle
from hitchview.core.poses import BodyPoses
from hitchview.core.vocabulary import MS_PER_S
from hitchview.sim.plane_scenes import marker_grid, raycast_plane_image, true_body_transforms

DEFAULT_FRAMES = 120
DEFAULT_BASELINE_FRAMES = 20
# The sweep: each angle moves by its step (deg per frame) back and forth within its amplitude
# (a whole number of steps, so that no frame repeats a pose at the turns). The trailer's roll and
# pitch differ from the tractor's: it tilts relative to it.
ARTICULATION_STEP_DEG, ARTICULATION_AMPLITUDE_DEG = 0.5, 35.0
TRACTOR_ROLL_STEP_DEG, TRACTOR_PITCH_STEP_DEG = 0.1, 0.075
TRAILER_ROLL_STEP_DEG, TRAILER_PITCH_STEP_DEG = 0.125, 0.1
ROLL_AMPLITUDE_DEG = 4.0
PITCH_AMPLITUDE_DEG = 3.0
# The floor holds this many poses of the sweep, each for an equal share of the frames.
FLOOR_POSES = 4
# The renderer's and the baseline's frames alternate in this many rounds.
BENCH_ROUNDS = 4
# Per-camera brightness differences so that gain compensation has work to do.
CAMERA_BRIGHTNESS = (1.0, 0.9, 1.12, 0.95, 1.05, 0.88)
JPEG_QUALITY = 90
# Frames of the decoding measurement: this fraction of --frames, at each decode setting.
DECODE_FRAMES_FRACTION = 0.25
# Every camera decoded at this scale too, reported on stderr beside the chosen scales.
COMPARISON_SCALE = 2
# The host's speed at the renderer's core operation, printed beside the figures: the same code's fps
# has differed twofold between hosts of one 2-core machine kind, and within minutes on one host.
HOST_REFERENCE_SOURCE_PX = (480, 640)
HOST_REFERENCE_GRID_PX = 1000
HOST_REFERENCE_REPEATS = 15


@dataclass(frozen=True)
class BevBenchOptions:
    """What `bench bev` runs: frames of the renderer and of the seed's method per plane mode,
    which vehicle, and which plane mode gives the headline figures."""

    frames: int = DEFAULT_FRAMES
    baseline_frames: int = DEFAULT_BASELINE_FRAMES
    # A shipped vehicle's name or a path (`resolve_vehicle`).
    vehicle: str | Path = WHEEL_LOADER_NAME
    plane: PlaneMode = "tilted"
    # Print the figures as one JSON object on the last line of stdout, the rest on stderr.
    json: bool = False

    def __post_init__(self) -> None:
        if self.plane not in PLANE_MODES:
            raise ValueError(f"plane: expected one of {PLANE_MODES}, got {self.plane!r}")


def _triangle(k: int, step_deg: float, amplitude_deg: float) -> float:
    """0 at k = 0, then +-step_deg per frame, back and forth within +-amplitude_deg."""
    period = 4.0 * amplitude_deg
    return amplitude_deg - abs((k * step_deg + amplitude_deg) % period - 0.5 * period)


def orientation(k: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """World roll/pitch/yaw (deg) of tractor and trailer at frame k: every angle moves each frame."""
    tractor = (
        _triangle(k, TRACTOR_ROLL_STEP_DEG, ROLL_AMPLITUDE_DEG),
        _triangle(k, TRACTOR_PITCH_STEP_DEG, PITCH_AMPLITUDE_DEG),
        0.0,
    )
    trailer = (
        -_triangle(k, TRAILER_ROLL_STEP_DEG, ROLL_AMPLITUDE_DEG),
        _triangle(k, TRAILER_PITCH_STEP_DEG, PITCH_AMPLITUDE_DEG),
        _triangle(k, ARTICULATION_STEP_DEG, ARTICULATION_AMPLITUDE_DEG),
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


def _tables_built(renderer: BevRenderer) -> list[int]:
    """How many times each camera's remap tables (its region's and its fallback's) were made."""
    return [s.primary.built + s.fallback.built for s in renderer._cameras]


def _reused(before: list[int], after: list[int], renderer: BevRenderer) -> int:
    """Tables of a frame that were kept, not made: cameras that have tables and made none."""
    had = [s.primary.strips is not None or s.fallback.strips is not None for s in renderer._cameras]
    return sum(1 for b, a, h in zip(before, after, had, strict=True) if h and a == b)


@dataclass
class _Timed:
    seconds: list[float]
    cpu_seconds: list[float]

    @property
    def median_ms(self) -> float:
        return MS_PER_S * float(np.median(self.seconds))

    @property
    def p90_ms(self) -> float:
        return MS_PER_S * float(np.percentile(self.seconds, 90))

    @property
    def fps(self) -> float:
        return MS_PER_S / self.median_ms

    @property
    def cpu_median_ms(self) -> float:
        """Median CPU time of the process (all its threads) over the frames."""
        return MS_PER_S * float(np.median(self.cpu_seconds))

    @property
    def cores_used(self) -> float:
        """CPU time over wall time, summed over the frames: how many cores the work kept busy."""
        return sum(self.cpu_seconds) / sum(self.seconds)


def _timed(work: Callable[[], Any], into: _Timed) -> None:
    t0, c0 = time.perf_counter(), time.process_time()
    work()
    into.seconds.append(time.perf_counter() - t0)
    into.cpu_seconds.append(time.process_time() - c0)


def _bench_images(vehicle: VehicleConfig) -> dict[str, NDArray[np.uint8]]:
    """Ray-cast frames of a marker field on level ground, each camera a little brighter or darker."""
    bodies = true_body_transforms(vehicle, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    scene = marker_grid(vehicle, 1.0, 0.2, 0.5)
    images = {}
    for k, cam in enumerate(vehicle.cameras):
        gain = CAMERA_BRIGHTNESS[k % len(CAMERA_BRIGHTNESS)]
        image = raycast_plane_image(vehicle, cam.id, bodies[cam.body], scene, supersample=1).image
        images[cam.id] = np.clip(image.astype(np.float32) * gain, 0, 255).astype(np.uint8)
    return images


def run_bench(options: BevBenchOptions, out: TextIO | None = None, err: TextIO | None = None) -> dict:
    """Runs the benchmark, prints its figures (to `out`, or to `err` with a JSON line on `out`;
    sys.stdout and sys.stderr by default) and returns them."""
    out = out or sys.stdout
    err = err or sys.stderr
    vehicle = load_vehicle(options.vehicle)
    log = err if options.json else out
    print(f"bench bev: {vehicle.name}, {len(vehicle.cameras)} cameras, preparing inputs ...", file=log)
    images = _bench_images(vehicle)
    jpegs = {cam_id: encode_jpeg(image, JPEG_QUALITY) for cam_id, image in images.items()}
    host_before_ns = host_remap_ns_per_px()
    times_before = cpu_times()
    frames = max(options.frames, 1)
    modes = [options.plane, *(m for m in PLANE_MODES if m != options.plane)]
    # The seed's method in each mode too.
    baseline = SeedBevRenderer(vehicle)
    base: dict[str, _Timed] = {}
    timed: dict[str, _Timed] = {}
    reused = 0
    # The floor: another renderer holding each of FLOOR_POSES poses of the headline sweep still for
    # a share of its frames (the first frame at a pose makes its tables and is not timed), so that
    # it renders what the sweep renders with every table reused. Its frames alternate with the
    # sweep's, so that both see the host in the same state (it changes within minutes).
    floor = _Timed([], [])
    floor_reused = 0
    floor_renderer = BevRenderer(vehicle, BevSettings(plane_mode=options.plane))
    floor_pose: int | None = None

    def floor_frame(f: int) -> None:
        nonlocal floor_pose, floor_reused
        n = f * FLOOR_POSES // frames
        poses = BodyPoses.from_imu_rpy_deg(vehicle, *orientation(n * frames // FLOOR_POSES))
        if n != floor_pose:
            floor_renderer.render(images, poses)
            floor_pose = n
        before = _tables_built(floor_renderer)
        _timed(functools.partial(floor_renderer.render, images, poses), floor)
        floor_reused += _reused(before, _tables_built(floor_renderer), floor_renderer)

    with floor_renderer:
        for mode in modes:
            # The seed's frames alternate with the renderer's in BENCH_ROUNDS rounds in every mode,
            # each round long enough to reach the steady state (short rounds run cold: measured).
            schedule = baseline_schedule(frames, max(options.baseline_frames, 1), BENCH_ROUNDS)
            timed[mode], base[mode] = _Timed([], []), _Timed([], [])
            with BevRenderer(vehicle, BevSettings(plane_mode=mode)) as renderer:
                # One frame before the sweep makes the one-off tables (plane tables, views).
                renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, *orientation(-1)))
                for f in range(frames):
                    poses = BodyPoses.from_imu_rpy_deg(vehicle, *orientation(f))
                    before = _tables_built(renderer)
                    _timed(functools.partial(renderer.render, images, poses), timed[mode])
                    reused += _reused(before, _tables_built(renderer), renderer)
                    if mode == options.plane:
                        floor_frame(f)
                    for _ in range(schedule[f]):
                        _timed(functools.partial(baseline.render, images, poses, mode), base[mode])
    headline = timed[options.plane]
    # The decoding measurement's poses continue the sweep.
    k = frames
    # Decoding six JPEG frames, at full scale and at the renderer's decode scales, plus the render;
    # on stderr only, for comparison, everything at COMPARISON_SCALE whatever the rule says.
    decode_frames = max(round(frames * DECODE_FRAMES_FRACTION), 1)
    settings_cycle = ("full", "chosen", "comparison")
    with_decode = {name: _Timed([], []) for name in settings_cycle}
    decode_only = {name: _Timed([], []) for name in settings_cycle}
    with BevRenderer(vehicle, BevSettings(plane_mode=options.plane)) as renderer:
        scales = renderer.decode_scales
        scale_sets = {
            "full": dict.fromkeys(jpegs, 1),
            "chosen": scales,
            "comparison": dict.fromkeys(jpegs, COMPARISON_SCALE),
        }
        renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, *orientation(k - 1)))
        for f in range(len(settings_cycle) * decode_frames):
            poses = BodyPoses.from_imu_rpy_deg(vehicle, *orientation(k))
            k += 1
            name = settings_cycle[f % len(settings_cycle)]
            by_camera, decode_times = scale_sets[name], decode_only[name]

            def decode_and_render(
                by_camera: dict[str, int] = by_camera, poses: BodyPoses = poses, into: _Timed = decode_times
            ) -> None:
                t0 = time.perf_counter()
                decoded = {cam_id: decode_image(data, by_camera[cam_id]) for cam_id, data in jpegs.items()}
                into.seconds.append(time.perf_counter() - t0)
                renderer.render(decoded, poses)

            _timed(decode_and_render, with_decode[name])
    with_full, with_scaled = with_decode["full"], with_decode["chosen"]
    decode_full, decode_scaled = decode_only["full"], decode_only["chosen"]
    host_after_ns = host_remap_ns_per_px()
    stolen = steal_share(times_before, cpu_times())
    baseline_fps = base[options.plane].fps
    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    cam0 = vehicle.cameras[0]
    figures = {
        "fps": round(headline.fps, 1),
        "baseline_fps": round(baseline_fps, 2),
        "ratio": round(headline.fps / baseline_fps, 1),
        "median_ms": round(headline.median_ms, 2),
        "p90_ms": round(headline.p90_ms, 2),
        "reused_tables": reused,
        "floor_fps": round(floor.fps, 1),
        "efficiency": round(headline.fps / floor.fps, 2),
        "modes": {
            mode: {
                "fps": round(timed[mode].fps, 1),
                "ratio": round(timed[mode].fps / base[mode].fps, 1),
                "baseline_fps": round(base[mode].fps, 2),
            }
            for mode in PLANE_MODES
        },
        "decode": {
            "full_ms": round(with_full.median_ms, 2),
            "scaled_ms": round(with_scaled.median_ms, 2),
            "scale_by_camera": scales,
            "fps_with_decode": round(with_scaled.fps, 1),
        },
        "frames": frames,
        "bev_px": [vehicle.bev.width, vehicle.bev.height],
        "inputs": f"{len(images)}x{cam0.width}x{cam0.height} {cam0.model}",
        "peak_rss_mb": round(peak_rss_mb, 1),
    }
    jpeg_kb = sum(len(data) for data in jpegs.values()) / len(jpegs) / 1024.0
    lines = [
        f"renderer ({mode}): median {timed[mode].median_ms:.1f} ms/frame ({timed[mode].fps:.1f} fps, p90 "
        f"{timed[mode].p90_ms:.1f} ms, CPU {timed[mode].cpu_median_ms:.1f} ms on "
        f"{BevSettings().worker_threads} worker threads) over {frames} frames, ratio "
        f"{timed[mode].fps / base[mode].fps:.1f}x against the seed's method beside it (median "
        f"{base[mode].median_ms:.1f} ms/frame, {base[mode].fps:.2f} fps, CPU {base[mode].cpu_median_ms:.1f} "
        f"ms, over {len(base[mode].seconds)} frames); CPU per frame "
        f"{base[mode].cpu_median_ms / timed[mode].cpu_median_ms:.1f}x less than the seed's, cores used "
        f"{timed[mode].cores_used:.2f} against its {base[mode].cores_used:.2f}"
        for mode in modes
    ]
    lines += [
        f"tables reused on the sweep: {reused} (of {len(modes) * frames} frames x "
        f"{len(vehicle.cameras)} cameras)",
        f"floor ({options.plane}, {FLOOR_POSES} poses held): median {floor.median_ms:.1f} ms/frame "
        f"({floor.fps:.1f} fps), {floor_reused} tables reused; efficiency {headline.fps / floor.fps:.2f}",
        f"decode six JPEG q{JPEG_QUALITY} frames ({jpeg_kb:.0f} kB each): full scale "
        f"{decode_full.median_ms:.1f} ms, at scales {scales} {decode_scaled.median_ms:.1f} ms; "
        f"with the render {with_full.median_ms:.1f} / {with_scaled.median_ms:.1f} ms over "
        f"{decode_frames} frames each; for comparison, all at 1/{COMPARISON_SCALE}: decode "
        f"{decode_only['comparison'].median_ms:.1f} ms, with the render "
        f"{with_decode['comparison'].median_ms:.1f} ms",
        f"peak RSS {peak_rss_mb:.0f} MB",
        f"host: bilinear remap {host_before_ns:.2f} ns/px before, {host_after_ns:.2f} ns/px after "
        f"(one thread, in cache; compare figures only between runs on hosts alike in this); "
        + (
            "CPU time taken by the hypervisor (steal): unknown"
            if stolen is None
            else f"CPU time taken by the hypervisor (steal): {100.0 * stolen:.0f} % of the run"
        ),
    ]
    print("\n".join(lines), file=log)
    if options.json:
        print(json.dumps(figures), file=out)
    return figures
