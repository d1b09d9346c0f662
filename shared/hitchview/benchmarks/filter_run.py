"""Running the articulation filter over a drive's IMU samples and delivered visual measurements.

Shared by `hitchview bench fusion`'s synthetic streams and its closed loop (`benchmarks.closed_loop`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from hitchview.core.samples import ImuSample, VisualMeasurement
from hitchview.fusion.filter import ArticulationFilter, FusionConfig, FusionOutput

US_PER_NS = 1e-3
# Figures are taken after this warm-up (the first minute).
EVALUATION_START_S = 60.0
# The bias has settled once its error stays within this of the true yaw-reference offset: about
# 3.5 sigma of its steady-state error (~0.14 deg for 0.5 deg/min drift against 2 Hz, 0.5 deg visual).
BIAS_SETTLE_TOLERANCE_DEG = 0.5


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
