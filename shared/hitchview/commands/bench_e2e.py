"""`hitchview bench e2e`: the command line of hitchview.benchmarks.e2e."""

from __future__ import annotations

import argparse
from pathlib import Path

from hitchview.benchmarks.e2e import DEFAULT_CLIP_S, DEFAULT_FPS, DEFAULT_SECONDS, E2eBenchOptions, run_bench
from hitchview.config.vehicle import WHEEL_LOADER_NAME


def register(benches: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds the `e2e` benchmark to `hitchview bench`'s sub-parsers."""
    parser = benches.add_parser(
        "e2e", help="the whole stack fed six 1080p JPEG streams in real time: BEV fps, latency, drops, CPU"
    )
    parser.add_argument(
        "--seconds", type=float, default=DEFAULT_SECONDS, help="length of the measurement window"
    )
    parser.add_argument("--fps", type=float, default=DEFAULT_FPS, help="camera frames per second")
    parser.add_argument(
        "--clip", type=float, default=DEFAULT_CLIP_S, metavar="S", help="length of the looped clip (cached)"
    )
    parser.add_argument(
        "--vehicle", default=WHEEL_LOADER_NAME, help="vehicle file: a path or a shipped vehicle's name"
    )
    parser.add_argument(
        "--cache-dir", type=Path, default=None, help="clip cache (default ~/.cache/hitchview/bench-e2e)"
    )
    parser.add_argument("--out", type=Path, default=Path("out/bench-e2e"), help="folder for the stack's logs")
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of figures")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    run_bench(
        E2eBenchOptions(
            seconds=args.seconds,
            fps=args.fps,
            clip_s=args.clip,
            vehicle=args.vehicle,
            cache_dir=args.cache_dir,
            out=args.out,
            json=args.json,
        )
    )
    return 0
