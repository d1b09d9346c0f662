"""`hitchview bench visual [--json]`: the visual articulation estimator against the simulator's truth.

Both shipped vehicles (the wheel loader at its 1920x1080 fisheye size, the simulated tractor-trailer
at its 480x480 pinholes) drive the `articulate` manoeuvre (+-35 deg about the hitch, 12 s period) in
the textured `parking` world and in the low-texture `bare` world. The side cameras' frames are
ray-cast, JPEG-encoded (quality 90, as the camera agents send them) and decoded by the estimator's
own rule (grey, at the decode scale it chose), then estimated in time order, so the temporal prior
works as it does live. Every method is measured on the same frames; the default is the headline.

Figures: over confident estimates, the yaw error (rms / max) against the true articulation;
valid_rate = confident estimates / frames; false_confident_rate = confident but more than
FALSE_CONFIDENT_DEG off, / frames; cpu_ms_per_estimate (decode + estimate, process CPU time) and
hz (estimates per wall-clock second, one after another, OpenCV limited to one thread as it shares
two cores with the stack). The last line of --json output is one JSON object.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

import cv2
import numpy as np

from hitchview.adapters.images import decode_image, encode_jpeg
from hitchview.config.vehicle import SIM_VEHICLE_NAME, WHEEL_LOADER_NAME, load_vehicle
from hitchview.core.vocabulary import MS_PER_S
from hitchview.geometry.rotations import rpy_deg_from_matrix, wrap_deg
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.visual.estimator import VisualEstimator, VisualEstimatorSettings
from hitchview.visual.pairs import METHODS, Method

TEXTURED_WORLD = "parking"
LOW_TEXTURE_WORLD = "bare"
MANOEUVRE = "articulate"
# One period of the articulate manoeuvre (its +-35 deg sweep), sampled at FRAMES_PER_S.
DURATION_S = 12.0
DEFAULT_FRAMES_PER_S = 3.0
JPEG_QUALITY = 90
FALSE_CONFIDENT_DEG = 2.0
SEED = 3


@dataclass(frozen=True)
class VisualBenchOptions:
    frames_per_s: float = DEFAULT_FRAMES_PER_S
    methods: tuple[Method, ...] = METHODS
    default_method: Method = VisualEstimatorSettings().method
    vehicles: tuple[str, ...] = (WHEEL_LOADER_NAME, SIM_VEHICLE_NAME)
    as_json: bool = False


@dataclass
class _Frames:
    truth_yaw_deg: list[float] = field(default_factory=list)
    stamps_ns: list[int] = field(default_factory=list)
    jpegs: list[dict[str, bytes]] = field(default_factory=list)


@dataclass(frozen=True)
class RunFigures:
    frames: int
    confident: int
    false_confident: int
    errors_deg: tuple[float, ...]
    cpu_ms: float
    wall_ms: float

    @property
    def rms_yaw_deg(self) -> float:
        return float(np.sqrt(np.mean(np.square(self.errors_deg)))) if self.errors_deg else math.nan

    @property
    def max_yaw_deg(self) -> float:
        return float(np.max(np.abs(self.errors_deg))) if self.errors_deg else math.nan

    def summary(self) -> dict[str, Any]:
        return {
            "rms_yaw_deg": _r(self.rms_yaw_deg),
            "max_yaw_deg": _r(self.max_yaw_deg),
            "valid_rate": round(self.confident / self.frames, 3),
            "false_confident_rate": round(self.false_confident / self.frames, 3),
            "cpu_ms_per_estimate": round(self.cpu_ms, 1),
            "hz": round(MS_PER_S / self.wall_ms, 1),
        }


def _r(value: float) -> float | None:
    return round(value, 3) if math.isfinite(value) else None


def render_frames(vehicle_name: str, world: str, frames_per_s: float) -> _Frames:
    """The pair cameras' JPEG frames and the true articulation yaw over one articulate period."""
    vehicle = load_vehicle(vehicle_name)
    config = ScenarioConfig(
        world=world, vehicle=vehicle, manoeuvre=MANOEUVRE, duration_s=DURATION_S, fps=frames_per_s, seed=SEED
    )
    scenario = Scenario(config)
    cameras = {cam for pair in vehicle.visual_pairs for cam in (pair.tractor_camera, pair.trailer_camera)}
    out = _Frames()
    try:
        for index in range(scenario.frame_count):
            stamp_ns = scenario.stamp_ns(index)
            pose = scenario.pose_at_ns(stamp_ns)
            images = scenario.raycaster.render(pose)
            out.truth_yaw_deg.append(rpy_deg_from_matrix(pose.R_tractor_from_trailer)[2])
            out.stamps_ns.append(stamp_ns)
            out.jpegs.append({cam: encode_jpeg(images[cam], JPEG_QUALITY) for cam in sorted(cameras)})
    finally:
        scenario.close()
    return out


