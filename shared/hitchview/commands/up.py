"""`hitchview up`: the whole stack as processes on this machine (`hitchview.stack.launcher`)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from types import FrameType

from hitchview.config.vehicle import SIM_VEHICLE_NAME
from hitchview.sim.motion import MANOEUVRES
from hitchview.sim.worlds import WORLD_NAMES
from hitchview.stack.launcher import DEFAULT_MANOEUVRE, DEFAULT_WORLD, Launcher, LaunchOptions
from hitchview.transport.config import DEFAULT_ROUTER_ENDPOINT
from hitchview.view import import_viewer

UP_HELP = "run the router and every service on this machine (default: the simulated vehicle)"
UP_DESCRIPTION = (
    "Starts the router and the services of services/services.yaml as processes, restarts a "
    "crashed one with backoff, stops them all after --duration or Ctrl-C and prints a summary "
    "(BEV fps, latency, fusion status, restarts; on the simulator, the articulation error against "
    "its truth and the share of its ground marks found in the BEV)."
)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    add_arguments(subparsers.add_parser("up", help=UP_HELP, description=UP_DESCRIPTION))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`hitchview up`'s options and its `run` on `parser` (`hitchview demo` is the same command)."""
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--replay", type=Path, metavar="FILE.mcap", help="replay a recording instead of the simulator"
    )
    source.add_argument(
        "--external-sensors",
        action="store_true",
        help="no simulator, replay or camera agents: another program publishes the camera and CAN keys",
    )
    parser.add_argument("--world", choices=WORLD_NAMES, default=DEFAULT_WORLD, help="the simulator's world")
    parser.add_argument(
        "--manoeuvre", choices=MANOEUVRES, default=DEFAULT_MANOEUVRE, help="the simulator's drive"
    )
    parser.add_argument("--vehicle", default=SIM_VEHICLE_NAME, help="vehicle file: a path or a shipped name")
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S", help="seconds to run (default: until Ctrl-C)"
    )
    parser.add_argument(
        "--record", type=Path, metavar="FILE.mcap", help="record every key into this MCAP file"
    )
    parser.add_argument(
        "--rerun",
        type=Path,
        metavar="FILE.rrd",
        help="record the live view (hitchview view, needs hitchview[view]) into this Rerun file",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("out/up"), help="folder for the logs and summary.json"
    )
    parser.add_argument("--listen", default=DEFAULT_ROUTER_ENDPOINT, help="the router's endpoint")
    parser.add_argument("--root", type=Path, default=None, help="the project root (default: this checkout)")
    parser.add_argument(
        "--access-control",
        type=Path,
        default=None,
        metavar="FILE",
        help="credentials file: the router requires its users and applies the access-control list "
        "(deploy/security/README.md)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.rerun is not None:
        import_viewer()  # without the `view` extra: one line now, not a viewer that crash-loops
    options = LaunchOptions(
        out=args.out,
        vehicle=args.vehicle,
        world=args.world,
        manoeuvre=args.manoeuvre,
        replay=args.replay,
        external_sensors=args.external_sensors,
        duration_s=args.duration,
        record=args.record,
        rerun=args.rerun,
        listen=args.listen,
        root=args.root,
        access_control=args.access_control,
    )
    launcher = Launcher(options)

    def stop(signum: int, _frame: FrameType | None) -> None:
        launcher.stop_event.set()

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    names = ", ".join(entry.name for entry in launcher.entries)
    print(
        f"hitchview up: router on {options.listen}; {names}; logs in {options.out / 'logs'}", file=sys.stderr
    )
    try:
        launcher.start()
        launcher.run()
    finally:
        figures = launcher.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    options.out.mkdir(parents=True, exist_ok=True)
    (options.out / "summary.json").write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    print(_summary_text(figures))
    print(f"summary: {options.out / 'summary.json'}; logs: {options.out / 'logs'}")
    if options.record is not None:
        print(f"recording: {options.record}")
    if options.rerun is not None:
        print(f"rerun: {options.rerun}")
    return 0


def _summary_text(figures: dict[str, object]) -> str:
    lines = [
        f"hitchview up ({figures.get('mode')}, {figures.get('vehicle')}, {figures.get('run_s')} s)",
        f"  BEV: {figures.get('bev_frames')} frames, {figures.get('bev_fps')} fps, "
        f"latency p50 {figures.get('latency_ms_p50')} ms, p99 {figures.get('latency_ms_p99')} ms",
        f"  fusion: {figures.get('fusion_status')}; articulation error against the truth: rms "
        f"{figures.get('articulation_error_rms_deg')} deg, "
        f"max {figures.get('articulation_error_max_deg')} deg "
        f"({figures.get('articulation_compared')} outputs)",
        f"  ground marks found in the BEV: {_share(figures.get('marks_found_share'))}, median error "
        f"{figures.get('marks_error_cm_median')} cm ({figures.get('marks_frames')} BEVs checked)",
        f"  bev-renderer per frame (wall, mean over the run): {_stages(figures.get('renderer_ms_per_bev'))}",
        f"  restarts: {figures.get('restarts')}",
        f"  health: {figures.get('health')}",
    ]
    return "\n".join(lines)


def _stages(value: object) -> str:
    if not isinstance(value, dict) or all(ms is None for ms in value.values()):
        return "none yet"
    return ", ".join(f"{stage} {ms} ms" for stage, ms in value.items())


def _share(value: object) -> str:
    return f"{value:.0%}" if isinstance(value, float) else str(value)
