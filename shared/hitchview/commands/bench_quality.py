"""`hitchview bench quality [--world W ...] [--seed N] [--json]` (`hitchview.benchmarks.quality`)."""

from __future__ import annotations

import argparse

from hitchview.benchmarks import quality
from hitchview.sim.worlds import WORLD_NAMES


def register(benches: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = benches.add_parser("quality", help="BEV (flat/tilted/auto) against the simulator's ground truth")
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of the figures")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--world", action="append", choices=WORLD_NAMES, help="only these worlds (repeatable)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    options = quality.QualityBenchOptions(worlds=tuple(args.world or ()), seed=args.seed, json=args.json)
    return quality.main(options)