def run_estimator(vehicle_name: str, frames: _Frames, method: Method) -> RunFigures:
    """Decode + estimate every frame in order with a fresh estimator of `method`."""
    estimator = VisualEstimator(load_vehicle(vehicle_name), VisualEstimatorSettings(method=method))
    scales = {cam: estimator.decode_scale(cam) for cam in estimator.camera_ids}
    errors: list[float] = []
    confident = false_confident = 0
    cpu_s = wall_s = 0.0
    for truth_deg, stamp_ns, jpegs in zip(frames.truth_yaw_deg, frames.stamps_ns, frames.jpegs, strict=True):
        cpu0, wall0 = time.process_time(), time.perf_counter()
        images = {cam: decode_image(data, scales[cam], grey=True) for cam, data in jpegs.items()}
        estimate = estimator.estimate(images, stamp_ns)
        cpu_s += time.process_time() - cpu0
        wall_s += time.perf_counter() - wall0
        if estimate.confident:
            confident += 1
            error = wrap_deg(estimate.rpy_deg[2] - truth_deg)
            errors.append(error)
            false_confident += abs(error) > FALSE_CONFIDENT_DEG
    n = len(frames.stamps_ns)
    return RunFigures(
        n, confident, false_confident, tuple(errors), MS_PER_S * cpu_s / n, MS_PER_S * wall_s / n
    )


def _pooled(runs: list[RunFigures]) -> RunFigures:
    frames = sum(r.frames for r in runs)
    return RunFigures(
        frames,
        sum(r.confident for r in runs),
        sum(r.false_confident for r in runs),
        tuple(e for r in runs for e in r.errors_deg),
        sum(r.cpu_ms * r.frames for r in runs) / frames,
        sum(r.wall_ms * r.frames for r in runs) / frames,
    )


def run_bench(options: VisualBenchOptions, log: TextIO = sys.stderr) -> dict[str, Any]:
    previous_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        per_vehicle: dict[str, Any] = {}
        textured: dict[Method, list[RunFigures]] = {m: [] for m in options.methods}
        bare: list[RunFigures] = []
        headline_textured: list[RunFigures] = []
        for vehicle_name in options.vehicles:
            entry: dict[str, Any] = {}
            for world in (TEXTURED_WORLD, LOW_TEXTURE_WORLD):
                t0 = time.perf_counter()
                frames = render_frames(vehicle_name, world, options.frames_per_s)
                print(
                    f"{vehicle_name} {world}: {len(frames.stamps_ns)} frames rendered "
                    f"in {time.perf_counter() - t0:.1f} s",
                    file=log,
                )
                methods = options.methods if world == TEXTURED_WORLD else (options.default_method,)
                for method in methods:
                    figures = run_estimator(vehicle_name, frames, method)
                    entry.setdefault(world, {})[method] = figures.summary()
                    print(f"  {method:10s} {json.dumps(figures.summary())}", file=log)
                    if world == TEXTURED_WORLD:
                        textured[method].append(figures)
                        if method == options.default_method:
                            headline_textured.append(figures)
                    else:
                        bare.append(figures)
            per_vehicle[vehicle_name] = entry
        pooled = _pooled(headline_textured)
        wheel_loader = (
            per_vehicle.get(WHEEL_LOADER_NAME, {}).get(TEXTURED_WORLD, {}).get(options.default_method, {})
        )
        return {
            "rms_yaw_deg": _r(pooled.rms_yaw_deg),
            "max_yaw_deg": _r(pooled.max_yaw_deg),
            "valid_rate": round(min(r.confident / r.frames for r in headline_textured), 3),
            "false_confident_rate": round(_pooled(bare).false_confident / _pooled(bare).frames, 3),
            "hz": wheel_loader.get("hz"),
            "cpu_ms_per_estimate": wheel_loader.get("cpu_ms_per_estimate"),
            "method": options.default_method,
            "methods": {m: _pooled(runs).summary() for m, runs in textured.items() if runs},
            "per_vehicle": per_vehicle,
            "frames_per_vehicle": len(frames.stamps_ns),
            "stamp_step_s": round(1.0 / options.frames_per_s, 3),
            "opencv_threads": 1,
        }
    finally:
        cv2.setNumThreads(previous_threads)


def main(options: VisualBenchOptions) -> int:
    figures = run_bench(options)
    if options.as_json:
        print(json.dumps(figures))
    else:
        print(
            f"visual estimator ({figures['method']}): rms {figures['rms_yaw_deg']} deg, "
            f"max {figures['max_yaw_deg']} deg, valid {figures['valid_rate']}, "
            f"false-confident (low texture) {figures['false_confident_rate']}, "
            f"{figures['hz']} Hz at {figures['cpu_ms_per_estimate']} ms CPU per estimate (wheel loader)"
        )
    return 0
