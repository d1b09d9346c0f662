"""A third-party subscriber: the fused orientation and the BEV from a running HitchView stack.

Needs only `eclipse-zenoh` and the message classes (`hitchview.msgs.v1`, generated from schemas/,
plus Foxglove's `foxglove-schemas-protobuf`); nothing else of HitchView. Run beside the stack:

    python3 examples/subscribe.py --router tcp/127.0.0.1:7447 --vehicle sim-tractor-trailer

Keys: hitchview/<vehicle>/orientation/fused (hitchview.v1.FusedOrientation) and
hitchview/<vehicle>/bev/image (foxglove.CompressedImage, JPEG) with hitchview/<vehicle>/bev/metadata
(hitchview.v1.BevFrameMetadata). Multicast scouting is off: the router's endpoint is explicit.
"""

from __future__ import annotations

import argparse
import json
import threading

import zenoh
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from hitchview.msgs.v1.orientation_pb2 import FusedOrientation

STATUS_NAMES = {value: name for name, value in FusedOrientation.Status.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--router", default="tcp/127.0.0.1:7447", help="the stack's router endpoint")
    parser.add_argument("--vehicle", default="sim-tractor-trailer", help="the vehicle name in the keys")
    parser.add_argument("--count", type=int, default=10, help="stop after this many BEV images (0: never)")
    parser.add_argument("--timeout", type=float, default=60.0, help="give up after this many seconds")
    args = parser.parse_args()

    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("connect/endpoints", json.dumps([args.router]))
    config.insert_json5("scouting/multicast/enabled", "false")
    done = threading.Event()
    seen = {"bev": 0}
    # Zenoh calls back on several threads: one line at a time, or two could interleave.
    lock = threading.Lock()

    def say(line: str) -> None:
        with lock:
            print(line, flush=True)

    def on_fused(sample: zenoh.Sample) -> None:
        msg = FusedOrientation.FromString(sample.payload.to_bytes())
        status = STATUS_NAMES.get(msg.status, "?").removeprefix("STATUS_").lower()
        say(f"fused {msg.stamp_ns}: articulation yaw {msg.relative.yaw_deg:.2f} deg, {status}")

    def on_bev(sample: zenoh.Sample) -> None:
        msg = CompressedImage.FromString(sample.payload.to_bytes())
        say(f"bev {msg.timestamp.seconds}.{msg.timestamp.nanos:09d}: {msg.format}, {len(msg.data)} bytes")
        with lock:
            seen["bev"] += 1
            if args.count and seen["bev"] >= args.count:
                done.set()

    prefix = f"hitchview/{args.vehicle}"
    with zenoh.open(config) as session:
        fused = session.declare_subscriber(f"{prefix}/orientation/fused", on_fused)
        bev = session.declare_subscriber(f"{prefix}/bev/image", on_bev)
        done.wait(args.timeout)
        fused.undeclare()
        bev.undeclare()
    return 0 if done.is_set() or not args.count else 1


if __name__ == "__main__":
    raise SystemExit(main())
