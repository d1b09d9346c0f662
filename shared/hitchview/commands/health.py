"""`hitchview health NAME [--router ENDPOINT] [--vehicle V] [--timeout S]`: is service NAME healthy?

Subscribes to hitchview/<vehicle>/health/<NAME> over a Zenoh client session of the router
(multicast scouting off) and waits up to --timeout for its next ServiceHealth
(`hitchview.service.probe`). Exit 0 when one arrives saying STARTING, OK or DEGRADED; 1 when none
arrives, or it says ERROR or STOPPING, or the router cannot be reached, or an option is wrong
(never 2: Docker reserves it). Prints one line either way.
compose.yaml's health checks run it as `python3 -m hitchview.commands.health NAME ...`: the same
command without importing every other subcommand (a check runs every few seconds per service).

--router defaults to $HITCHVIEW_ROUTER, then the stack's router (tcp/127.0.0.1:7447); --vehicle (a
shipped vehicle's name or a vehicle file: its `name` goes into the key) to $HITCHVIEW_VEHICLE, then
sim-tractor-trailer: the variables a service's own settings are overridden with. With access
control on, --credentials (default $HITCHVIEW_BUS_CREDENTIALS, as the service's `bus_credentials`)
names the credentials file: the check authenticates as NAME (it runs in that service's container).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

import zenoh
from pydantic import ValidationError

from hitchview.config.validation import describe_validation_error
from hitchview.config.vehicle import load_vehicle
from hitchview.errors import ConfigError, HitchviewError
from hitchview.service.probe import describe_health, is_healthy, next_health
from hitchview.transport import DEFAULT_ROUTER_ENDPOINT, client_config, open_session
from hitchview.transport.security import credentials_from_file

DEFAULT_VEHICLE = "sim-tractor-trailer"
DEFAULT_TIMEOUT_S = 5.0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "health",
        help="exit 0 if service NAME reports health (STARTING, OK or DEGRADED) within the timeout",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(parser)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", help="the service's health name (services/services.yaml), e.g. can-gateway")
    parser.add_argument(
        "--router",
        default=os.environ.get("HITCHVIEW_ROUTER") or DEFAULT_ROUTER_ENDPOINT,
        metavar="ENDPOINT",
        help="the Zenoh router to ask through (default $HITCHVIEW_ROUTER or %(default)s)",
    )
    parser.add_argument(
        "--vehicle",
        default=os.environ.get("HITCHVIEW_VEHICLE") or DEFAULT_VEHICLE,
        metavar="V",
        help="the vehicle: a shipped name or a vehicle file (default $HITCHVIEW_VEHICLE or %(default)s)",
    )
    parser.add_argument(
        "--credentials",
        default=os.environ.get("HITCHVIEW_BUS_CREDENTIALS") or None,
        metavar="FILE",
        help="credentials file to authenticate as NAME (default $HITCHVIEW_BUS_CREDENTIALS; unset: none)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_TIMEOUT_S,
        metavar="S",
        help="how long to wait for a report, s (default %(default)s; reports come every second)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        return _check(args)
    except HitchviewError as exc:
        print(f"hitchview: error: {exc}", file=sys.stderr)
        return 1


def _check(args: argparse.Namespace) -> int:
    if not args.timeout > 0.0:
        raise ConfigError(f"--timeout: expected a number of seconds > 0, got {args.timeout}")
    vehicle = load_vehicle(args.vehicle).name
    credentials = None if args.credentials is None else credentials_from_file(args.credentials, args.name)
    try:
        config = client_config(args.router, credentials=credentials)
    except ValidationError as exc:
        raise ConfigError(f"--router: {describe_validation_error(exc)}") from None
    try:
        with open_session(config) as session:
            report = next_health(session, vehicle, args.name, args.timeout)
    except zenoh.ZError as exc:
        print(f"{args.name}: cannot reach the router {args.router} ({str(exc).splitlines()[0]})")
        return 1
    print(describe_health(args.name, report, args.timeout), flush=True)
    return 0 if is_healthy(report) else 1


def main(argv: Sequence[str] | None = None) -> int:
    """`python3 -m hitchview.commands.health NAME ...`: the subcommand on its own."""
    parser = argparse.ArgumentParser(prog="hitchview health", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
