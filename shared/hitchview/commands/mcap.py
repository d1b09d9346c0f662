"""`hitchview mcap info FILE [--json]` and `hitchview mcap recover BROKEN -o FIXED`.

`info` lists a recording's channels (topic, schema, message count, mean rate), schemas, message
count, start, end and duration, chunks and their compression; a file without a usable summary (a
recorder killed without SIGTERM) is described from its complete records and said to be truncated.
`recover` copies every complete record of a truncated or damaged file into a new file and finishes
it with a summary and indexes (`hitchview.recording.recover`). A file that is not MCAP is one line
and exit status 2.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hitchview.core.vocabulary import NS_PER_S
from hitchview.recording.info import mcap_info
from hitchview.recording.recover import recover


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("mcap", help="MCAP recordings: describe one, recover a truncated one")
    tools = parser.add_subparsers(dest="mcap_command", metavar="TOOL", required=True)
    info = tools.add_parser(
        "info",
        help="channels, schemas, message counts, duration and rates of a recording",
        description="Describe an MCAP file; a truncated one (no summary) from its complete records.",
    )
    info.add_argument("file", type=Path, help="the MCAP file")
    info.add_argument("--json", action="store_true", help="one JSON object instead of the text")
    info.set_defaults(func=run_info)
    fix = tools.add_parser(
        "recover",
        help="copy every complete record of a truncated MCAP file into a finished one",
        description=(
            "Read BROKEN up to its first record that is cut short or corrupt and write those records, "
            "byte for byte, into FIXED (a new file) with a fresh summary and indexes."
        ),
    )
    fix.add_argument("broken", type=Path, help="the truncated or damaged MCAP file")
    fix.add_argument("-o", "--output", type=Path, required=True, help="the finished copy (a new file)")
    fix.set_defaults(func=run_recover)


def run_info(args: argparse.Namespace) -> int:
    info = mcap_info(args.file)
    if args.json:
        print(json.dumps(info.as_dict()))
    else:
        print("\n".join(info.lines()))
    return 0


def run_recover(args: argparse.Namespace) -> int:
    result = recover(args.broken, args.output)
    span_s = (result.message_end_ns - result.message_start_ns) / NS_PER_S if result.message_count else 0.0
    if result.complete:
        how = "the file was complete"
    else:
        how = f"{result.problem}; {result.lost_bytes} bytes after the last complete record left out"
    print(
        f"{args.output}: {result.message_count} messages on {len(result.channels)} channels "
        f"({span_s:.3f} s) in {len(result.chunk_indexes)} chunks recovered from {args.broken} ({how})"
    )
    return 0
