"""`hitchview bench sim [--frames N] [--world W ...] [--size WxH] [--threads N] [--json]`."""

from __future__ import annotations

import argparse

from hitchview.benchmarks import sim
from hitchview.config.vehicle import SIM_VEHICLE_NAME
from hitchview.sim.worlds import WORLD_NAMES


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected WxH, e.g. 480x480") from exc
    if width <= 0 or height <= 0:
        raise argparse.ArgumentTypeError(f"size {text!r}: width and height must be positive")
    return width, height


def register(benches: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = benches.add_parser("sim", help="live ray-cast camera rendering speed")
    parser.add_argument("--frames", type=int, default=sim.DEFAULT_FRAMES, help="timed frames per world")
    parser.add_argument(
        "--world", choices=WORLD_NAMES, action="append", help="world to render (repeatable; default: all)"
    )
    parser.add_argument("--size", type=_size, default=sim.DEFAULT_SIZE, help="camera image size WxH")
    parser.add_argument(
        "--vehicle", default=SIM_VEHICLE_NAME, help="vehicle file: a path or a shipped vehicle's name"
    )
    parser.add_argument("--threads", type=int, default=2, help="render threads")
    parser.add_argument("--json", action="store_true", help="last line: one JSON object of figures")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    options = sim.SimBenchOptions(
        vehicle=args.vehicle,
        frames=args.frames,
        worlds=tuple(args.world or ()),
        size_px=tuple(args.size),
        threads=args.threads,
        json=args.json,
    )
    return sim.main(options)
