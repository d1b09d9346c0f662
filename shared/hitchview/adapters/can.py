"""CAN frames <-> `hitchview.v1.CanFrameBatch`, exactly (identifier, flags, data, integer ns stamps).

Used by the can-gateway (live and remote buses) and by the simulator's recordings, so a recorded batch
and a live one are the same bytes. Frames the schema cannot carry, and invalid frames in a batch, are
left out and counted, never raised.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass

import can

from hitchview.can.j1939 import StampedMessage, frame_stamp_ns
from hitchview.core.vocabulary import (
    CAN_CLASSIC_MAX_DATA_LEN,
    CAN_EXTENDED_ID_MAX,
    CAN_FD_MAX_DATA_LEN,
    CAN_STANDARD_ID_MAX,
    NS_PER_S,
    now_ns,
)
from hitchview.msgs import CanFrame, CanFrameBatch

__all__ = ["BatchCounts", "batch_from_messages", "messages_from_batch"]

_log = logging.getLogger(__name__)


@dataclass(slots=True)
class BatchCounts:
    """Frames that could not be converted (dropped and counted, never raised)."""

    frames_unencodable: int = 0  # python-can frames the schema cannot carry (batch_from_messages)
    frames_malformed: int = 0  # CanFrames that are no valid CAN frame (messages_from_batch)


def _message_problem(message: can.Message) -> str | None:
    """Why a python-can frame cannot go into a (valid) CanFrameBatch, or None.

    The same rules as a received frame's (`_can_problem`), so a gateway never publishes a frame
    that every receiving gateway would drop as malformed.
    """
    if not message.timestamp > 0.0:
        return "no receive time"
    if message.arbitration_id < 0:
        return f"identifier {message.arbitration_id} is negative"
    return _can_problem(
        message.arbitration_id,
        message.is_extended_id,
        message.is_fd,
        message.is_remote_frame,
        message.is_error_frame,
        len(message.data),
        message.dlc,
    )


def _can_problem(
    arbitration_id: int,
    is_extended_id: bool,
    is_fd: bool,
    is_remote_frame: bool,
    is_error_frame: bool,
    data_len: int,
    dlc: int,
) -> str | None:
    """Why these fields are no valid CAN frame, or None (the checks of python-can's Message(check=True))."""
    id_max = CAN_EXTENDED_ID_MAX if is_extended_id else CAN_STANDARD_ID_MAX
    if arbitration_id > id_max:
        return f"arbitration_id {arbitration_id:#x} exceeds {id_max:#x}"
    max_len = CAN_FD_MAX_DATA_LEN if is_fd else CAN_CLASSIC_MAX_DATA_LEN
    if data_len > max_len:
        return f"{data_len} data bytes, max {max_len}"
    if is_remote_frame:
        if is_error_frame or is_fd:
            return "a remote frame cannot be an error or CAN FD frame"
        if data_len:
            return "a remote frame carries no data"
        if dlc > CAN_CLASSIC_MAX_DATA_LEN:
            return f"remote frame dlc {dlc} exceeds {CAN_CLASSIC_MAX_DATA_LEN}"
    return None


def batch_from_messages(
    messages: Iterable[can.Message],
    bus: str,
    stamp_ns: int | None = None,
    counts: BatchCounts | None = None,
) -> CanFrameBatch:
    """The `CanFrameBatch` of `bus` holding `messages` in order.

    stamp_ns: the batch's stamp (ns since the epoch); None = the oldest frame's, or now when empty.
    A frame's `channel` is kept only when it differs from `bus` (the schema's "empty = the batch's").
    Frames without a receive time or with an identifier / payload the schema rejects are left out
    and counted in `counts.frames_unencodable`, so the batch always encodes.
    """
    batch = CanFrameBatch(frame_id=bus)
    oldest_ns: int | None = None
    for message in messages:
        problem = _message_problem(message)
        if problem is not None:
            if counts is not None:
                counts.frames_unencodable += 1
            _log.debug("%s: frame left out of the batch: %s", bus, problem)
            continue
        frame_ns = frame_stamp_ns(message)
        oldest_ns = frame_ns if oldest_ns is None else min(oldest_ns, frame_ns)
        channel = "" if message.channel is None or str(message.channel) == bus else str(message.channel)
        batch.frames.append(
            CanFrame(
                stamp_ns=frame_ns,
                arbitration_id=message.arbitration_id,
                is_extended_id=message.is_extended_id,
                data=bytes(message.data),
                dlc=message.dlc,
                is_error_frame=message.is_error_frame,
                is_remote_frame=message.is_remote_frame,
                is_fd=message.is_fd,
                channel=channel,
            )
        )
    if stamp_ns is not None:
        batch.stamp_ns = stamp_ns
    else:
        batch.stamp_ns = oldest_ns if oldest_ns is not None else now_ns()
    return batch


def _frame_problem(frame: CanFrame) -> str | None:
    """Why a received CanFrame is no valid CAN frame, or None."""
    if frame.stamp_ns <= 0:
        return "stamp_ns must be > 0"
    return _can_problem(
        frame.arbitration_id,
        frame.is_extended_id,
        frame.is_fd,
        frame.is_remote_frame,
        frame.is_error_frame,
        len(frame.data),
        frame.dlc,
    )


def messages_from_batch(batch: CanFrameBatch, counts: BatchCounts | None = None) -> list[StampedMessage]:
    """The frames of a batch as python-can messages (`StampedMessage`: `stamp_ns` exact, `timestamp` s).

    A frame's channel is its own or, when empty, the batch's `frame_id`. For data and error frames the
    length is len(data) (python-can's dlc is a byte count); a remote frame keeps its requested dlc.
    Invalid frames are left out and counted in `counts.frames_malformed`.
    """
    out: list[StampedMessage] = []
    for frame in batch.frames:
        problem = _frame_problem(frame)
        if problem is not None:
            if counts is not None:
                counts.frames_malformed += 1
            _log.debug("%s: malformed frame dropped: %s", batch.frame_id, problem)
            continue
        out.append(
            StampedMessage(
                stamp_ns=frame.stamp_ns,
                timestamp=frame.stamp_ns / NS_PER_S,
                arbitration_id=frame.arbitration_id,
                is_extended_id=frame.is_extended_id,
                is_remote_frame=frame.is_remote_frame,
                is_error_frame=frame.is_error_frame,
                is_fd=frame.is_fd,
                channel=frame.channel or batch.frame_id,
                dlc=frame.dlc if frame.is_remote_frame else len(frame.data),
                data=frame.data,
            )
        )
    return out
