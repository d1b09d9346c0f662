"""`hitchview can decode LOG --imu tractor=0x80 --imu trailer=0x81 [--json]`.

Decodes the J1939 IMU orientation frames (VDS + VDS2) of a CAN log into FLU orientation samples:
one line per sample on stdout (JSON objects with --json, a table otherwise) and a last summary line
on stderr counting decoded, ignored and rejected frames.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import TextIO

from hitchview.can.inputs import log_messages
from hitchview.can.j1939 import BODIES, NS_PER_S, ImuDecoder, ImuMount, ImuSample
from hitchview.errors import ConfigError

MAX_SOURCE_ADDRESS = 253  # 254 is the null address, 255 global
TABLE_HEADER = f"{'t_s':>18}  {'frame':<8} {'roll_deg':>10} {'pitch_deg':>10} {'yaw_deg':>10}"


def register(subparsers: argparse._SubParsersAction) -> None:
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
    decode.add_argument("--json", action="store_true", help="one JSON object per sample")
    decode.add_argument("--realtime", action="store_true", help="pace the frames like the recording")
    decode.set_defaults(func=run)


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
        if not 0 <= address <= MAX_SOURCE_ADDRESS:
            raise ConfigError(f"--imu {value!r}: address must be 0..{MAX_SOURCE_ADDRESS}")
        if address in imus:
            raise ConfigError(f"--imu {value!r}: source address {address:#x} given twice")
        if any(mount.body == body for mount in imus.values()):
            raise ConfigError(f"--imu {value!r}: body {body!r} given twice")
        imus[address] = ImuMount(body)  # type: ignore[arg-type]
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


def run(args: argparse.Namespace) -> int:
    imus = parse_imu_arguments(args.imu)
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
