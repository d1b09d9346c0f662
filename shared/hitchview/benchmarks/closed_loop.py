"""The closed loop of `hitchview bench fusion`: the real visual estimator on rendered frames, fused.

A simulated drive of the sim tractor-trailer (default 5 minutes) in the textured `parking` world:
two loops of the figure-8, one articulation sweep standing still, and again (`figure8_articulate`),
starting at 20 deg of articulation. Its two IMUs send real J1939 frames (decoded back); the trailer's
yaw drifts 0.5 deg/min. The side cameras are ray-cast at the estimator's rate, JPEG-encoded (quality
90, as the camera agents send them), decoded by the estimator's rule and estimated in time order;
each estimate reaches the filter when it would live: capture stamp + the estimate's own wall time +
a transport latency. The filter starts from the first confident estimate (it cannot know the start
articulation otherwise); the IMU-only run beside it starts straight, as it must.

Figures after the first minute, against the simulator's truth: fused yaw error (rms / max), the time
after which the bias estimate stays within BIAS_SETTLE_TOLERANCE_DEG of the true yaw-reference
offset, the rate of visual estimates delivered, and the estimator's own error and valid rate.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from hitchview.adapters.images import decode_image, encode_jpeg
from hitchview.benchmarks.filter_run import BIAS_SETTLE_TOLERANCE_DEG, EVALUATION_START_S, run_filter
from hitchview.can.j1939 import ImuDecoder, ImuMount
from hitchview.config.vehicle import SIM_VEHICLE_NAME, load_vehicle
from hitchview.core.samples import VisualMeasurement
from hitchview.core.vocabulary import NS_PER_S
from hitchview.fusion.filter import FusionConfig, FusionOutput
from hitchview.geometry.rotations import rpy_deg_from_matrix, wrap_deg
from hitchview.sim.raycast import VehicleRaycaster
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.visual.estimator import VisualEstimator

JPEG_QUALITY = 90
S_PER_MIN = 60.0
# Outputs of the filter scored against the truth: every n-th (20 Hz IMU pairs; truth costs a terrain fit).
SCORE_EVERY_NTH_OUTPUT = 2


@dataclass(frozen=True)
class ClosedLoopScenario:
    """The drive (angles deg, times s, rates Hz)."""

    vehicle: str = SIM_VEHICLE_NAME
    world: str = "parking"
    manoeuvre: str = "figure8_articulate"
    duration_s: float = 300.0
    start_articulation_deg: float = 20.0
    trailer_drift_deg_per_min: float = 0.5
    visual_rate_hz: float = 5.0
    # Frames to the estimator and its estimate to the filter, over Zenoh on one host.
    transport_latency_s: float = 0.05
    seed: int = 5
    # Errors are scored from here on (the first minute: the filter's start-up).
    evaluation_start_s: float = EVALUATION_START_S


def run_closed_loop(scenario: ClosedLoopScenario, log: TextIO = sys.stderr) -> dict[str, float]:
    """Simulate, estimate, fuse and score the drive (see the module docstring)."""
    vehicle = load_vehicle(scenario.vehicle)
    sim = Scenario(
        ScenarioConfig(
            world=scenario.world,
            vehicle=vehicle,
            manoeuvre=scenario.manoeuvre,
            duration_s=scenario.duration_s,
            fps=scenario.visual_rate_hz,
            seed=scenario.seed,
            start_articulation_deg=scenario.start_articulation_deg,
            imu_yaw_drift_deg_per_min={"trailer": scenario.trailer_drift_deg_per_min},
        )
    )
    frames = sim.can_frames()
    decoder = ImuDecoder(
        {imu.source_address: ImuMount(imu.body, imu.R_body_from_imu) for imu in vehicle.imus}
    )
    samples = list(decoder.samples(frames))
    tractor_imu, trailer_imu = (
        next(imu for imu in sim.sampled_imus if imu.config.body == body) for body in ("tractor", "trailer")
    )
    estimator = VisualEstimator(vehicle)
    # Only the paired cameras are rendered: the others do not reach the estimator.
    paired = vehicle.model_copy(
        update={"cameras": tuple(vehicle.camera(cam) for cam in estimator.camera_ids)}
    )
    raycaster = VehicleRaycaster(sim.world, paired)
    scales = {cam: estimator.decode_scale(cam) for cam in estimator.camera_ids}
    visuals: list[tuple[int, VisualMeasurement]] = []
    visual_errors: list[float] = []
    render_s = estimate_s = 0.0
    latency_ns = round(scenario.transport_latency_s * NS_PER_S)
    try:
        for index in range(sim.frame_count):
            stamp_ns = sim.stamp_ns(index)
            t0 = time.perf_counter()
            pose = sim.pose_at_ns(stamp_ns)
            jpegs = {cam: encode_jpeg(image, JPEG_QUALITY) for cam, image in raycaster.render(pose).items()}
            t1 = time.perf_counter()
            images = {cam: decode_image(data, scales[cam], grey=True) for cam, data in jpegs.items()}
            estimate = estimator.estimate(images, stamp_ns)
            elapsed_s = time.perf_counter() - t1
            render_s += t1 - t0
            estimate_s += elapsed_s
            measurement = estimate.measurement()
            if measurement is not None and estimate.confident:
                visuals.append((stamp_ns + round(elapsed_s * NS_PER_S) + latency_ns, measurement))
                truth_deg = rpy_deg_from_matrix(pose.R_tractor_from_trailer)[2]
                visual_errors.append(wrap_deg(estimate.rpy_deg[2] - truth_deg))
            if index % round(10 * scenario.visual_rate_hz) == 0:
                print(f"closed loop: {index}/{sim.frame_count} frames", file=log, flush=True)
    finally:
        raycaster.close()
        sim.close()
    visuals.sort(key=lambda delivered: delivered[0])
    fused = run_filter(samples, visuals, FusionConfig(init_yaw_from_visual=True))
    imu_only = run_filter(samples, [], FusionConfig())
    errors = _yaw_errors(sim, fused.outputs, scenario.evaluation_start_s)
    errors_imu_only = _yaw_errors(sim, imu_only.outputs, scenario.evaluation_start_s)
    start_ns = sim.config.start_stamp_ns
    settle_ns = start_ns
    for out in fused.outputs:
        true_bias = wrap_deg(
            trailer_imu.yaw_error_deg(out.stamp_ns) - tractor_imu.yaw_error_deg(out.stamp_ns)
        )
        if abs(wrap_deg(out.yaw_bias_deg - true_bias)) > BIAS_SETTLE_TOLERANCE_DEG:
            settle_ns = out.stamp_ns
    settled = not fused.outputs or settle_ns != fused.outputs[-1].stamp_ns
    n_frames = sim.frame_count
    return {
        "rms_yaw_deg": float(np.sqrt(np.mean(errors**2))),
        "max_yaw_deg": float(np.max(np.abs(errors))),
        "bias_settle_s": (settle_ns - start_ns) / NS_PER_S if settled else math.inf,
        "visual_rate_hz": len(visuals) / scenario.duration_s,
        "visual_rms_yaw_deg": float(np.sqrt(np.mean(np.square(visual_errors))))
        if visual_errors
        else math.nan,
        "visual_valid_rate": len(visuals) / n_frames,
        "visual_accepted": float(fused.filter.visual_accepted),
        "visual_rejected": float(fused.filter.visual_rejected),
        "rms_yaw_deg_imu_only": float(np.sqrt(np.mean(errors_imu_only**2))),
        "estimate_ms": 1000.0 * estimate_s / n_frames,
        "render_s": render_s,
        "minutes": scenario.duration_s / S_PER_MIN,
    }


def _yaw_errors(sim: Scenario, outputs: list[FusionOutput], evaluation_start_s: float) -> np.ndarray:
    start_ns = sim.config.start_stamp_ns + round(evaluation_start_s * NS_PER_S)
    scored = [out for out in outputs if out.stamp_ns >= start_ns][::SCORE_EVERY_NTH_OUTPUT]
    return np.array(
        [
            wrap_deg(
                out.yaw_rel_deg - rpy_deg_from_matrix(sim.pose_at_ns(out.stamp_ns).R_tractor_from_trailer)[2]
            )
            for out in scored
        ]
    )
