"""The generic MCAP writer: schemas registered once, a channel per key, the exact bytes of Zenoh.

    with open(path, "wb") as stream, McapWriter(stream, library="hitchview-recorder") as writer:
        writer.write(keys.imu_orientation(vehicle, "tractor"), msg, log_time_ns=msg.stamp_ns)
        writer.write_encoded(key, "hitchview.v1.ImuOrientation", payload, log_time_ns=received_ns)

Topic = the Zenoh key, message encoding `protobuf`, schema = the protobuf full name with a
self-contained FileDescriptorSet (`hitchview.msgs.mcap_schema`), so Foxglove and Rerun decode a file
without our code. Chunked and compressed (zstd by default), with the summary and indexes written by
`finish()`. A chunk closes when it reaches `chunk_size_bytes` or on `flush()` (the recorder flushes
about once a second, so a killed process loses at most that much; `hitchview.recording.recover`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from types import TracebackType
from typing import IO, Any, Final, Literal

from google.protobuf.message import Message
from mcap.writer import CompressionType, Writer

from hitchview.msgs import codec

__all__ = ["DEFAULT_CHUNK_SIZE_BYTES", "Compression", "McapWriter"]

Compression = Literal["zstd", "lz4", "none"]
# About a second of the whole stack's traffic at 1080p JPEG: what a power loss may cost at most.
DEFAULT_CHUNK_SIZE_BYTES: Final = 4 * 1024 * 1024
_COMPRESSION: Final[dict[Compression, CompressionType]] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


class McapWriter:
    """Writes protobuf messages into one MCAP stream; `finish()` (or leaving the `with`) completes it."""

    def __init__(
        self,
        stream: IO[Any],
        *,
        library: str,
        profile: str = "",
        compression: Compression = "zstd",
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
    ) -> None:
        self._stream = stream
        self._writer = Writer(stream, chunk_size=chunk_size_bytes, compression=_COMPRESSION[compression])
        self._writer.start(profile=profile, library=library)
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._channel_schemas: dict[str, str] = {}
        self.messages_written = 0
        # Messages and payload bytes since the last flush (in the open chunk, or not yet flushed).
        self.messages_unflushed = 0
        self._unflushed_bytes = 0
        self._finished = False

    def _channel(self, key: str, schema_name: str) -> int:
        channel_id = self._channel_ids.get(key)
        if channel_id is not None:
            if self._channel_schemas[key] != schema_name:
                raise ValueError(
                    f"key {key!r} already carries {self._channel_schemas[key]}, not {schema_name} "
                    "(one schema per key)"
                )
            return channel_id
        if schema_name not in self._schema_ids:
            info = codec.mcap_schema(schema_name)
            self._schema_ids[schema_name] = self._writer.register_schema(info.name, info.encoding, info.data)
        channel_id = self._writer.register_channel(
            topic=key, message_encoding=codec.MCAP_MESSAGE_ENCODING, schema_id=self._schema_ids[schema_name]
        )
        self._channel_ids[key] = channel_id
        self._channel_schemas[key] = schema_name
        return channel_id

    def write(self, key: str, msg: Message, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Encode `msg` (validating, as a publisher does) and write it on the channel of `key`."""
        self.write_encoded(key, codec.schema_name(msg), codec.encode(msg), log_time_ns, publish_time_ns)

    def write_encoded(
        self,
        key: str,
        schema: codec.SchemaRef,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Write bytes already in `schema` (a Zenoh payload, unchanged); publish time defaults to log time."""
        channel_id = self._channel(key, codec.schema_name(schema))
        self._writer.add_message(
            channel_id,
            log_time=log_time_ns,
            data=payload,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
        )
        self.messages_written += 1
        self.messages_unflushed += 1
        self._unflushed_bytes += len(payload)

    @property
    def size_bytes(self) -> int:
        """The file's size so far, counting the open chunk's payloads uncompressed (an upper bound)."""
        return int(self._stream.tell()) + self._unflushed_bytes

    def flush(self, *, fsync: bool = False) -> None:
        """Close the open chunk (if any), hand everything to the OS and, with `fsync`, to the disk."""
        self._writer.flush()
        if fsync:
            os.fsync(self._stream.fileno())
        self.messages_unflushed = 0
        self._unflushed_bytes = 0

    def abandon(self) -> None:
        """Give up on the file after a failed write: nothing more is written, `finish()` does nothing
        (what reached the file is read back with `hitchview.recording.recover`)."""
        self._finished = True

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int) -> None:
        """A file carried in the recording (e.g. the vehicle file it was made with)."""
        self._writer.add_attachment(
            create_time=log_time_ns, log_time=log_time_ns, name=name, media_type=media_type, data=data
        )

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A named string map (what made the recording)."""
        self._writer.add_metadata(name, dict(data))

    def finish(self) -> None:
        """Write the last chunk, the summary and the indexes (idempotent)."""
        if not self._finished:
            self._finished = True
            self._writer.finish()  # type: ignore[no-untyped-call, unused-ignore]  # mcap: finish() unannotated (strict-only check)

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.finish()
