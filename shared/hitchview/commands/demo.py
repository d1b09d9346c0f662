"""`hitchview demo`: another name for `hitchview up`, the same options and the same run.

The single-process pipeline it once was is gone: the stack's services over Zenoh are the demo now
(`make demo` runs `hitchview up` for 30 s with a recording).
"""

from __future__ import annotations

import argparse

from hitchview.commands import up


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    up.add_arguments(
        subparsers.add_parser("demo", help="the same as `hitchview up`", description=up.UP_DESCRIPTION)
    )
