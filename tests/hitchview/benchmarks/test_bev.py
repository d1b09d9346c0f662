"""`hitchview bench bev`: the renderer and the seed's method alternate in rounds; one JSON line."""

from __future__ import annotations

import json
import math
import re

import cv2
import numpy as np
import pytest

from hitchview.benchmarks.bev import (
    ARTICULATION_STEP_DEG,
    FLOOR_POSES,
    BevBenchOptions,
    baseline_schedule,
    host_remap_ns_per_px,
    orientation,
)
from hitchview.bev.poses import PLANE_MODES
from hitchview.bev.renderer import BevSettings
from hitchview.testing import run_command


@pytest.mark.parametrize(
    ("frames", "baseline_frames", "rounds"), [(120, 20, 4), (10, 3, 4), (5, 9, 2), (1, 1, 4)]
)
def test_baseline_frames_come_in_rounds(frames: int, baseline_frames: int, rounds: int) -> None:
    schedule = baseline_schedule(frames, baseline_frames, rounds)
    assert len(schedule) == frames and sum(schedule) == baseline_frames
    # The baseline runs after the last frame, and in no more than `rounds` places, evenly apart.
    assert schedule[-1] > 0
    places = [k for k, n in enumerate(schedule) if n]
    assert len(places) == min(rounds, frames, baseline_frames)
    gaps = [b - a for a, b in zip([-1, *places], places, strict=False)]
    assert max(gaps) - min(gaps) <= 1


def test_bench_bev_prints_its_figures_as_one_json_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_command(["bench", "bev", "--json", "--frames", "6", "--baseline-frames", "3"]) == 0
    captured = capsys.readouterr()
    figures = json.loads(captured.out.strip().splitlines()[-1])
    assert set(figures) == {
        "fps",
        "baseline_fps",
        "ratio",
        "median_ms",
        "p90_ms",
        "reused_tables",
        "floor_fps",
        "efficiency",
        "modes",
        "decode",
        "frames",
        "bev_px",
        "inputs",
        "peak_rss_mb",
    }
    assert figures["frames"] == 6 and figures["bev_px"] == [1000, 1000]
    assert figures["inputs"] == "6x1920x1080 fisheye"
    assert figures["fps"] > 0 and figures["baseline_fps"] > 0
    assert figures["ratio"] == pytest.approx(figures["fps"] / figures["baseline_fps"], abs=0.11)
    # A new pose every frame: no table is reused; the floor reuses them all.
    assert figures["reused_tables"] == 0
    assert figures["efficiency"] == pytest.approx(figures["fps"] / figures["floor_fps"], abs=0.011)
    assert figures["p90_ms"] >= figures["median_ms"] > 0
    assert set(figures["modes"]) == set(PLANE_MODES)
    assert figures["modes"]["tilted"]["fps"] == figures["fps"]
    assert figures["modes"]["tilted"]["baseline_fps"] == figures["baseline_fps"]
    for mode in figures["modes"].values():
        # Each mode against the seed's method in its own rounds.
        assert set(mode) == {"fps", "ratio", "baseline_fps"} and mode["fps"] > 0
        assert mode["ratio"] == pytest.approx(mode["fps"] / mode["baseline_fps"], abs=0.11)
    decode = figures["decode"]
    assert set(decode) == {"full_ms", "scaled_ms", "scale_by_camera", "fps_with_decode"}
    assert set(decode["scale_by_camera"]) == {f"cam{k}" for k in range(1, 7)}
    # Rounded to 0.1 fps: a relative bound fails at a loaded host's few fps.
    assert decode["fps_with_decode"] == pytest.approx(1000.0 / decode["scaled_ms"], abs=0.051)
    # Three baseline frames per plane mode; one floor frame after each of the headline mode's six
    # (its FLOOR_POSES poses held in turn), every one of the six cameras' tables reused.
    assert captured.err.count("against the seed's method beside it") == len(PLANE_MODES)
    assert captured.err.count("ms, over 3 frames)") == len(PLANE_MODES)
    # Each mode's CPU per frame against the seed's, and the cores each kept busy.
    assert len(
        re.findall(
            r"CPU per frame \d+\.\dx less than the seed's, cores used \d\.\d\d against its \d\.\d\d",
            captured.err,
        )
    ) == len(PLANE_MODES)
    assert f"floor (tilted, {FLOOR_POSES} poses held)" in captured.err
    assert f"{6 * 6} tables reused" in captured.err
    assert "host: bilinear remap" in captured.err
    assert "CPU time taken by the hypervisor (steal): " in captured.err


def test_the_sweep_moves_every_angle_by_a_fixed_step_whatever_the_frames() -> None:
    threshold_deg = BevSettings().recompute_threshold_deg
    previous = orientation(0)
    assert previous == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for k in range(1, 400):
        now = orientation(k)
        steps = np.abs(np.subtract(now, previous))
        # Every angle but the tractor's yaw (the bev frame's) moves, by at least the reuse threshold.
        moving = np.delete(steps.ravel(), 2)
        assert (moving > threshold_deg).all()
        assert steps[1][2] == pytest.approx(ARTICULATION_STEP_DEG)
        # The trailer tilts relative to the tractor.
        assert k < 2 or now[0][:2] != now[1][:2]
        previous = now


def test_bench_options_are_validated() -> None:
    with pytest.raises(ValueError, match="plane"):
        BevBenchOptions(plane="curved")  # type: ignore[arg-type]


def test_host_reference_is_a_time_per_pixel_and_leaves_opencv_threads_alone() -> None:
    previous = cv2.getNumThreads()
    cv2.setNumThreads(3)  # not the reference's own 1, so that a missing restore shows
    try:
        ns_per_px = host_remap_ns_per_px(repeats=3)
        assert cv2.getNumThreads() == 3
    finally:
        cv2.setNumThreads(previous)
    assert math.isfinite(ns_per_px) and 0.1 < ns_per_px < 1000.0
