"""`hitchview bench fusion [--minutes M] [--seed N] [--json]` (`hitchview.benchmarks.fusion`)."""

from __future__ import annotations

import argparse

from hitchview.benchmarks import fusion


def register(benches: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = benches.add_parser("fusion", help="articulation filter on a simulated figure-8 drive")
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of the figures")
    parser.add_argument("--minutes", type=float, default=10.0, help="length of the drive (default 10)")
    parser.add_argument("--seed", type=int, default=1, help="random seed of the simulation")
    parser.add_argument(
        "--closed-loop-minutes",
        type=float,
        default=fusion.FusionBenchOptions().closed_loop_minutes,
        help="length of the closed-loop drive with the real estimator (default 5; 0: leave it out)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    options = fusion.FusionBenchOptions(
        minutes=args.minutes, seed=args.seed, json=args.json, closed_loop_minutes=args.closed_loop_minutes
    )
    return fusion.main(options)
