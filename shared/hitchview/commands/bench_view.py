"""`hitchview bench view`: the command line of hitchview.benchmarks.view."""

from __future__ import annotations

import argparse
from pathlib import Path

from hitchview.benchmarks.view import DEFAULT_MINUTES, DEFAULT_RATE, ViewBenchOptions, run_bench
from hitchview.config.vehicle import WHEEL_LOADER_NAME


def register(benches: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds the `view` benchmark to `hitchview bench`'s sub-parsers."""
    parser = benches.add_parser(
        "view", help="a long drive replayed faster than real time into `hitchview view --save`: peak memory"
    )
    parser.add_argument(
        "--minutes", type=float, default=DEFAULT_MINUTES, help="length of the drive (default 60)"
    )
    parser.add_argument(
        "--rate",
        type=float,
        default=DEFAULT_RATE,
        help="times faster than real time (default 10; 0: flat out)",
    )
    parser.add_argument(
        "--vehicle", default=WHEEL_LOADER_NAME, help="vehicle file: a path or a shipped vehicle's name"
    )
    parser.add_argument("--keep", type=Path, default=None, metavar="FILE.rrd", help="keep the .rrd here")
    parser.add_argument(
        "--settings", type=Path, default=None, metavar="FILE.yaml", help="the viewer's ViewSettings"
    )
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of figures")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    figures = run_bench(
        ViewBenchOptions(
            minutes=args.minutes,
            rate=args.rate,
            vehicle=args.vehicle,
            json=args.json,
            keep=args.keep,
            settings=args.settings,
        )
    )
    return 0 if figures["within_bound"] else 1
