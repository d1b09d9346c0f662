"""The `hitchview` console command: one subcommand per module in COMMANDS."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from hitchview.errors import HitchviewError

# Each module exposes `register(subparsers)`, adding one subcommand whose parser sets `func`
# (a callable taking the parsed args and returning an exit code).
COMMANDS: tuple[str, ...] = (
    "hitchview.commands.vehicle",
    "hitchview.commands.render",
    "hitchview.commands.bench",
    "hitchview.commands.demo",
    "hitchview.commands.router",
    "hitchview.commands.can",
    "hitchview.commands.sim",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hitchview",
        description="HitchView: surround-view for articulated vehicles.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in COMMANDS:
        importlib.import_module(module_name).register(subparsers)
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
