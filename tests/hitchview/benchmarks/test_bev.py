"""`hitchview bench bev`: the renderer and the seed's method alternate in rounds; one JSON line."""

from __future__ import annotations

import json
import math

import cv2
import pytest

from hitchview.benchmarks.bev import baseline_schedule, host_remap_ns_per_px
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
    assert run_command(["bench", "bev", "--json", "--frames", "6", "--baseline-frames", "2"]) == 0
    captured = capsys.readouterr()
    figures = json.loads(captured.out.strip().splitlines()[-1])
    assert set(figures) == {"fps", "baseline_fps", "ratio", "frames", "bev_px", "inputs", "peak_rss_mb"}
    assert figures["frames"] == 6 and figures["bev_px"] == [1000, 1000]
    assert figures["inputs"] == "6x1920x1080 fisheye"
    assert figures["fps"] > 0 and figures["baseline_fps"] > 0
    assert figures["ratio"] == pytest.approx(figures["fps"] / figures["baseline_fps"], abs=0.11)
    assert "over 2 frames" in captured.err
    assert "host: bilinear remap" in captured.err


def test_host_reference_is_a_time_per_pixel_and_leaves_opencv_threads_alone() -> None:
    previous = cv2.getNumThreads()
    cv2.setNumThreads(3)  # not the reference's own 1, so that a missing restore shows
    try:
        ns_per_px = host_remap_ns_per_px(repeats=3)
        assert cv2.getNumThreads() == 3
    finally:
        cv2.setNumThreads(previous)
    assert math.isfinite(ns_per_px) and 0.1 < ns_per_px < 1000.0
