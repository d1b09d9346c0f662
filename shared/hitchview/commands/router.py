"""`hitchview router`: the stack's Zenoh router, a Python session in router mode (no zenohd needed).

With `--access-control FILE` (default $HITCHVIEW_ACCESS_CONTROL; empty: off) the router requires
a user and password of every session, from that credentials file, and lets each service of the
service list (`--services`) put only on its own keys (hitchview.transport.security,
deploy/security/README.md). `--tls-*` set the PEM files of its tls/ endpoints (links between ECUs).
$HITCHVIEW_ROUTER_LISTEN names more endpoints to listen on (separated by spaces or commas) beside
`--listen` or its default: compose.yaml's router listens on the vehicle network that way, for
services on other ECUs, while its own services stay on loopback.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import threading
from pathlib import Path

from pydantic import ValidationError

from hitchview.config.validation import describe_validation_error
from hitchview.errors import ConfigError
from hitchview.service.catalog import load_service_list
from hitchview.stack.launcher import SERVICE_LIST, find_root
from hitchview.transport import DEFAULT_ROUTER_ENDPOINT, ZenohConfig, router_config, run_router
from hitchview.transport.security import AccessControl, TlsFiles, load_credentials_file

# The deployment's switch (compose.yaml): the path of the credentials file, or empty for off.
ACCESS_CONTROL_VARIABLE = "HITCHVIEW_ACCESS_CONTROL"
# More endpoints to listen on, beside --listen (compose.yaml: the vehicle network's).
EXTRA_LISTEN_VARIABLE = "HITCHVIEW_ROUTER_LISTEN"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("router", help="run the stack's Zenoh router (multicast scouting off)")
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to listen on (repeat; default {DEFAULT_ROUTER_ENDPOINT}); "
        f"${EXTRA_LISTEN_VARIABLE} adds more (separated by spaces or commas)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another router to link to (repeat)",
    )
    parser.add_argument(
        "--access-control",
        default=os.environ.get(ACCESS_CONTROL_VARIABLE) or None,
        metavar="FILE",
        help=f"require users and passwords from this credentials file and apply the service list's "
        f"access-control list (default ${ACCESS_CONTROL_VARIABLE}; unset: off)",
    )
    parser.add_argument(
        "--services",
        type=Path,
        default=None,
        metavar="FILE",
        help="the service list the access-control list comes from (default: the checkout's)",
    )
    parser.add_argument(
        "--link-user",
        default=None,
        metavar="USER",
        help="with --access-control: the user (under `routers` of the file) to present to --connect routers",
    )
    parser.add_argument("--tls-ca", default=None, metavar="PEM", help="CA certificate for tls/ endpoints")
    parser.add_argument("--tls-certificate", default=None, metavar="PEM", help="this router's certificate")
    parser.add_argument("--tls-key", default=None, metavar="PEM", help="this router's private key")
    parser.add_argument(
        "--tls-mutual", action="store_true", help="ask every tls/ peer for a certificate of the CA (mTLS)"
    )
    parser.set_defaults(func=run)


def _tls(args: argparse.Namespace) -> TlsFiles | None:
    given = (args.tls_certificate, args.tls_key)
    if args.tls_ca is None:
        if any(value is not None for value in given) or args.tls_mutual:
            raise ConfigError("--tls-ca: needed with --tls-certificate, --tls-key and --tls-mutual")
        return None
    try:
        return TlsFiles(
            root_ca_certificate=args.tls_ca,
            certificate=args.tls_certificate,
            private_key=args.tls_key,
            mutual=args.tls_mutual,
        )
    except ValidationError as exc:
        raise ConfigError(f"--tls: {describe_validation_error(exc)}") from None


def _access_control(args: argparse.Namespace) -> AccessControl | None:
    if args.access_control is None:
        if args.link_user is not None:
            raise ConfigError("--link-user: needs --access-control (the file holds its password)")
        return None
    services = args.services if args.services is not None else find_root() / SERVICE_LIST
    users = load_credentials_file(args.access_control)
    return AccessControl(users, load_service_list(services), source=str(services), link_user=args.link_user)


def run(args: argparse.Namespace) -> int:
    extra = os.environ.get(EXTRA_LISTEN_VARIABLE, "").replace(",", " ").split()
    # --listen (or its default), then the environment's; an endpoint given twice is listened on once.
    listen = list(dict.fromkeys([*(args.listen or [DEFAULT_ROUTER_ENDPOINT]), *extra]))
    try:
        config = router_config(*listen, connect=tuple(args.connect), tls=_tls(args))
    except ValidationError as exc:
        text = f"--{describe_validation_error(exc)}"
        if text.startswith("--listen") and extra:
            text += f" (--listen and ${EXTRA_LISTEN_VARIABLE} together: {' '.join(listen)})"
        raise ConfigError(text) from None
    access = _access_control(args)

    def ready(_session: object) -> None:
        guarded = "" if access is None else f" (access control: {args.access_control})"
        print(f"router listening on {', '.join(config.listen)}{guarded}", flush=True)

    # SIGTERM (docker stop, the launcher) stops it as Ctrl-C does: the session closes, exit status 0.
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda _signum, _frame: stop.set())
    try:
        with contextlib.ExitStack() as stack:
            secured: ZenohConfig = config
            if access is not None:
                secured = stack.enter_context(access.router_config(config))
            run_router(secured, stop=stop, on_ready=ready)
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0
