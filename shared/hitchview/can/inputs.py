"""CAN frame sources through python-can: live buses and log files, as iterators of `can.Message`.

The seam for the rest of HitchView is "an iterator of can.Message in": `ImuDecoder.samples(frames)`
turns any of these (or raw frame batches from a transport later) into orientation samples.

- `open_bus(interface, channel, **kwargs)`: any python-can interface by its ordinary configuration,
  e.g. `open_bus("socketcan", "can0")`, `open_bus("virtual", "test")` (tests: in-process, no kernel).
- `bus_messages(bus, ...)`: the frames a bus receives, until a stop event / count / idle timeout.
- `log_messages(path, realtime=...)`: frames of a candump .log, .asc, .blf (any `can.LogReader`
  format), as fast as possible or paced like the recording (`can.MessageSync`).
"""

from __future__ import annotations

import sqlite3
import struct
import threading
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
from can.io.blf import BLFParseError

# CanInputError lives in hitchview.errors; re-exported here for code that imported it from this module.
from hitchview.errors import CanInputError

__all__ = ["CanInputError", "bus_messages", "log_messages", "open_bus"]

# Bus.recv blocks at most this long so a stop request is seen promptly.
RECV_POLL_TIMEOUT_S = 0.1
# Paced replay: gaps in the recording longer than this are skipped instead of waited out.
REPLAY_MAX_GAP_S = 5.0
# Paced replay: minimum sleep between frames (python-can's `gap`), keeps 1-ms bursts from spinning.
REPLAY_MIN_SLEEP_S = 0.0001
# What python-can's readers raise on a corrupt or cut log (found by fuzzing every format): a bad
# header or object (BLF), a cut or damaged compressed stream (BLF objects, .gz logs), a file that is
# no database (.db), a line that does not parse (text formats).
_LOG_READ_ERRORS: tuple[type[BaseException], ...] = (
    OSError,
    EOFError,
    ValueError,
    IndexError,
    KeyError,
    struct.error,
    zlib.error,
    sqlite3.Error,
    BLFParseError,
    can.CanError,
)
# Opening one also fails for a format python-can knows but cannot read here (e.g. .mf4 without asammdf).
_LOG_OPEN_ERRORS: tuple[type[BaseException], ...] = (*_LOG_READ_ERRORS, NotImplementedError)


def open_bus(interface: str, channel: str | int | None = None, **kwargs: Any) -> can.BusABC:
    """Open a python-can bus: `can.Bus(interface=interface, channel=channel, **kwargs)`."""
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise CanInputError(f"CAN interface {interface!r} channel {channel!r}: cannot open ({exc})") from exc


def bus_messages(
    bus: can.BusABC,
    stop: threading.Event | None = None,
    max_messages: int | None = None,
    idle_timeout_s: float | None = None,
) -> Iterator[can.Message]:
    """Frames received on `bus`, in arrival order.

    Ends when `stop` is set, after `max_messages`, or after `idle_timeout_s` without a frame (each
    optional; with none of them it runs until the bus fails). The caller owns and shuts down the bus.
    """
    received = 0
    idle_s = 0.0
    while stop is None or not stop.is_set():
        if max_messages is not None and received >= max_messages:
            return
        try:
            message = bus.recv(timeout=RECV_POLL_TIMEOUT_S)
        except can.CanError as exc:
            raise CanInputError(f"CAN bus {bus.channel_info}: receive failed ({exc})") from exc
        if message is None:
            idle_s += RECV_POLL_TIMEOUT_S
            if idle_timeout_s is not None and idle_s >= idle_timeout_s:
                return
            continue
        idle_s = 0.0
        received += 1
        yield message


def log_messages(path: Path | str, realtime: bool = False) -> Iterator[can.Message]:
    """Frames of a CAN log (candump .log, .asc, .blf, ... by extension), with the log's time stamps.

    realtime=True paces them like the recording (gaps over REPLAY_MAX_GAP_S skipped). A missing or
    unreadable file raises CanInputError naming it (also when it fails part way through).
    """
    log_path = Path(path)
    if not log_path.is_file():
        raise CanInputError(f"{log_path}: no such CAN log file")
    try:
        reader = can.LogReader(str(log_path))
    except _LOG_OPEN_ERRORS as exc:
        raise CanInputError(f"{log_path}: cannot read as a CAN log ({_reason(exc)})") from exc
    source: Any = reader
    if realtime:
        source = can.MessageSync(reader, timestamps=True, gap=REPLAY_MIN_SLEEP_S, skip=REPLAY_MAX_GAP_S)
    count = 0
    try:
        with reader:
            for message in source:
                count += 1
                yield message
    except _LOG_READ_ERRORS as exc:
        raise CanInputError(f"{log_path}: unreadable after {count} frames ({_reason(exc)})") from exc


def _reason(exc: BaseException) -> str:
    """One line saying what went wrong: the first line of the message, else the error's kind."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
