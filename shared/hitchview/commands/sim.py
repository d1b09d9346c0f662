"""`hitchview sim render WORLD [--manoeuvre NAME] [--vehicle CONFIG] [--duration S] [--fps F]
[--size WxH] [--seed N] [--site NAME] [--imu-dropout P] --out FILE.mcap`: a simulated drive into MCAP."""

from __future__ import annotations

import argparse
import re

from hitchview.config.vehicle import SIM_VEHICLE_NAME, load_vehicle
from hitchview.errors import ConfigError
from hitchview.sim.motion import MANOEUVRES
from hitchview.sim.recording import write_mcap
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.sim.worlds import WORLD_NAMES

_SIZE_RE = re.compile(r"^(\d+)x(\d+)$")


def _size(text: str) -> tuple[int, int]:
    match = _SIZE_RE.match(text)
    if not match or int(match.group(1)) == 0 or int(match.group(2)) == 0:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 480x480, got {text!r}")
    return int(match.group(1)), int(match.group(2))


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("sim", help="the simulator: render scenarios")
    commands = parser.add_subparsers(dest="sim_command", metavar="COMMAND", required=True)
    render = commands.add_parser(
        "render",
        help="render a world + vehicle + manoeuvre into an MCAP recording",
        description="Camera images (JPEG), IMU J1939 frames and ground truth (poses, BEV) into MCAP, "
        "on the live system's keys and schemas.",
    )
    render.add_argument("world", choices=WORLD_NAMES)
    render.add_argument("--manoeuvre", choices=MANOEUVRES, default="straight")
    render.add_argument(
        "--vehicle",
        default=SIM_VEHICLE_NAME,
        help=f"vehicle file: a path, or a shipped vehicle's name (default: {SIM_VEHICLE_NAME})",
    )
    render.add_argument("--duration", type=float, default=10.0, help="seconds (default 10)")
    render.add_argument("--fps", type=float, default=10.0, help="camera frames per second (default 10)")
    render.add_argument(
        "--size", type=_size, default=None, help="camera image size WxH (default: the vehicle's)"
    )
    render.add_argument("--seed", type=int, default=0)
    render.add_argument("--site", default="start", help="where the vehicle starts (default: start)")
    render.add_argument(
        "--imu-dropout", type=float, default=0.0, help="probability that an IMU sample is lost"
    )
    render.add_argument("--out", required=True, help="output .mcap")
    render.set_defaults(func=run_render)


def run_render(args: argparse.Namespace) -> int:
    if not args.duration >= 0.0 or not args.fps > 0.0:
        raise ConfigError("--duration must be >= 0 and --fps > 0")
    vehicle = load_vehicle(args.vehicle)
    try:
        scenario = Scenario(
            ScenarioConfig(
                world=args.world,
                vehicle=vehicle,
                manoeuvre=args.manoeuvre,
                duration_s=args.duration,
                fps=args.fps,
                seed=args.seed,
                site=args.site,
                size=args.size,
                imu_dropout_probability=args.imu_dropout,
            )
        )
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    try:
        stats = write_mcap(scenario, args.out)
    finally:
        scenario.close()
    print(
        f"{args.out}: {stats.frames} frames x {len(vehicle.cameras)} cameras, {stats.messages} messages, "
        f"{stats.frames_per_s:.1f} frames/s"
    )
    return 0
