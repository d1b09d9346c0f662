"""`hitchview router`: the stack's Zenoh router, a Python session in router mode (no zenohd needed)."""

from __future__ import annotations

import argparse
import signal
import threading

from pydantic import ValidationError

from hitchview.config.validation import describe_validation_error
from hitchview.errors import ConfigError
from hitchview.transport import DEFAULT_ROUTER_ENDPOINT, router_config, run_router


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("router", help="run the stack's Zenoh router (multicast scouting off)")
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to listen on (repeat; default {DEFAULT_ROUTER_ENDPOINT})",
    )
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another router to link to (repeat)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        config = router_config(*args.listen, connect=tuple(args.connect))
    except ValidationError as exc:
        raise ConfigError(f"--{describe_validation_error(exc)}") from None

    def ready(_session: object) -> None:
        print(f"router listening on {', '.join(config.listen)}", flush=True)

    # SIGTERM (docker stop, the launcher) stops it as Ctrl-C does: the session closes, exit status 0.
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda _signum, _frame: stop.set())
    try:
        run_router(config, stop=stop, on_ready=ready)
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0
