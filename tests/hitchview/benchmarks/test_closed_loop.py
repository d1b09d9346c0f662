"""The closed loop: the real estimator on rendered frames, fused, scored against the simulator."""

from __future__ import annotations

import io
import math

from hitchview.benchmarks.closed_loop import ClosedLoopScenario, run_closed_loop


def test_a_short_closed_loop_starts_articulated_and_tracks_the_truth() -> None:
    # 24 s of the figure-8 from 20 deg of articulation at 2 Hz: short, but every stage runs for real.
    figures = run_closed_loop(
        ClosedLoopScenario(duration_s=24.0, visual_rate_hz=2.0, evaluation_start_s=8.0), log=io.StringIO()
    )
    assert figures["visual_rate_hz"] > 1.0
    assert figures["visual_rms_yaw_deg"] < 1.0
    assert figures["rms_yaw_deg"] < 1.0 and figures["max_yaw_deg"] < 3.0
    # Without the images the filter can only assume it started straight: about 20 deg off.
    assert figures["rms_yaw_deg_imu_only"] > 10.0
    assert math.isfinite(figures["bias_settle_s"])
