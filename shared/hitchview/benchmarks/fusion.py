"""`hitchview bench fusion [--json] [--minutes M] [--seed N]`: the articulation filter on a figure-8.

A simulated drive (default 10 minutes): the articulation yaw sweeps +-30 deg with a 40 s period, the
tractor heading follows it like a figure-8 drive, small roll / pitch variations on both bodies. Two
simulated CPAC IMUs (hitchview.sim.imu: Table 3.1/3.2 noise per IMU, i.e. Table 3.3 on the relative
angles; unknown start-up yaw offsets; the trailer IMU drifting 0.5 deg/min) are encoded into real
J1939 frames, decoded back (timed: decode_frames_per_s) and fused with visual measurements at 2 Hz
(0.5 deg noise, 10 % outliers uniform in +-20 deg on yaw, delivered 0.3 s late).

Figures: yaw error of the fused relative yaw after the first minute (rms / max), the same run without
visual updates (IMU only), the time after which the bias estimate stays within
BIAS_SETTLE_TOLERANCE_DEG of the true yaw-reference offset, decode throughput, median filter step.
The last line of --json output is one JSON object.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import can
import numpy as np
from numpy.typing import NDArray

from hitchview.can.j1939 import ImuDecoder, ImuMount
from hitchview.core.samples import ImuSample, VisualMeasurement
from hitchview.core.vocabulary import NS_PER_S
from hitchview.errors import ConfigError
from hitchview.fusion.filter import ArticulationFilter, FusionConfig, FusionOutput
from hitchview.geometry.rotations import matrix_from_rpy_deg, rpy_deg_from_matrix, wrap_deg
from hitchview.sim.imu import SimImuConfig, SimulatedImu, sample_stamps_ns

US_PER_NS = 1e-3
S_PER_MIN = 60.0
START_STAMP_NS = 1_700_000_000 * NS_PER_S
TRACTOR_SA = 0x80
TRAILER_SA = 0x81
# Figures are taken after this warm-up (the first minute).
EVALUATION_START_S = 60.0
# The bias has settled once its error stays within this of the true yaw-reference offset: about
# 3.5 sigma of its steady-state error (~0.14 deg for 0.5 deg/min drift against 2 Hz, 0.5 deg visual).
BIAS_SETTLE_TOLERANCE_DEG = 0.5


@dataclass(frozen=True)
class Figure8Scenario:
    """The simulated drive and sensors (angles deg, periods / times s, rates Hz)."""

    duration_s: float = 600.0
    articulation_amplitude_deg: float = 30.0
    articulation_period_s: float = 40.0
    # Heading sweeps +-180 deg per articulation period: each half period turns a full loop of the 8.
    tractor_heading_amplitude_deg: float = 180.0
    tractor_roll_amplitude_deg: float = 3.0
    tractor_roll_period_s: float = 23.0
    tractor_pitch_amplitude_deg: float = 2.0
    tractor_pitch_period_s: float = 31.0
    relative_roll_amplitude_deg: float = 2.0
    relative_roll_period_s: float = 17.0
    relative_pitch_amplitude_deg: float = 1.5
    relative_pitch_period_s: float = 29.0
    imu_rate_hz: float = 20.0
    # The two IMUs run free: the trailer's samples come this much after the tractor's.
    trailer_imu_phase_s: float = 0.005
    tractor_drift_deg_per_min: float = 0.0054  # Table 3.2
    trailer_drift_deg_per_min: float = 0.5  # injected
    visual_rate_hz: float = 2.0
    visual_sigma_deg: float = 0.5
    visual_outlier_fraction: float = 0.1
    visual_outlier_range_deg: float = 20.0
    visual_latency_s: float = 0.3
    seed: int = 1


def _sine(amplitude: float, period_s: float, t_s: float, phase_rad: float = 0.0) -> float:
    return amplitude * math.sin(2.0 * math.pi * t_s / period_s + phase_rad)


def true_rotations(scenario: Figure8Scenario, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(R_world_from_tractor, R_tractor_from_trailer) of the drive at t_s."""
    sc = scenario
    heading_deg = -sc.tractor_heading_amplitude_deg * math.cos(2.0 * math.pi * t_s / sc.articulation_period_s)
    R_world_from_tractor = matrix_from_rpy_deg(
        _sine(sc.tractor_roll_amplitude_deg, sc.tractor_roll_period_s, t_s),
        _sine(sc.tractor_pitch_amplitude_deg, sc.tractor_pitch_period_s, t_s),
        heading_deg,
    )
    R_tractor_from_trailer = matrix_from_rpy_deg(
        _sine(sc.relative_roll_amplitude_deg, sc.relative_roll_period_s, t_s),
        _sine(sc.relative_pitch_amplitude_deg, sc.relative_pitch_period_s, t_s),
        _sine(sc.articulation_amplitude_deg, sc.articulation_period_s, t_s),
    )
    return R_world_from_tractor, R_tractor_from_trailer


