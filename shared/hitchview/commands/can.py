"""`hitchview can decode` and `hitchview can gateway`.

`hitchview can decode LOG (--imu tractor=0x80 --imu trailer=0x81 | --vehicle CONFIG) [--json]`
decodes the J1939 IMU orientation frames (VDS + VDS2) of a CAN log into FLU orientation samples:
one line per sample on stdout (JSON objects with --json, a table otherwise) and a last summary line
on stderr counting decoded, ignored and rejected frames. With --vehicle the IMUs (source addresses
and mounting rotations) come from the vehicle file.

`hitchview can gateway --vehicle CONFIG (--interface NAME --channel CH | --log FILE [--realtime] |
--zenoh-bus BUS) [--connect ENDPOINT] [--max-seconds S]` runs the can-gateway service
(`hitchview.nodes.can_gateway.service`, the same as `services/can-gateway/main.py`) on settings built from its
options, as a client of the stack's router (--connect, default $HITCHVIEW_ROUTER as the services
take it), multicast scouting off; unlike the service, it fails at once when the router is not up.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, TextIO

from pydantic import ValidationError

from hitchview.can.inputs import log_messages
from hitchview.can.j1939 import ImuDecoder, ImuMount, imu_mounts
from hitchview.config.validation import describe_validation_error
from hitchview.config.vehicle import VehicleConfig, load_vehicle
from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import BODIES, J1939_MAX_SOURCE_ADDRESS, NS_PER_S
from hitchview.errors import ConfigError

if TYPE_CHECKING:
    from hitchview.nodes.can_gateway.service import CanGatewaySettings

TABLE_HEADER = f"{'t_s':>18}  {'frame':<8} {'roll_deg':>10} {'pitch_deg':>10} {'yaw_deg':>10}"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser("can", help="CAN / J1939 tools")
    tools = parser.add_subparsers(dest="can_command", metavar="TOOL", required=True)
    decode = tools.add_parser(
        "decode",
        help="decode J1939 IMU orientation frames of a CAN log (candump .log, .asc, .blf)",
        description=(
            "Decode VDS (PGN 65256) + VDS2 (PGN 64905) frames into FLU roll/pitch/yaw per IMU. "
            "Other groups, other source addresses, short frames and not-available values give no sample."
        ),
    )
    decode.add_argument("log", help="CAN log file (candump -L .log, .asc, .blf)")
    decode.add_argument(
        "--imu",
        action="append",
        default=[],
        metavar="BODY=ADDRESS",
        help="an IMU: body (tractor|trailer) = J1939 source address (e.g. tractor=0x80); repeatable",
    )
    decode.add_argument(
        "--vehicle",
        metavar="CONFIG",
        help="take the IMUs (source addresses, mounting rotations) from this vehicle file (a path or a "
        "shipped name) instead of --imu",
    )
    decode.add_argument("--json", action="store_true", help="one JSON object per sample")
    decode.add_argument("--realtime", action="store_true", help="pace the frames like the recording")
    decode.set_defaults(func=run)
    _register_gateway(tools)


def _register_gateway(tools: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from hitchview.transport import DEFAULT_ROUTER_ENDPOINT

    gateway = tools.add_parser(
        "gateway",
        help="run the can-gateway: IMU orientations, raw frame batches and health over Zenoh",
        description=(
            "Decode the vehicle's J1939 IMUs from a CAN bus, a log file or a remote bus (CanFrameBatch "
            "on Zenoh) and publish hitchview/<vehicle>/imu/<body>/orientation, "
            "hitchview/<vehicle>/can/<bus>/frames (local inputs only) and "
            "hitchview/<vehicle>/health/can-gateway, as a client of the stack's router."
        ),
    )
    gateway.add_argument(
        "--vehicle", required=True, metavar="CONFIG", help="vehicle file (its imus): a path or a shipped name"
    )
    source = gateway.add_mutually_exclusive_group(required=True)
    source.add_argument("--interface", metavar="NAME", help="python-can interface, e.g. socketcan")
    source.add_argument("--log", metavar="FILE", help="CAN log file to replay (candump .log, .asc, .blf)")
    source.add_argument("--zenoh-bus", metavar="BUS", help="remote bus: the CanFrameBatches of BUS on Zenoh")
    gateway.add_argument("--channel", metavar="CH", help="channel of --interface, e.g. can0")
    gateway.add_argument("--realtime", action="store_true", help="with --log: pace frames like the recording")
    gateway.add_argument(
        "--bus",
        metavar="NAME",
        help="bus name in the frames key (default: the channel; can0 for --log)",
    )
    gateway.add_argument(
        "--connect",
        default=os.environ.get("HITCHVIEW_ROUTER") or DEFAULT_ROUTER_ENDPOINT,
        metavar="ENDPOINT",
        help="the router's endpoint, one per vehicle (default $HITCHVIEW_ROUTER or %(default)s)",
    )
    gateway.add_argument("--max-seconds", type=float, metavar="S", help="stop after S seconds")
    gateway.add_argument(
        "--wait-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="before reading the input, wait up to S seconds for subscribers (replays into a recorder)",
    )
    gateway.set_defaults(func=run_gateway)


def parse_imu_arguments(values: Sequence[str]) -> dict[int, ImuMount]:
    """{source_address: ImuMount} from "body=address" strings; ConfigError names a bad one."""
    if not values:
        raise ConfigError("--imu: give at least one IMU, e.g. --imu tractor=0x80 --imu trailer=0x81")
    imus: dict[int, ImuMount] = {}
    for value in values:
        body, sep, address_text = value.partition("=")
        body = body.strip()
        if not sep or body not in BODIES:
            raise ConfigError(f"--imu {value!r}: expected BODY=ADDRESS with BODY one of {BODIES}")
        try:
            address = int(address_text.strip(), 0)
        except ValueError:
            raise ConfigError(f"--imu {value!r}: address {address_text!r} is not an integer") from None
        if not 0 <= address <= J1939_MAX_SOURCE_ADDRESS:
            raise ConfigError(f"--imu {value!r}: address must be 0..{J1939_MAX_SOURCE_ADDRESS}")
        if address in imus:
            raise ConfigError(f"--imu {value!r}: source address {address:#x} given twice")
        if any(mount.body == body for mount in imus.values()):
            raise ConfigError(f"--imu {value!r}: body {body!r} given twice")
        imus[address] = ImuMount(body)
    return imus


def sample_record(sample: ImuSample) -> dict[str, float | str]:
    """The JSON record of one sample: t in seconds (the log's time stamp), angles FLU degrees."""
    return {
        "t": sample.stamp_ns / NS_PER_S,
        "frame": sample.frame_id,
        "roll_deg": sample.roll_deg,
        "pitch_deg": sample.pitch_deg,
        "yaw_deg": sample.yaw_deg,
    }


def _write_table_row(out: TextIO, sample: ImuSample) -> None:
    out.write(
        f"{sample.stamp_ns / NS_PER_S:18.6f}  {sample.frame_id:<8} {sample.roll_deg:10.4f} "
        f"{sample.pitch_deg:10.4f} {sample.yaw_deg:10.4f}\n"
    )


def mounts_from_arguments(imu_values: Sequence[str], vehicle_path: str | None) -> dict[int, ImuMount]:
    """The IMUs from exactly one of --imu (repeatable) and --vehicle; ConfigError otherwise."""
    if imu_values and vehicle_path is not None:
        raise ConfigError("give either --imu or --vehicle, not both")
    if vehicle_path is None:
        if not imu_values:
            raise ConfigError("--imu or --vehicle: give the IMUs, e.g. --vehicle wheel-loader")
        return parse_imu_arguments(imu_values)
    return vehicle_mounts(load_vehicle(vehicle_path), vehicle_path)


def vehicle_mounts(vehicle: VehicleConfig, vehicle_path: str) -> dict[int, ImuMount]:
    """`imu_mounts(vehicle)`, with the error naming the file when it lists no IMU."""
    if not vehicle.imus:
        raise ConfigError(f"{vehicle_path}: imus: no IMU configured (expected at least one)")
    return imu_mounts(vehicle)


def run(args: argparse.Namespace) -> int:
    imus = mounts_from_arguments(args.imu, args.vehicle)
    decoder = ImuDecoder(imus)
    out = sys.stdout
    if not args.json:
        out.write(TABLE_HEADER + "\n")
    n_samples = 0
    for sample in decoder.samples(log_messages(args.log, realtime=args.realtime)):
        n_samples += 1
        if args.json:
            out.write(json.dumps(sample_record(sample)) + "\n")
        else:
            _write_table_row(out, sample)
    out.flush()
    counts = decoder.counts
    if args.json:
        summary = {"summary": {"samples": n_samples, **counts.as_dict()}}
        print(json.dumps(summary), file=sys.stderr)
    else:
        print(
            f"{n_samples} samples; frames: {counts.decoded} decoded, {counts.ignored} ignored, "
            f"{counts.rejected} rejected ({counts.rejected_short} short, "
            f"{counts.rejected_not_available} not available, {counts.rejected_malformed} malformed), "
            f"{counts.unpaired} unpaired halves",
            file=sys.stderr,
        )
    return 0


# --- gateway ------------------------------------------------------------------------------------------
def _check_gateway_arguments(args: argparse.Namespace) -> None:
    """Cross-option checks argparse cannot express, named by their options."""
    if args.interface is not None and args.channel is None:
        raise ConfigError("--interface needs --channel, e.g. --interface socketcan --channel can0")
    if args.interface is None and args.channel is not None:
        raise ConfigError("--channel is only for --interface")
    if args.realtime and args.log is None:
        raise ConfigError("--realtime is only for --log")
    if args.zenoh_bus is not None and args.bus is not None and args.bus != args.zenoh_bus:
        raise ConfigError("--bus: with --zenoh-bus the bus is the one given there")
    if args.max_seconds is not None and not args.max_seconds > 0.0:
        raise ConfigError(f"--max-seconds {args.max_seconds}: expected > 0")
    if args.wait_subscribers < 0.0:
        raise ConfigError(f"--wait-subscribers {args.wait_subscribers}: expected >= 0")


def gateway_settings(args: argparse.Namespace) -> CanGatewaySettings:
    """The can-gateway service's settings for `hitchview can gateway`'s options."""
    from hitchview.nodes.can_gateway.service import CanGatewaySettings

    _check_gateway_arguments(args)
    if args.zenoh_bus is not None:
        source: dict[str, object] = {"kind": "remote", "bus": args.zenoh_bus}
    elif args.log is not None:
        source = {"kind": "log", "path": args.log, "realtime": args.realtime}
    else:
        source = {"kind": "interface", "interface": args.interface, "channel": args.channel}
    data = {
        "vehicle": args.vehicle,
        "router": args.connect,
        # The command fails at once when the router is not up (a service waits for it instead).
        "connect_timeout_s": 0.0,
        "input": source,
        "bus": None if args.zenoh_bus is not None else args.bus,
        "max_seconds": args.max_seconds,
        "wait_subscribers_s": args.wait_subscribers,
    }
    try:
        return CanGatewaySettings.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"options: {describe_validation_error(exc, data)}") from None


def run_gateway(args: argparse.Namespace) -> int:
    # Imported here: `hitchview can decode` needs neither zenoh nor the service runtime.
    from hitchview.nodes.can_gateway.service import CanGatewayService
    from hitchview.service import ServiceContext, serve, stop_on_signals

    settings = gateway_settings(args)

    def ready(ctx: ServiceContext) -> None:
        print(
            f"can-gateway: vehicle {ctx.vehicle_name}, input {settings.input.describe()}, "
            f"publishing under hitchview/{ctx.vehicle_name}/",
            file=sys.stderr,
            flush=True,
        )

    stop = threading.Event()
    with stop_on_signals(stop):  # SIGTERM (docker stop) and Ctrl-C end it cleanly
        service = serve(CanGatewayService, settings, stop, on_ready=ready)
    print(
        "can-gateway: " + ", ".join(f"{name} {value}" for name, value in service.final_counters.items()),
        file=sys.stderr,
    )
    return 0
