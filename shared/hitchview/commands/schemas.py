"""`hitchview schemas [--check]`: regenerate the protobuf code from `schemas/` (`hitchview.msgs.build`)."""

from __future__ import annotations

import argparse

from hitchview.msgs import build


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "schemas",
        help="regenerate shared/hitchview/msgs/v1 from schemas/ (a source checkout with the dev extra)",
    )
    parser.add_argument(
        "--check", action="store_true", help="only compare with the committed files, write nothing"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Exit status 0 on success; with --check, 1 when the committed code is stale."""
    fresh = build.generate()
    if args.check:
        stale = build.stale_files(fresh, build.committed())
        if stale:
            print(f"generated code is stale, run `hitchview schemas`: {', '.join(stale)}")
            return 1
        print(f"generated code up to date ({len(fresh)} files)")
        return 0
    build.write(fresh)
    print(f"wrote {len(fresh)} files into {build.OUTPUT_DIR}")
    return 0
