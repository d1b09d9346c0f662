"""`hitchview bench fusion`: the realistic visual stream's error model, and scoring any stream."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hitchview.benchmarks.fusion import (
    START_STAMP_NS,
    Figure8Scenario,
    RealisticVisualModel,
    decode_samples,
    realistic_visuals,
    score_run,
    side_overlap,
    simulate_run,
    true_relative_yaw_deg,
)
from hitchview.core.vocabulary import NS_PER_S
from hitchview.geometry.rotations import rpy_deg_from_matrix
from hitchview.testing import run_command

# Four and a half articulation periods: enough estimates for the statistics below, seconds to fuse.
SHORT_S = 180.0


def test_the_inner_side_drops_out_and_fades_before() -> None:
    model = RealisticVisualModel()
    # Positive yaw: the trailer's nose points left, its body swings right: the right side closes.
    assert side_overlap(model, "right", 26.0) == 0.0 and side_overlap(model, "left", 26.0) == 1.0
    assert side_overlap(model, "left", -26.0) == 0.0 and side_overlap(model, "right", -26.0) == 1.0
    assert side_overlap(model, "right", 5.0) == side_overlap(model, "right", -30.0) == 1.0
    assert side_overlap(model, "right", 25.0) == pytest.approx(model.inner_overlap_at_dropout)
    assert 0.25 < side_overlap(model, "right", 17.5) < 1.0


def test_realistic_stream_has_the_errors_of_a_real_estimator() -> None:
    scenario = Figure8Scenario(duration_s=SHORT_S)
    model = RealisticVisualModel()
    stream = realistic_visuals(scenario, model)
    arrivals = np.array([arrival for arrival, _ in stream.delivered])
    assert np.all(np.diff(arrivals) >= 0)  # in arrival order
    latency_s = np.array([(arrival - m.stamp_ns) / NS_PER_S for arrival, m in stream.delivered])
    assert latency_s.min() >= 0.2 and latency_s.max() <= 0.6 and np.ptp(latency_s) > 0.3
    # Arrival order is not capture order: the filter has to replay.
    stamps = np.array([m.stamp_ns for _, m in stream.delivered])
    assert np.any(np.diff(stamps) < 0)
    true_yaw = np.array([true_relative_yaw_deg(scenario, m.stamp_ns) for _, m in stream.delivered])
    yaw = np.array([rpy_deg_from_matrix(m.R_tractor_from_trailer)[2] for _, m in stream.delivered])
    sides = np.array(stream.sides)
    outliers = np.array(stream.outliers)
    # No estimate from the inner side beyond the dropout angle; both sides at small articulation.
    assert not np.any((sides == "right") & (true_yaw > model.inner_dropout_deg))
    assert not np.any((sides == "left") & (true_yaw < -model.inner_dropout_deg))
    assert np.any((sides == "right") & (true_yaw < -model.inner_dropout_deg))
    small = np.abs(true_yaw) < model.inner_fade_start_deg
    assert np.sum(small & (sides == "right")) == pytest.approx(np.sum(small & (sides == "left")), rel=0.05)
    rate_hz = len(stream.delivered) / scenario.duration_s
    assert 1.5 * model.rate_hz < rate_hz < 2.0 * model.rate_hz
    assert 0.06 < outliers.mean() < 0.14
    # Good estimates: the per-side biases show in the mean error, the jitter in its spread.
    error = yaw - true_yaw
    for side, bias in zip(("right", "left"), model.side_bias_deg, strict=True):
        good = (sides == side) & ~outliers
        assert np.mean(error[good]) == pytest.approx(bias, abs=0.45)
        assert 1.2 < np.std(error[good]) < 2.5
    assert np.mean(error[sides == "right"]) > np.mean(error[sides == "left"]) - 0.1
    # Confidence cannot tell outliers apart; it falls where the inner side nears its dropout.
    confidence = np.array([m.confidence for _, m in stream.delivered])
    assert np.mean(confidence[outliers]) == pytest.approx(np.mean(confidence[~outliers]), abs=0.05)
    near_dropout = (sides == "right") & (true_yaw > 20.0)
    assert np.mean(confidence[near_dropout]) < 0.7 * np.mean(confidence[small])
    # Sign flips: some outliers sit at about -yaw.
    flipped = outliers & (np.abs(yaw + true_yaw) < 5.0) & (np.abs(true_yaw) > 10.0)
    assert np.any(flipped)


def test_any_stream_is_scored_by_the_same_filter_and_figures() -> None:
    scenario = Figure8Scenario(duration_s=SHORT_S)
    run = simulate_run(scenario)
    samples = decode_samples(run)
    realistic = score_run(run, samples, realistic_visuals(scenario).delivered)
    none = score_run(run, samples, [])
    assert realistic["visual_rate_hz"] > 5.0 and none["visual_rate_hz"] == 0.0
    # The filter's default noise fits a real estimator: it refuses about the outliers, not more.
    assert realistic["visual_rejected"] < 0.2 * (realistic["visual_accepted"] + realistic["visual_rejected"])
    # Vision holds the yaw where the IMUs alone drift off (the trailer's 0.5 deg/min).
    assert realistic["rms_yaw_deg"] < 0.8 * none["rms_yaw_deg"]
    assert none["bias_settle_s"] == float("inf")
    assert run.scenario is scenario and samples[0].stamp_ns >= START_STAMP_NS


def test_bench_json_has_the_realistic_figures(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_command(["bench", "fusion", "--json", "--minutes", "1.5", "--closed-loop-minutes", "0"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "closed_loop" not in figures
    assert {"rms_yaw_deg", "rms_yaw_deg_imu_only", "bias_settle_s"} <= figures.keys()
    assert set(figures["realistic"]) == {"rms_yaw_deg", "max_yaw_deg", "bias_settle_s", "visual_rate_hz"}
    assert figures["realistic"]["visual_rate_hz"] > 0.0 and figures["realistic"]["rms_yaw_deg"] > 0.0


def test_bench_json_carries_the_closed_loop_figures(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The closed loop itself runs in test_closed_loop.py; here only its place on the JSON line.
    from hitchview.benchmarks import fusion

    seen: list[float] = []

    def closed_loop(scenario: fusion.ClosedLoopScenario) -> dict[str, float]:
        seen.append(scenario.duration_s)
        keys = (*fusion.REALISTIC_KEYS, "rms_yaw_deg_imu_only", "visual_rms_yaw_deg", "visual_valid_rate")
        return {**{key: 0.25 for key in keys}, "minutes": 2.0, "estimate_ms": 30.0}

    monkeypatch.setattr(fusion, "run_closed_loop", closed_loop)
    assert run_command(["bench", "fusion", "--json", "--minutes", "1.5", "--closed-loop-minutes", "2"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert seen == [120.0]
    assert set(figures["closed_loop"]) >= {"rms_yaw_deg", "max_yaw_deg", "bias_settle_s", "visual_rate_hz"}
