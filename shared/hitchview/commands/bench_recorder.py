"""`hitchview bench recorder [--seconds S] [--json]` (`hitchview.benchmarks.recorder`)."""

from __future__ import annotations

import argparse

from hitchview.benchmarks import recorder


def register(benches: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = benches.add_parser(
        "recorder", help="the recorder's CPU per MB for zstd, lz4 and none on six 1080p JPEG streams"
    )
    parser.add_argument(
        "--seconds",
        type=float,
        default=recorder.DEFAULT_SECONDS,
        help=f"seconds of six-camera traffic per compression (default {recorder.DEFAULT_SECONDS:g})",
    )
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of the figures")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return recorder.main(recorder.RecorderBenchOptions(seconds=args.seconds, json=args.json))
