"""The bench's mark search measures shifts far beyond a small window's reach, and says what it found."""

from __future__ import annotations

import numpy as np

from hitchview.sim import bench_quality
from hitchview.sim.motion import pose_on_terrain, start_state
from hitchview.sim.raycast import ground_truth_bev
from hitchview.sim.worlds import make_world
from hitchview.testing import load_shipped

SIM = load_shipped("sim")
# Larger than the old 80 cm cap and not a multiple of the marks' 1.5 m spacing or 0.35 m side.
SHIFT_PX = 52


def test_mark_search_measures_a_metre_scale_shift_and_reports_unfound_marks_as_such() -> None:
    world = make_world("parking", 0)
    pose = pose_on_terrain(world, SIM, start_state(SIM, world.sites["start"]))
    truth, mask = ground_truth_bev(world, SIM, pose)
    marks = bench_quality.mark_pixels(world, SIM, pose)
    m_per_px = SIM.bev.m_per_px
    # A "rendered" BEV that shows everything SHIFT_PX to the right of where it is.
    shifted = np.roll(truth, SHIFT_PX, axis=1)
    valid = np.full(mask.shape, 255, np.uint8)
    valid[:, :SHIFT_PX] = 0
    errors = bench_quality.mark_errors_cm(shifted, valid, truth, mask, marks, m_per_px)
    found = errors[np.isfinite(errors)]
    assert found.size > 0.5 * errors.size
    np.testing.assert_allclose(np.median(found), SHIFT_PX * m_per_px * 100.0, atol=1.0)
    # Nothing shown at all: every candidate is unfound, none gets an error.
    blank = bench_quality.mark_errors_cm(shifted, np.zeros_like(valid), truth, mask, marks, m_per_px)
    assert blank.size == errors.size and not np.isfinite(blank).any()
