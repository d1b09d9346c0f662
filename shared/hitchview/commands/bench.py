"""`hitchview bench NAME`: benchmarks that print figures (the last line of --json is one object)."""

from __future__ import annotations

import argparse

from hitchview.commands import (
    bench_bev,
    bench_e2e,
    bench_fusion,
    bench_quality,
    bench_recorder,
    bench_sim,
    bench_view,
    bench_visual,
)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("bench", help="run a benchmark and print its figures")
    benches = parser.add_subparsers(dest="bench", metavar="NAME", required=True)
    for command in (
        bench_bev,
        bench_e2e,
        bench_fusion,
        bench_quality,
        bench_recorder,
        bench_sim,
        bench_view,
        bench_visual,
    ):
        command.register(benches)