def true_relative_yaw_deg(scenario: Figure8Scenario, stamp_ns: int) -> float:
    t_s = (stamp_ns - START_STAMP_NS) / NS_PER_S
    return rpy_deg_from_matrix(true_rotations(scenario, t_s)[1])[2]


@dataclass
class SimulatedRun:
    frames: list[can.Message]
    visuals: list[tuple[int, VisualMeasurement]]  # (arrival_ns, measurement)
    tractor_imu: SimulatedImu
    trailer_imu: SimulatedImu


def simulate_run(scenario: Figure8Scenario) -> SimulatedRun:
    """IMU frames of both bodies (time-ordered) and late visual measurements of the drive."""
    sc = scenario
    rng = np.random.default_rng(sc.seed)
    tractor_imu = SimulatedImu(
        SimImuConfig(
            TRACTOR_SA, "tractor", sc.imu_rate_hz, yaw_drift_deg_per_min=sc.tractor_drift_deg_per_min
        ),
        rng,
    )
    trailer_imu = SimulatedImu(
        SimImuConfig(
            TRAILER_SA, "trailer", sc.imu_rate_hz, yaw_drift_deg_per_min=sc.trailer_drift_deg_per_min
        ),
        rng,
    )
    frames: list[can.Message] = []
    phase_ns = round(sc.trailer_imu_phase_s * NS_PER_S)
    for stamp_ns in sample_stamps_ns(START_STAMP_NS, sc.duration_s, sc.imu_rate_hz):
        for imu, offset_ns in ((tractor_imu, 0), (trailer_imu, phase_ns)):
            sample_stamp_ns = int(stamp_ns) + offset_ns
            R_world_from_tractor, R_tractor_from_trailer = true_rotations(
                sc, (sample_stamp_ns - START_STAMP_NS) / NS_PER_S
            )
            R_world_from_body = (
                R_world_from_tractor if imu is tractor_imu else R_world_from_tractor @ R_tractor_from_trailer
            )
            sample = imu.measure(sample_stamp_ns, R_world_from_body)
            if sample is not None:
                frames.extend(imu.frames(sample))
    frames.sort(key=lambda message: message.timestamp)
    visuals: list[tuple[int, VisualMeasurement]] = []
    visual_period_s = 1.0 / sc.visual_rate_hz
    latency_ns = round(sc.visual_latency_s * NS_PER_S)
    for k in range(math.floor(sc.duration_s * sc.visual_rate_hz)):
        t_s = (k + 0.5) * visual_period_s
        roll, pitch, yaw = rpy_deg_from_matrix(true_rotations(sc, t_s)[1])
        noise = rng.normal(0.0, sc.visual_sigma_deg, 3)
        if rng.random() < sc.visual_outlier_fraction:
            noise[2] += rng.uniform(-sc.visual_outlier_range_deg, sc.visual_outlier_range_deg)
        R_vis = matrix_from_rpy_deg(roll + noise[0], pitch + noise[1], yaw + noise[2])
        stamp_ns = START_STAMP_NS + round(t_s * NS_PER_S)
        visuals.append((stamp_ns + latency_ns, VisualMeasurement(stamp_ns, R_vis, confidence=1.0)))
    return SimulatedRun(frames, visuals, tractor_imu, trailer_imu)


@dataclass
class FusionRun:
    outputs: list[FusionOutput]
    step_us: list[float]
    filter: ArticulationFilter


def run_filter(
    samples: list[ImuSample],
    visuals: list[tuple[int, VisualMeasurement]],
    config: FusionConfig | None = None,
) -> FusionRun:
    """Feed samples (arriving at their stamps) and visual measurements (at their arrival times)."""
    fusion = ArticulationFilter(config)
    outputs: list[FusionOutput] = []
    step_us: list[float] = []
    v = 0
    for sample in samples:
        while v < len(visuals) and visuals[v][0] <= sample.stamp_ns:
            fusion.process_visual(visuals[v][1])
            v += 1
        start_ns = time.perf_counter_ns()
        out = fusion.process_imu(sample)
        elapsed_ns = time.perf_counter_ns() - start_ns
        if out is not None:
            outputs.append(out)
            step_us.append(elapsed_ns * US_PER_NS)
    return FusionRun(outputs, step_us, fusion)


def _errors_after(scenario: Figure8Scenario, outputs: list[FusionOutput]) -> NDArray[np.float64]:
    start_ns = START_STAMP_NS + round(EVALUATION_START_S * NS_PER_S)
    return np.array(
        [
            wrap_deg(out.yaw_rel_deg - true_relative_yaw_deg(scenario, out.stamp_ns))
            for out in outputs
            if out.stamp_ns >= start_ns
        ]
    )


