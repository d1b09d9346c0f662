"""`hitchview replay FILE.mcap [FILE.mcap ...]`: recordings published back onto a running stack's bus.

The replay service (`hitchview.nodes.replay`) run from the command line: the recorded bytes on their
recorded topics, on the recorded timeline (`--rate`), the channels whose topic intersects one of
`--keys`. Several files (a recording the recorder split by size or duration, in order) are played
one after the other as one timeline; `--loop` starts the list over. It reads the recorder's files
and `hitchview sim render`'s alike; a truncated file is played to its last complete message, then
the replay stops with one line naming it (`hitchview mcap recover` makes it whole).

Prints one JSON line at the end: files played, messages and bytes published, passes.
"""

from __future__ import annotations

import argparse
import json
import os
import threading
from pathlib import Path

from pydantic import ValidationError

from hitchview.config.vehicle import SIM_VEHICLE_NAME
from hitchview.errors import ConfigError
from hitchview.nodes.replay.service import DEFAULT_KEYS, ReplayService, ReplaySettings, check_mcap_file
from hitchview.service.runtime import serve, stop_on_signals
from hitchview.transport.config import DEFAULT_ROUTER_ENDPOINT

# Counters summed over the files for the closing line.
TOTALS = ("messages_published", "bytes_published", "channels_skipped", "publish_errors")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "replay",
        help="publish MCAP recordings back onto a running stack's bus on their timeline",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "files", nargs="+", type=Path, metavar="FILE.mcap", help="recordings, played in order"
    )
    parser.add_argument(
        "--rate", type=float, default=1.0, help="timeline speed: 1 real time, 2 twice as fast, 0 flat out"
    )
    parser.add_argument("--loop", action="store_true", help="start over after the last file")
    parser.add_argument(
        "--keys",
        nargs="+",
        default=list(DEFAULT_KEYS),
        metavar="EXPR",
        help="zenoh key expressions: only channels whose topic intersects one (default %(default)s)",
    )
    parser.add_argument(
        "--connect",
        default=os.environ.get("HITCHVIEW_ROUTER") or DEFAULT_ROUTER_ENDPOINT,
        metavar="ENDPOINT",
        help="the router (default $HITCHVIEW_ROUTER or %(default)s)",
    )
    parser.add_argument(
        "--vehicle",
        default=SIM_VEHICLE_NAME,
        help="the vehicle whose health/alive keys the replay uses (the messages keep their topics)",
    )
    parser.add_argument(
        "--credentials",
        default=os.environ.get("HITCHVIEW_BUS_CREDENTIALS") or None,
        metavar="FILE",
        help="with the router's access control on: the credentials file holding the replay's password",
    )
    parser.add_argument(
        "--wait-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="each channel's first message waits up to S s for a subscriber (default 0)",
    )
    parser.set_defaults(func=run)


def replay_settings(args: argparse.Namespace, path: Path) -> ReplaySettings:
    """The service's settings for one file of the command line; ConfigError names a bad option."""
    try:
        return ReplaySettings(
            vehicle=args.vehicle,
            router=args.connect,
            bus_credentials=args.credentials,
            path=str(path),
            rate=args.rate,
            loop=False,  # the list loops, not each file
            keys=list(args.keys),
            wait_subscribers_s=args.wait_subscribers,
        )
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise ConfigError(f"hitchview replay: {problems}") from None


def run(args: argparse.Namespace) -> int:
    # Every file's settings and header before any plays: a typo in the last file is said at once.
    settings = [replay_settings(args, path) for path in args.files]
    for path in args.files:
        check_mcap_file(path)
    stop = threading.Event()
    totals = dict.fromkeys(TOTALS, 0)
    passes = 0
    with stop_on_signals(stop):
        while not stop.is_set():
            for one in settings:
                if stop.is_set():
                    break
                service = serve(ReplayService, one, stop)
                counters = service.counters()
                for name in TOTALS:
                    totals[name] += counters.get(name, 0)
            passes += 1
            if not args.loop:
                break
    print(json.dumps({"files": [str(p) for p in args.files], "passes": passes, **totals}), flush=True)
    return 0
