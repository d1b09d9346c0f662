"""`hitchview bench fusion [--json] [--minutes M] [--seed N]`: the articulation filter on a figure-8.

A simulated drive (default 10 minutes): the articulation yaw sweeps +-30 deg with a 40 s period, the
tractor heading follows it like a figure-8 drive, small roll / pitch variations on both bodies. Two
simulated CPAC IMUs (hitchview.sim.imu: Table 3.1/3.2 noise per IMU, i.e. Table 3.3 on the relative
angles; unknown start-up yaw offsets; the trailer IMU drifting 0.5 deg/min) are encoded into real
J1939 frames, decoded back (timed: decode_frames_per_s) and fused with visual measurements at 2 Hz
(0.5 deg noise, 10 % outliers uniform in +-20 deg on yaw, delivered 0.3 s late).

That stream is a best case: white noise at exactly the sigma the filter assumes. The same drive is
also fused with `realistic_visuals` (`RealisticVisualModel`): two estimators (the right and the left
camera pairs), each with its own constant bias and slow wander, 1.5 deg jitter, outliers with the
same confidence as good estimates, the inner side dropping out at large articulation, latency
uniform in 0.2-0.6 s; the filter's noise comes from each estimate's own confidence. Its figures are
the JSON's "realistic" object. Its yaw, and so its bias estimate, can be no better than the visual
estimators' absolute accuracy: where only the right side sees (+0.4 deg plus wander) the bias error
passes BIAS_SETTLE_TOLERANCE_DEG now and then, so its bias_settle_s is close to the drive's length.

Figures: yaw error of the fused relative yaw after the first minute (rms / max), the same run without
visual updates (IMU only), the time after which the bias estimate stays within
BIAS_SETTLE_TOLERANCE_DEG of the true yaw-reference offset, decode throughput, median filter step.
The last line of --json output is one JSON object.

Any other synthetic visual source is scored the same way: `score_run(run, samples, visuals)` with
visuals as (arrival_ns, VisualMeasurement) pairs. The JSON's "closed_loop" object is the real
estimator on rendered frames of a drive in a world (`benchmarks.closed_loop`, its own truth).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import can
import numpy as np
from numpy.typing import NDArray

from hitchview.benchmarks.closed_loop import ClosedLoopScenario, run_closed_loop
from hitchview.benchmarks.filter_run import (
    BIAS_SETTLE_TOLERANCE_DEG,
    EVALUATION_START_S,
    FusionRun,
    run_filter,
)
from hitchview.can.j1939 import ImuDecoder, ImuMount
from hitchview.core.samples import ImuSample, VisualMeasurement
from hitchview.core.vocabulary import NS_PER_S
from hitchview.errors import ConfigError
from hitchview.fusion.filter import FusionConfig, FusionOutput
from hitchview.geometry.rotations import matrix_from_rpy_deg, rpy_deg_from_matrix, wrap_deg
from hitchview.sim.imu import SimImuConfig, SimulatedImu, sample_stamps_ns

S_PER_MIN = 60.0
START_STAMP_NS = 1_700_000_000 * NS_PER_S
TRACTOR_SA = 0x80
TRAILER_SA = 0x81
# A visual measurement as the filter receives it: (arrival time ns, measurement stamped at capture).
DeliveredVisual = tuple[int, VisualMeasurement]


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
    visuals: list[DeliveredVisual]  # the best-case stream, (arrival_ns, measurement)
    tractor_imu: SimulatedImu
    trailer_imu: SimulatedImu
    scenario: Figure8Scenario = field(default_factory=Figure8Scenario)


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
    return SimulatedRun(frames, visuals, tractor_imu, trailer_imu, sc)


# --- a realistic visual stream --------------------------------------------------------------------

SIDES: tuple[str, ...] = ("right", "left")
# +1 where a positive articulation yaw closes that side. Positive yaw (FLU) turns the trailer's nose
# to the tractor's left about the hitch, so its body, behind the hitch, swings to the tractor's
# right: the bodies fold towards each other on the right (a right turn). Inner side: the right one
# for yaw > 0, the left one for yaw < 0.
_INNER_WHEN_YAW_SIGN = {"right": 1.0, "left": -1.0}
# Salt of the realistic stream's random generator: the IMU and best-case streams stay as they were.
_REALISTIC_SALT = 7


@dataclass(frozen=True)
class RealisticVisualModel:
    """A synthetic visual articulation estimator with the errors of a real one (angles deg, times s).

    One estimator per side (the right and the left tractor / trailer camera pair) on the same frames
    at rate_hz; each side's estimate is its own `VisualMeasurement` (not averaged: the filter gates
    each, so one side's outlier does not spoil the other's estimate). Per estimate:

    - a constant per-side yaw bias (side_bias_deg, the sides' calibration errors) plus a slow wander
      (first-order Gauss-Markov, stationary sigma wander_sigma_deg, time constant
      wander_time_constant_s), both on yaw;
    - the estimator's own inlier count, Poisson around nominal_inliers times the side's overlap: 1,
      and on the inner side falling linearly from inner_fade_start_deg of articulation to
      inner_overlap_at_dropout at inner_dropout_deg, beyond which that side delivers nothing
      (the trailer's front covers its view); below min_inliers a side delivers nothing either;
    - jitter on roll, pitch and yaw, sigma jitter_sigma_deg at nominal_inliers, growing as
      1 / sqrt(inliers) (an average over fewer inliers);
    - outlier_fraction of them outliers: a sign flip (yaw -> -yaw, the mirror solution of a planar
      match) for sign_flip_share of those, else a gross yaw error uniform in +-gross_error_deg;
    - confidence = min(1, inliers / full_confidence_inliers), as the estimator reports it: from the
      inlier count alone, so an outlier's confidence is drawn exactly as a good estimate's;
    - delivered latency_s later (uniform; per frame, both sides together), stamped at capture.
    """

    rate_hz: float = 5.0
    side_bias_deg: tuple[float, float] = (0.4, -0.2)  # (right, left)
    wander_sigma_deg: float = 0.2
    wander_time_constant_s: float = 120.0
    jitter_sigma_deg: float = 1.5
    nominal_inliers: float = 120.0
    min_inliers: int = 12
    inner_fade_start_deg: float = 10.0
    inner_dropout_deg: float = 25.0
    inner_overlap_at_dropout: float = 0.25
    outlier_fraction: float = 0.1
    sign_flip_share: float = 0.5
    gross_error_deg: float = 30.0
    full_confidence_inliers: float = 150.0
    latency_s: tuple[float, float] = (0.2, 0.6)


def side_overlap(model: RealisticVisualModel, side: str, yaw_deg: float) -> float:
    """The fraction of nominal_inliers a side's pair finds at articulation yaw_deg (0: no estimate)."""
    closing_deg = _INNER_WHEN_YAW_SIGN[side] * yaw_deg
    if closing_deg <= model.inner_fade_start_deg:
        return 1.0
    if closing_deg > model.inner_dropout_deg:
        return 0.0
    fade = (closing_deg - model.inner_fade_start_deg) / (model.inner_dropout_deg - model.inner_fade_start_deg)
    return 1.0 - fade * (1.0 - model.inner_overlap_at_dropout)


@dataclass(frozen=True)
class RealisticVisuals:
    """The stream (sorted by arrival) and, per measurement, which side made it and whether it is an
    outlier (for tests and diagnostics; the filter sees only the measurements)."""

    delivered: list[DeliveredVisual]
    sides: list[str]
    outliers: list[bool]


def realistic_visuals(
    scenario: Figure8Scenario, model: RealisticVisualModel | None = None
) -> RealisticVisuals:
    """The drive's visual measurements as two real estimators would deliver them (`RealisticVisualModel`)."""
    sc, m = scenario, model or RealisticVisualModel()
    rng = np.random.default_rng([sc.seed, _REALISTIC_SALT])
    period_s = 1.0 / m.rate_hz
    count = math.floor(sc.duration_s * m.rate_hz)
    # Gauss-Markov wander per side, started in its stationary distribution.
    keep = math.exp(-period_s / m.wander_time_constant_s)
    wander = np.zeros((len(SIDES), count))
    wander[:, 0] = rng.normal(0.0, m.wander_sigma_deg, len(SIDES))
    for k in range(1, count):
        wander[:, k] = keep * wander[:, k - 1] + rng.normal(
            0.0, m.wander_sigma_deg * math.sqrt(1.0 - keep * keep), len(SIDES)
        )
    rows: list[tuple[int, VisualMeasurement, str, bool]] = []
    for k in range(count):
        t_s = (k + 0.5) * period_s
        stamp_ns = START_STAMP_NS + round(t_s * NS_PER_S)
        arrival_ns = stamp_ns + round(rng.uniform(*m.latency_s) * NS_PER_S)
        roll, pitch, yaw = rpy_deg_from_matrix(true_rotations(sc, t_s)[1])
        for i, side in enumerate(SIDES):
            overlap = side_overlap(m, side, yaw)
            if overlap == 0.0:
                continue
            inliers = int(rng.poisson(m.nominal_inliers * overlap))
            if inliers < m.min_inliers:
                continue
            sigma_deg = m.jitter_sigma_deg * math.sqrt(m.nominal_inliers / inliers)
            error = rng.normal(0.0, sigma_deg, 3)
            yaw_vis = yaw + error[2] + m.side_bias_deg[i] + wander[i, k]
            outlier = bool(rng.random() < m.outlier_fraction)
            if outlier:
                if rng.random() < m.sign_flip_share:
                    yaw_vis = -yaw_vis
                else:
                    yaw_vis = yaw + rng.uniform(-m.gross_error_deg, m.gross_error_deg)
            confidence = min(1.0, inliers / m.full_confidence_inliers)
            R_vis = matrix_from_rpy_deg(roll + error[0], pitch + error[1], yaw_vis)
            rows.append((arrival_ns, VisualMeasurement(stamp_ns, R_vis, confidence), side, outlier))
    rows.sort(key=lambda row: row[0])
    return RealisticVisuals(
        [(row[0], row[1]) for row in rows], [row[2] for row in rows], [row[3] for row in rows]
    )


# --- scoring ---------------------------------------------------------------------------------------


def _evaluated(outputs: list[FusionOutput]) -> list[FusionOutput]:
    start_ns = START_STAMP_NS + round(EVALUATION_START_S * NS_PER_S)
    return [out for out in outputs if out.stamp_ns >= start_ns]


def _yaw_errors(scenario: Figure8Scenario, outputs: list[FusionOutput]) -> NDArray[np.float64]:
    return np.array(
        [wrap_deg(out.yaw_rel_deg - true_relative_yaw_deg(scenario, out.stamp_ns)) for out in outputs]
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


def score_fusion(run: SimulatedRun, fused: FusionRun, delivered: int) -> dict[str, float]:
    """The figures of one filter run of the drive; delivered: visual measurements fed to it."""
    scenario = run.scenario
    evaluated = _evaluated(fused.outputs)
    errors = _yaw_errors(scenario, evaluated)
    roll_pitch_errors = np.array(
        [
            np.subtract(
                (out.roll_rel_deg, out.pitch_rel_deg),
                rpy_deg_from_matrix(true_rotations(scenario, (out.stamp_ns - START_STAMP_NS) / NS_PER_S)[1])[
                    :2
                ],
            )
            for out in evaluated
        ]
    )
    fusion = fused.filter
    return {
        "rms_yaw_deg": float(np.sqrt(np.mean(errors**2))),
        "max_yaw_deg": float(np.max(np.abs(errors))),
        "rms_roll_pitch_deg": float(np.sqrt(np.mean(roll_pitch_errors**2))),
        "bias_settle_s": bias_settle_s(run, fused.outputs),
        "visual_rate_hz": delivered / scenario.duration_s,
        "visual_accepted": float(fusion.visual_accepted),
        "visual_rejected": float(fusion.visual_rejected),
        "visual_too_old": float(fusion.visual_too_old),
        "visual_low_confidence": float(fusion.visual_low_confidence),
    }


def score_run(
    run: SimulatedRun,
    samples: list[ImuSample],
    visuals: Sequence[DeliveredVisual],
    config: FusionConfig | None = None,
) -> dict[str, float]:
    """Fuse the drive's IMU samples with visuals from any source and score it (`score_fusion`).

    visuals: (arrival_ns, measurement) sorted by arrival, each stamped at its capture time.
    """
    return score_fusion(run, run_filter(samples, list(visuals), config), len(visuals))


def decode_samples(run: SimulatedRun) -> list[ImuSample]:
    """The drive's IMU samples, decoded from its J1939 frames."""
    decoder = ImuDecoder({TRACTOR_SA: ImuMount("tractor"), TRAILER_SA: ImuMount("trailer")})
    return list(decoder.samples(run.frames))


# The realistic figures printed and put in the JSON's "realistic" object.
REALISTIC_KEYS = ("rms_yaw_deg", "max_yaw_deg", "bias_settle_s", "visual_rate_hz")


def run_bench(minutes: float = 10.0, seed: int = 1) -> dict[str, float]:
    """The best-case figures (flat keys) and the realistic stream's (keys prefixed "realistic_")."""
    scenario = Figure8Scenario(duration_s=minutes * S_PER_MIN, seed=seed)
    sim = simulate_run(scenario)
    start = time.perf_counter()
    samples = decode_samples(sim)
    decode_s = time.perf_counter() - start
    fused = run_filter(samples, sim.visuals)
    imu_only = run_filter(samples, [])
    best_case = score_fusion(sim, fused, len(sim.visuals))
    errors_imu_only = _yaw_errors(scenario, _evaluated(imu_only.outputs))
    realistic = score_run(sim, samples, realistic_visuals(scenario).delivered)
    return {
        **best_case,
        "rms_yaw_deg_imu_only": float(np.sqrt(np.mean(errors_imu_only**2))),
        "max_yaw_deg_imu_only": float(np.max(np.abs(errors_imu_only))),
        "decode_frames_per_s": len(sim.frames) / decode_s,
        "filter_us_per_step": float(np.median(fused.step_us)),
        "frames": float(len(sim.frames)),
        "imu_steps": float(fused.filter.imu_steps),
        "minutes": minutes,
        **{f"realistic_{key}": value for key, value in realistic.items()},
    }


@dataclass(frozen=True)
class FusionBenchOptions:
    """minutes: length of the figure-8 drive; seed: the simulation's; json: the last line."""

    minutes: float = 10.0
    seed: int = 1
    json: bool = False
    # The closed loop's drive (benchmarks.closed_loop); 0 leaves it out.
    closed_loop_minutes: float = ClosedLoopScenario().duration_s / S_PER_MIN


def main(options: FusionBenchOptions) -> int:
    """Run the drive through the filter, print the figures (and the JSON line); exit status."""
    if not options.minutes * S_PER_MIN > EVALUATION_START_S:
        raise ConfigError(f"--minutes {options.minutes}: must be longer than the 1-minute warm-up")
    figures = run_bench(options.minutes, options.seed)
    closed: dict[str, float] | None = None
    if options.closed_loop_minutes > 0.0:
        closed = run_closed_loop(ClosedLoopScenario(duration_s=options.closed_loop_minutes * S_PER_MIN))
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
        "realistic visual stream: two sides at 5 Hz, biases +0.4 / -0.2 deg with 0.2 deg wander, "
        "1.5 deg jitter, 10% outliers (sign flips, gross), inner side out beyond 25 deg, 0.2-0.6 s late",
        f"  fused yaw error after 1 min:    rms {figures['realistic_rms_yaw_deg']:.3f} deg, "
        f"max {figures['realistic_max_yaw_deg']:.3f} deg (target rms 0.6)",
        f"  bias settled (within {BIAS_SETTLE_TOLERANCE_DEG} deg) after "
        f"{figures['realistic_bias_settle_s']:.1f} s",
        f"  visual: {figures['realistic_visual_rate_hz']:.2f} Hz delivered, "
        f"{figures['realistic_visual_accepted']:.0f} accepted, "
        f"{figures['realistic_visual_rejected']:.0f} gated out, "
        f"{figures['realistic_visual_low_confidence']:.0f} below the minimum confidence, "
        f"{figures['realistic_visual_too_old']:.0f} too old",
    ]
    if closed is not None:
        lines += [
            f"closed loop: {closed['minutes']:g} min figure-8 and articulate from 20 deg, the estimator on "
            f"rendered frames ({closed['visual_rate_hz']:.2f} Hz confident, its own rms "
            f"{closed['visual_rms_yaw_deg']:.3f} deg, {closed['estimate_ms']:.0f} ms each)",
            f"  fused yaw error after 1 min:    rms {closed['rms_yaw_deg']:.3f} deg, "
            f"max {closed['max_yaw_deg']:.3f} deg (targets 0.5 / 1.5)",
            f"  IMU-only (starting straight):   rms {closed['rms_yaw_deg_imu_only']:.3f} deg",
            f"  bias settled (within {BIAS_SETTLE_TOLERANCE_DEG} deg) after {closed['bias_settle_s']:.1f} s "
            f"(target 60)",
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
        line: dict[str, object] = {key: figures[key] for key in keys}
        line["realistic"] = {key: figures[f"realistic_{key}"] for key in REALISTIC_KEYS}
        if closed is not None:
            line["closed_loop"] = {
                key: closed[key]
                for key in (
                    *REALISTIC_KEYS,
                    "rms_yaw_deg_imu_only",
                    "visual_rms_yaw_deg",
                    "visual_valid_rate",
                )
            }
        print(json.dumps(line))
    return 0
