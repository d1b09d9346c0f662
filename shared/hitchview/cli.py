"""The `hitchview` console command: one subcommand per module of `hitchview.commands` in COMMANDS."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hitchview.commands import (
    bench,
    can,
    demo,
    health,
    mcap,
    render,
    replay,
    router,
    schemas,
    sim,
    up,
    vehicle,
    view,
    visual,
)
from hitchview.errors import HitchviewError

# Each module exposes `register(subparsers)`, adding one subcommand whose parser sets `func`
# (a callable taking the parsed args and returning an exit code).
COMMANDS = (up, vehicle, render, visual, bench, demo, router, health, can, sim, schemas, mcap, view, replay)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hitchview",
        description="HitchView: surround-view for articulated vehicles.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        command.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HitchviewError as exc:
        print(f"hitchview: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    sys.exit(main())
