"""`hitchview view`: the live view of a running stack, saved as `.rrd` or served (`hitchview.view`)."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import urllib.parse
from collections.abc import Mapping
from pathlib import Path
from types import FrameType

from hitchview.config.vehicle import SIM_VEHICLE_NAME, load_vehicle
from hitchview.errors import ConfigError, HitchviewError
from hitchview.service.runtime import connect
from hitchview.service.settings import load_settings
from hitchview.transport.config import DEFAULT_ROUTER_ENDPOINT
from hitchview.transport.security import load_credentials_file
from hitchview.view import ViewSettings, import_viewer

# rerun's default port of the web viewer (serve_web_viewer with web_port None).
DEFAULT_WEB_PORT = 9090


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "view",
        help="the live view with Rerun: save a running stack's view as .rrd or serve the web viewer",
        description=(
            "Subscribes to a running stack and logs the BEV, the camera images (downscaled), the "
            "bodies as boxes with the camera frustums, and the time series of the IMUs' angles, the "
            "fused articulation, the yaw bias and the visual estimates to Rerun, rate-limited so "
            "that memory stays bounded. Prints its counters as one JSON line when it stops."
        ),
    )
    parser.add_argument(
        "--connect",
        default=None,
        metavar="ENDPOINT",
        help=f"the router (default $HITCHVIEW_ROUTER, else the settings', else {DEFAULT_ROUTER_ENDPOINT})",
    )
    parser.add_argument(
        "--vehicle", default=None, help=f"vehicle file: a path or a shipped name (default {SIM_VEHICLE_NAME})"
    )
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--save", type=Path, metavar="FILE.rrd", help="write the view into this file")
    target.add_argument("--serve", action="store_true", help="serve rerun's gRPC server and web viewer")
    parser.add_argument(
        "--grpc-port", type=int, default=None, help="with --serve: the gRPC port (default 9876)"
    )
    parser.add_argument(
        "--web-port", type=int, default=None, help="with --serve: the web viewer's port (default 9090)"
    )
    parser.add_argument("--no-web", action="store_true", help="with --serve: the gRPC server only")
    parser.add_argument(
        "--keep-existing",
        action="store_true",
        help="with --save: never overwrite; an existing FILE.rrd makes it FILE-1.rrd, FILE-2.rrd, ...",
    )
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S", help="seconds to run (default: until Ctrl-C)"
    )
    parser.add_argument(
        "--credentials",
        type=Path,
        default=None,
        metavar="FILE",
        help="with the router's access control on: the credentials file to log in from, as --user",
    )
    parser.add_argument(
        "--user", default=None, help="with --credentials: the user (default: the file's first reader)"
    )
    parser.add_argument(
        "--settings",
        type=Path,
        default=None,
        metavar="FILE.yaml",
        help="ViewSettings (rates, sizes, memory limit)",
    )
    parser.set_defaults(func=run)


def free_rrd_path(path: Path) -> Path:
    """`path`, or the first of `<stem>-1.rrd`, `<stem>-2.rrd`, ... beside it that does not exist."""
    candidate, n = path, 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")
    return candidate


def settings_from_args(args: argparse.Namespace, environ: Mapping[str, str] | None = None) -> ViewSettings:
    """The settings file (or the defaults), then `environ`'s HITCHVIEW_<FIELD> variables (as every
    service reads them: $HITCHVIEW_ROUTER, $HITCHVIEW_VEHICLE), then the command line's --connect
    and --vehicle on top."""
    data = load_settings(ViewSettings, args.settings, environ).model_dump()
    if args.connect is not None:
        data["router"] = args.connect
    if args.vehicle is not None:
        data["vehicle"] = args.vehicle
    if args.credentials is not None:
        data["bus_credentials"] = str(args.credentials)
    return ViewSettings.model_validate(data)


def view_user(args: argparse.Namespace, settings: ViewSettings) -> str | None:
    """Who the view logs in as: --user, else the credentials file's first read-only user."""
    if settings.bus_credentials is None:
        return None
    if args.user is not None:
        return str(args.user)
    readers = load_credentials_file(settings.bus_credentials).readers
    if not readers:
        raise ConfigError(f"{settings.bus_credentials}: readers: expected a read-only user for the view")
    return next(iter(readers))


def run(args: argparse.Namespace) -> int:
    if args.save is not None and args.save.suffix != ".rrd":
        raise HitchviewError(f"--save {args.save}: expected a file name ending in .rrd")
    if args.save is not None and args.keep_existing:
        # A supervised viewer restarted after a crash must not overwrite what it wrote before.
        args.save = free_rrd_path(args.save)
    viewer_module = import_viewer()  # a clear error without the `view` extra, before connecting
    settings = settings_from_args(args, os.environ)
    vehicle = load_vehicle(settings.vehicle)
    stop = threading.Event()

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        session = connect(settings, stop, user=view_user(args, settings))
        if session is None:
            return 0
        with session:
            if args.save is not None:
                target = viewer_module.SaveTarget(args.save)
            else:
                target = viewer_module.ServeTarget(args.grpc_port, args.web_port, serve_web=not args.no_web)
            viewer = viewer_module.Viewer(session, vehicle, settings, target)
            try:
                _announce(viewer, args)
                stop.wait(args.duration)
            finally:
                viewer.close()
            print(
                json.dumps(
                    {"view": args.save.as_posix() if args.save else viewer.server_uri, **viewer.counters()}
                ),
                flush=True,
            )
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def _announce(viewer: object, args: argparse.Namespace) -> None:
    if args.save is not None:
        print(f"hitchview view: writing {args.save} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        return
    uri = getattr(viewer, "server_uri", None)
    lines = [f"hitchview view: gRPC server {uri}"]
    if not args.no_web:
        port = args.web_port if args.web_port is not None else DEFAULT_WEB_PORT
        # '+' in a query means a space: the scheme's plus sign goes percent-encoded.
        lines.append(f"web viewer: http://localhost:{port}/?url={urllib.parse.quote(str(uri), safe=':/')}")
    print("\n".join(lines), file=sys.stderr, flush=True)