def bias_settle_s(run: SimulatedRun, outputs: list[FusionOutput]) -> float:
    """Seconds from the start after which |bias estimate - true offset| <= BIAS_SETTLE_TOLERANCE_DEG."""
    settle_ns = START_STAMP_NS
    for out in outputs:
        true_bias = wrap_deg(
            run.trailer_imu.yaw_error_deg(out.stamp_ns) - run.tractor_imu.yaw_error_deg(out.stamp_ns)
        )
        if abs(wrap_deg(out.yaw_bias_deg - true_bias)) > BIAS_SETTLE_TOLERANCE_DEG:
            settle_ns = out.stamp_ns
    if outputs and settle_ns == outputs[-1].stamp_ns:
        return math.inf
    return (settle_ns - START_STAMP_NS) / NS_PER_S


def run_bench(minutes: float = 10.0, seed: int = 1) -> dict[str, float]:
    scenario = Figure8Scenario(duration_s=minutes * S_PER_MIN, seed=seed)
    sim = simulate_run(scenario)
    decoder = ImuDecoder({TRACTOR_SA: ImuMount("tractor"), TRAILER_SA: ImuMount("trailer")})
    start = time.perf_counter()
    samples = list(decoder.samples(sim.frames))
    decode_s = time.perf_counter() - start
    fused = run_filter(samples, sim.visuals)
    imu_only = run_filter(samples, [])
    errors = _errors_after(scenario, fused.outputs)
    errors_imu_only = _errors_after(scenario, imu_only.outputs)
    roll_pitch_errors = np.array(
        [
            np.subtract(
                (out.roll_rel_deg, out.pitch_rel_deg),
                rpy_deg_from_matrix(true_rotations(scenario, (out.stamp_ns - START_STAMP_NS) / NS_PER_S)[1])[
                    :2
                ],
            )
            for out in fused.outputs[len(fused.outputs) - len(errors) :]
        ]
    )
    fusion = fused.filter
    return {
        "rms_yaw_deg": float(np.sqrt(np.mean(errors**2))),
        "max_yaw_deg": float(np.max(np.abs(errors))),
        "rms_yaw_deg_imu_only": float(np.sqrt(np.mean(errors_imu_only**2))),
        "max_yaw_deg_imu_only": float(np.max(np.abs(errors_imu_only))),
        "rms_roll_pitch_deg": float(np.sqrt(np.mean(roll_pitch_errors**2))),
        "bias_settle_s": bias_settle_s(sim, fused.outputs),
        "decode_frames_per_s": len(sim.frames) / decode_s,
        "filter_us_per_step": float(np.median(fused.step_us)),
        "frames": float(len(sim.frames)),
        "imu_steps": float(fusion.imu_steps),
        "visual_accepted": float(fusion.visual_accepted),
        "visual_rejected": float(fusion.visual_rejected),
        "visual_too_old": float(fusion.visual_too_old),
        "minutes": minutes,
    }


@dataclass(frozen=True)
class FusionBenchOptions:
    """minutes: length of the figure-8 drive; seed: the simulation's; json: the last line."""

    minutes: float = 10.0
    seed: int = 1
    json: bool = False


def main(options: FusionBenchOptions) -> int:
    """Run the drive through the filter, print the figures (and the JSON line); exit status."""
    if not options.minutes * S_PER_MIN > EVALUATION_START_S:
        raise ConfigError(f"--minutes {options.minutes}: must be longer than the 1-minute warm-up")
    figures = run_bench(options.minutes, options.seed)
    lines = [
        f"fusion bench: {figures['minutes']:g} min figure-8, trailer IMU drift 0.5 deg/min, "
        f"visual 2 Hz 0.5 deg, 10% outliers, 0.3 s late",
        f"  fused yaw error after 1 min:    rms {figures['rms_yaw_deg']:.3f} deg, "
        f"max {figures['max_yaw_deg']:.3f} deg (targets 0.3 / 1.0)",
        f"  IMU-only yaw error after 1 min: rms {figures['rms_yaw_deg_imu_only']:.3f} deg, "
        f"max {figures['max_yaw_deg_imu_only']:.3f} deg",
        f"  fused relative roll/pitch error: rms {figures['rms_roll_pitch_deg']:.4f} deg",
        f"  bias settled (within {BIAS_SETTLE_TOLERANCE_DEG} deg) after {figures['bias_settle_s']:.1f} s "
        f"(target 60)",
        f"  visual: {figures['visual_accepted']:.0f} accepted, {figures['visual_rejected']:.0f} gated out, "
        f"{figures['visual_too_old']:.0f} too old",
        f"  decode: {figures['decode_frames_per_s']:,.0f} frames/s ({figures['frames']:.0f} frames)",
        f"  filter step: median {figures['filter_us_per_step']:.1f} us ({figures['imu_steps']:.0f} steps)",
    ]
    print("\n".join(lines))
    if options.json:
        keys = (
            "rms_yaw_deg",
            "max_yaw_deg",
            "rms_yaw_deg_imu_only",
            # Beyond the keys: the IMU-only error's peak, the figure "grows past 3 degrees" reads.
            "max_yaw_deg_imu_only",
            "bias_settle_s",
            "decode_frames_per_s",
            "filter_us_per_step",
        )
        print(json.dumps({key: figures[key] for key in keys}))
    return 0
