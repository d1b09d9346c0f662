"""Names and constants of the whole project, each defined once (../shared/conventions.md)."""

from __future__ import annotations

import time
from typing import Final, Literal

__all__ = [
    "BODIES",
    "CAN_BATCH_PERIOD_NS",
    "CAN_CLASSIC_MAX_DATA_LEN",
    "CAN_EXTENDED_ID_MAX",
    "CAN_FD_MAX_DATA_LEN",
    "CAN_STANDARD_ID_MAX",
    "DECODE_SCALES",
    "DEFAULT_CAN_BUS",
    "FRAME_BEV",
    "FRAME_HITCH",
    "FRAME_TRACTOR",
    "FRAME_TRAILER",
    "FRAME_WORLD",
    "J1939_GLOBAL_ADDRESS",
    "J1939_MAX_SOURCE_ADDRESS",
    "J1939_NULL_ADDRESS",
    "MS_PER_S",
    "NS_PER_MS",
    "NS_PER_S",
    "NS_PER_US",
    "US_PER_MS",
    "US_PER_S",
    "BodyName",
    "now_ns",
]

# --- Frames ---------------------------------------------------------------------------------------------
BodyName = Literal["tractor", "trailer"]
"""A vehicle body: the front (driver's) body and the rear one; also their frame names."""
BODIES: Final[tuple[BodyName, ...]] = ("tractor", "trailer")
FRAME_TRACTOR: Final = "tractor"
FRAME_TRAILER: Final = "trailer"
# Rigid offset on the tractor with the tractor's orientation; the trailer's pivot.
FRAME_HITCH: Final = "hitch"
# Origin at the tractor origin, z up along gravity, x along the tractor's heading on the level plane.
FRAME_BEV: Final = "bev"
# The IMUs' level frame (yaw from north); only the simulator knows the tractor's pose in it.
FRAME_WORLD: Final = "world"

# --- Time -----------------------------------------------------------------------------------------------
NS_PER_S: Final = 1_000_000_000
NS_PER_MS: Final = 1_000_000
NS_PER_US: Final = 1_000
US_PER_S: Final = 1_000_000
US_PER_MS: Final = 1_000
MS_PER_S: Final = 1_000


def now_ns() -> int:
    """Wall-clock time, ns since the Unix epoch (the stamp base of every message)."""
    return time.time_ns()


# --- CAN and J1939 --------------------------------------------------------------------------------------
# The bus name a single-bus vehicle (or a log file) gets in the `can/<bus>/frames` key.
DEFAULT_CAN_BUS: Final = "can0"
# The key table's "100 Hz (10 ms batches)": a CanFrameBatch spans at most this much frame time, ns.
CAN_BATCH_PERIOD_NS: Final = 10_000_000
# 11-bit / 29-bit identifiers; payloads of classic CAN and CAN FD, bytes.
CAN_STANDARD_ID_MAX: Final = 0x7FF
CAN_EXTENDED_ID_MAX: Final = 0x1FFF_FFFF
CAN_CLASSIC_MAX_DATA_LEN: Final = 8
CAN_FD_MAX_DATA_LEN: Final = 64
# J1939 source addresses: 254 is the null address, 255 the global one; devices have 0..253.
J1939_MAX_SOURCE_ADDRESS: Final = 253
J1939_NULL_ADDRESS: Final = 0xFE
J1939_GLOBAL_ADDRESS: Final = 0xFF


# --- Images ---------------------------------------------------------------------------------------------
# Scales a camera image may be decoded at (its width and height divided by these): the ones OpenCV
# decodes a JPEG at directly. The renderer chooses among them; the image adapters decode at them.
DECODE_SCALES: Final[tuple[int, ...]] = (1, 2, 4, 8)
