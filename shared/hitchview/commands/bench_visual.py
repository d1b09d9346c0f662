"""`hitchview bench visual [--json] [--fps F] [--method M ...]` (`hitchview.benchmarks.visual`)."""

from __future__ import annotations

import argparse

from hitchview.benchmarks import visual
from hitchview.visual.pairs import METHODS


def register(benches: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = benches.add_parser("visual", help="visual articulation estimator against the simulator's truth")
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of the figures")
    parser.add_argument(
        "--fps",
        type=float,
        default=visual.DEFAULT_FRAMES_PER_S,
        help="frames per simulated second (default 3)",
    )
    parser.add_argument(
        "--method",
        action="append",
        choices=METHODS,
        default=None,
        help="methods to measure (repeat; default all)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    defaults = visual.VisualBenchOptions()
    methods = tuple(args.method) if args.method else defaults.methods
    default_method = defaults.default_method if defaults.default_method in methods else methods[0]
    options = visual.VisualBenchOptions(
        frames_per_s=args.fps, methods=methods, default_method=default_method, as_json=args.json
    )
    return visual.main(options)
