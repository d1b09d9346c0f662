"""`hitchview bench bev`: the command line of hitchview.benchmarks.bev."""

from __future__ import annotations

import argparse

from hitchview.benchmarks.bev import DEFAULT_BASELINE_FRAMES, DEFAULT_FRAMES, BevBenchOptions, run_bench
from hitchview.bev.poses import PLANE_MODES
from hitchview.config.vehicle import WHEEL_LOADER_NAME


def register(benches: argparse._SubParsersAction) -> None:
    """Adds the `bev` benchmark to `hitchview bench`'s sub-parsers."""
    parser = benches.add_parser("bev", help="BEV rendering speed against the seed's method")
    parser.add_argument(
        "--frames",
        type=int,
        default=DEFAULT_FRAMES,
        help="frames rendered per plane mode (>= 100 for figures)",
    )
    parser.add_argument(
        "--baseline-frames",
        type=int,
        default=DEFAULT_BASELINE_FRAMES,
        help="seed's method frames per plane mode",
    )
    parser.add_argument(
        "--plane",
        choices=PLANE_MODES,
        default="tilted",
        help="plane mode of the headline figures, floor and decoding (every mode is measured)",
    )
    parser.add_argument(
        "--vehicle", default=WHEEL_LOADER_NAME, help="vehicle file: a path or a shipped vehicle's name"
    )
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of figures")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    run_bench(
        BevBenchOptions(
            frames=args.frames,
            baseline_frames=args.baseline_frames,
            vehicle=args.vehicle,
            plane=args.plane,
            json=args.json,
        )
    )
    return 0
