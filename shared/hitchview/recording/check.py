"""A recording read back message by message, as a viewer reads it (what `mcap info` does not look at).

    result = check_recording(Path("drive.mcap"))
    result.problems                                   # [] for a file that reads back whole
    result.channels["hitchview/v/camera/cam1/image"].image_sizes   # {(640, 480)}: (width, height) px

`recording.info.mcap_info` describes a file from its summary; this reads every message through the
index and decodes it with the schema stored in the file (a protobuf file descriptor set, as Foxglove
and Rerun read it, not the project's own classes), images (`foxglove.CompressedImage`) down to their
pixels. It finds channels without a schema, messages their schema does not decode, images that do
not decode, log times that do not increase on a channel, and per-channel counts that disagree with
the file's statistics. The file must be finished (a summary: the recorder stopped with SIGTERM, or
`hitchview mcap recover`); McapFileError otherwise.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap_protobuf.decoder import DecoderFactory

from hitchview.adapters.images import decode_image
from hitchview.recording.recover import McapFileError

__all__ = ["IMAGE_SCHEMA", "ChannelCheck", "RecordingCheck", "check_recording"]

# The schema of the images a viewer shows (camera images, the BEV).
IMAGE_SCHEMA: Final = "foxglove.CompressedImage"


@dataclass
class ChannelCheck:
    """What one channel's messages gave when read back."""

    topic: str
    schema: str  # "" for a channel without one
    messages: int = 0
    # Messages the file's schema does not decode, or images that are no image.
    undecodable: int = 0
    # Messages whose log time is not after the one before on the channel (in file order).
    out_of_order: int = 0
    # (width, height) px of the decoded images (IMAGE_SCHEMA channels).
    image_sizes: set[tuple[int, int]] = field(default_factory=set)
    first_log_ns: int = 0
    last_log_ns: int = 0
    # The schema's decoder, built on the first message (False: it does not build).
    decoder: Callable[[bytes], Any] | bool | None = field(default=None, repr=False, compare=False)


@dataclass
class RecordingCheck:
    """The channels of one file read back, and what the summary says they hold."""

    path: Path
    channels: dict[str, ChannelCheck]
    # Message counts per topic in the file's statistics.
    counted: dict[str, int]

    @property
    def problems(self) -> list[str]:
        """One line per thing wrong, naming the file and the channel; empty when it reads back whole."""
        lines = []
        for topic, channel in sorted(self.channels.items()):
            where = f"{self.path}: {topic}"
            if not channel.schema:
                lines.append(f"{where}: no schema")
            if channel.undecodable:
                lines.append(f"{where}: {channel.undecodable} of {channel.messages} messages do not decode")
            if channel.out_of_order:
                lines.append(f"{where}: {channel.out_of_order} log times do not increase")
            counted = self.counted.get(topic, 0)
            if counted != channel.messages:
                lines.append(f"{where}: {channel.messages} messages read, the statistics say {counted}")
        return lines


def check_recording(path: Path) -> RecordingCheck:
    """Every message of the finished MCAP file at `path` read back (see the module docstring)."""
    try:
        stream = path.open("rb")
    except OSError as exc:
        raise McapFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    with stream:
        try:
            reader = make_reader(stream)
            summary = reader.get_summary()
        except (McapError, ValueError, EOFError, OSError, struct.error) as exc:  # found by fuzzing
            raise McapFileError(f"{path}: not a readable MCAP file ({exc})") from None
        if summary is None or summary.statistics is None:
            raise McapFileError(f"{path}: no summary: expected a finished file (hitchview mcap recover)")
        channels = {}
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            channels[channel.id] = ChannelCheck(channel.topic, schema.name if schema is not None else "")
        counted = {
            summary.channels[channel_id].topic: count
            for channel_id, count in summary.statistics.channel_message_counts.items()
            if channel_id in summary.channels
        }
        read = 0
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                _check_message(channels[channel.id], schema, channel, message)
                read += 1
        except Exception as exc:  # the mcap library raises many kinds for a corrupt chunk or index
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise McapFileError(
                f"{path}: corrupt after {read} messages ({type(exc).__name__}: {reason})"
            ) from None
    return RecordingCheck(path, {c.topic: c for c in channels.values()}, counted)


def _check_message(check: ChannelCheck, schema: Schema | None, channel: Channel, message: Message) -> None:
    check.messages += 1
    if check.messages > 1 and message.log_time <= check.last_log_ns:
        check.out_of_order += 1
    if check.messages == 1:
        check.first_log_ns = message.log_time
    check.last_log_ns = message.log_time
    if schema is None:
        return
    if check.decoder is None:
        check.decoder = _decoder(channel.message_encoding, schema)
    decoded = _decode(check.decoder, message.data)
    if decoded is None:
        check.undecodable += 1
    elif check.schema == IMAGE_SCHEMA:
        size = _image_size(decoded.data)
        if size is None:
            check.undecodable += 1
        else:
            check.image_sizes.add(size)


def _decoder(message_encoding: str, schema: Schema) -> Callable[[bytes], Any] | bool:
    """The decoder of `schema` as Foxglove's protobuf support builds it from the file; False when it
    cannot (an encoding it does not know, a schema that does not load)."""
    try:
        decoder = DecoderFactory().decoder_for(message_encoding, schema)
    except Exception:  # protobuf raises TypeError and others for a descriptor set that does not build
        return False
    return decoder if decoder is not None else False


def _decode(decoder: Callable[[bytes], Any] | bool, data: bytes) -> Any:
    """The message `decoder` (the file's schema) makes of `data`; None when there is no decoder or
    the bytes do not parse."""
    if isinstance(decoder, bool):
        return None
    try:
        return decoder(data)
    except Exception:  # protobuf raises its DecodeError and others for bytes that do not parse
        return None


def _image_size(data: bytes) -> tuple[int, int] | None:
    try:
        image = decode_image(data)
    except ValueError:
        return None
    height, width = image.shape[:2]
    return width, height
