"""`hitchview bench NAME`: benchmarks that print figures (the last line of --json is one object)."""

from __future__ import annotations

import argparse
import importlib

from hitchview.commands import bench_bev

# Each module exposes `register(subparsers)` adding one benchmark.
BENCHES: tuple[str, ...] = (
    "hitchview.fusion.bench",
    "hitchview.sim.bench_quality",
    "hitchview.sim.bench_render",
)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="run a benchmark and print its figures")
    benches = parser.add_subparsers(dest="bench", metavar="NAME", required=True)
    bench_bev.register(benches)
    for module_name in BENCHES:
        importlib.import_module(module_name).register(benches)
