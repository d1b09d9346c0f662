"""Every complete record of an MCAP file, and a summary for a file that lost its own.

    result = scan(Path("drive.mcap"))        # what the file holds up to its first incomplete record
    recover(Path("drive.mcap"), Path("fixed.mcap"))   # those records, then a fresh summary
    finish_in_place(Path("drive.mcap"))      # the same in the file itself (a full disk: no room for a copy)

A recorder killed without its SIGTERM (SIGKILL, power loss) leaves a file whose last chunk is cut
short and which has no data end, summary or footer. `scan` walks the records from the start
(opcode, length, content, as the MCAP spec frames them), checks each chunk's CRC by decompressing
it, and stops at the first record that is cut short or corrupt: everything before it is kept, its
offset is `data_end_offset`. From what it saw it rebuilds the summary that the writer would have
written (schemas, channels, statistics, chunk / metadata / attachment indexes, summary offsets,
footer), so the result opens in any MCAP reader with its index. The copy keeps the records byte
for byte (no recompression).
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO, Any, Final

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk

from hitchview.errors import HitchviewError

__all__ = [
    "MCAP_MAGIC",
    "McapFileError",
    "ScanResult",
    "finish_in_place",
    "footer_only_bytes",
    "recover",
    "scan",
    "summary_bytes",
]

# The first and last 8 bytes of every MCAP file.
MCAP_MAGIC: Final = b"\x89MCAP0\r\n"
# A record starts with its opcode (1 byte) and content length (8 bytes, little endian).
_RECORD_HEADER = struct.Struct("<BQ")
# The footer's content: summary start, summary offset start (8 bytes each), summary CRC (4 bytes).
_FOOTER_CONTENT_BYTES: Final = 8 + 8 + 4
# Copy in blocks of this many bytes (bounded memory for a file of any size).
_COPY_BLOCK_BYTES: Final = 1 << 20


class McapFileError(HitchviewError):
    """An MCAP file that cannot be read at all (missing, not MCAP, no header); the message names it."""


@dataclass
class ScanResult:
    """What the complete records of one MCAP file hold (see the module docstring)."""

    path: Path
    file_size: int
    header: Header
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    channel_message_counts: dict[int, int] = field(default_factory=dict)
    message_count: int = 0
    message_start_ns: int = 0
    message_end_ns: int = 0
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    metadata_indexes: list[MetadataIndex] = field(default_factory=list)
    attachment_indexes: list[AttachmentIndex] = field(default_factory=list)
    # End of the last complete data record (before a data end, or where the file was cut).
    data_end_offset: int = 0
    # The data section ended with a DataEnd record (a finished file); else `problem` says where it stops.
    complete: bool = False
    problem: str = ""
    # After `finish_in_place`: whether the tail written has the summary (False: a footer only).
    indexed: bool = True

    def add_message(self, message: Message) -> None:
        if self.message_count == 0:
            self.message_start_ns = self.message_end_ns = message.log_time
        self.message_start_ns = min(self.message_start_ns, message.log_time)
        self.message_end_ns = max(self.message_end_ns, message.log_time)
        self.message_count += 1
        counts = self.channel_message_counts
        counts[message.channel_id] = counts.get(message.channel_id, 0) + 1

    @property
    def lost_bytes(self) -> int:
        """Bytes after the last complete record that are not a data end and summary (0 when complete)."""
        return 0 if self.complete else self.file_size - self.data_end_offset


def _file_size(stream: IO[bytes]) -> int:
    return os.fstat(stream.fileno()).st_size


def _read_content(kind: Callable[[ReadDataStream], Any], content: bytes) -> Any:
    return kind(ReadDataStream(BytesIO(content)))


def _scan_stream(stream: IO[bytes], path: Path) -> ScanResult:
    size = _file_size(stream)
    if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        raise McapFileError(f"{path}: not an MCAP file (no MCAP magic at its start)")
    offset = len(MCAP_MAGIC)
    result: ScanResult | None = None
    # The chunk whose message indexes follow it (they are attached to its index).
    last_chunk: ChunkIndex | None = None
    while True:
        head = stream.read(_RECORD_HEADER.size)
        if result is not None and not head:
            result.problem = f"cut short after {offset} bytes, without a data end record"
            break
        if len(head) < _RECORD_HEADER.size:
            where = "its header record" if result is None else "a record header"
            problem = f"cut short in {where} at byte {offset}"
            if result is None:
                raise McapFileError(f"{path}: {problem}")
            result.problem = problem
            break
        opcode, length = _RECORD_HEADER.unpack(head)
        left = size - offset - _RECORD_HEADER.size
        name = Opcode(opcode).name if opcode in Opcode._value2member_map_ else f"opcode 0x{opcode:02x}"
        if length > left:
            problem = f"cut short: {name} record at byte {offset} needs {length} bytes, {left} left"
            if result is None:
                raise McapFileError(f"{path}: {problem}")
            result.problem = problem
            break
        content = stream.read(length)
        record_end = offset + _RECORD_HEADER.size + length
        try:
            if result is None:
                if opcode != Opcode.HEADER:
                    raise McapFileError(f"{path}: first record is {name}, expected a header")
                result = ScanResult(path, size, _read_content(Header.read, content))
            elif opcode == Opcode.DATA_END:
                result.complete = True
                break
            else:
                last_chunk = _take_record(result, opcode, content, offset, last_chunk)
        except McapFileError:
            raise
        except Exception as exc:  # the bytes are untrusted: any parse failure ends the scan
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            result_problem = f"corrupt {name} record at byte {offset} ({reason})"
            if result is None:
                raise McapFileError(f"{path}: {result_problem}") from None
            result.problem = result_problem
            break
        offset = record_end
        result.data_end_offset = offset
    assert result is not None
    return result


def _take_record(
    result: ScanResult, opcode: int, content: bytes, offset: int, last_chunk: ChunkIndex | None
) -> ChunkIndex | None:
    """Account one complete data-section record; returns the chunk that message indexes attach to."""
    length = _RECORD_HEADER.size + len(content)
    if opcode == Opcode.CHUNK:
        chunk: Chunk = _read_content(Chunk.read, content)
        for record in breakup_chunk(chunk, validate_crc=True):
            _take_inner(result, record)
        index = ChunkIndex(
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time,
            chunk_start_offset=offset,
            chunk_length=length,
            message_index_offsets={},
            message_index_length=0,
            compression=chunk.compression,
            compressed_size=len(chunk.data),
            uncompressed_size=chunk.uncompressed_size,
        )
        result.chunk_indexes.append(index)
        return index
    if opcode == Opcode.MESSAGE_INDEX:
        message_index: MessageIndex = _read_content(MessageIndex.read, content)
        if last_chunk is not None:
            last_chunk.message_index_offsets[message_index.channel_id] = offset
            last_chunk.message_index_length += length
        return last_chunk
    if opcode == Opcode.SCHEMA:
        _take_inner(result, _read_content(Schema.read, content))
    elif opcode == Opcode.CHANNEL:
        _take_inner(result, _read_content(Channel.read, content))
    elif opcode == Opcode.MESSAGE:
        _take_inner(result, Message.read(ReadDataStream(BytesIO(content)), len(content)))
    elif opcode == Opcode.METADATA:
        metadata: Metadata = _read_content(Metadata.read, content)
        result.metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=metadata.name))
    elif opcode == Opcode.ATTACHMENT:
        attachment: Attachment = _read_content(Attachment.read, content)
        result.attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=length,
                log_time=attachment.log_time,
                create_time=attachment.create_time,
                data_size=len(attachment.data),
                name=attachment.name,
                media_type=attachment.media_type,
            )
        )
    # Anything else (a summary record in the data section, an unknown opcode) is kept as it is.
    return None


def _take_inner(result: ScanResult, record: Any) -> None:
    if isinstance(record, Schema):
        result.schemas[record.id] = record
    elif isinstance(record, Channel):
        result.channels[record.id] = record
    elif isinstance(record, Message):
        if record.channel_id not in result.channels:
            raise ValueError(f"message on channel {record.channel_id} before its channel record")
        result.add_message(record)


def scan(path: Path) -> ScanResult:
    """The complete records of the MCAP file at `path`; McapFileError if it has none (or no header)."""
    try:
        with path.open("rb") as stream:
            return _scan_stream(stream, path)
    except OSError as exc:
        raise McapFileError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _group(
    builder: RecordBuilder, offsets: list[SummaryOffset], start: int, opcode: Opcode, records: list[Any]
) -> None:
    group_start = builder.count
    for record in records:
        record.write(builder)
    offsets.append(
        SummaryOffset(
            group_opcode=opcode, group_start=start + group_start, group_length=builder.count - group_start
        )
    )


def summary_bytes(result: ScanResult) -> bytes:
    """A data end, the summary section, the footer and the closing magic for the records of `result`,
    to be written at `result.data_end_offset` (what `mcap.Writer.finish` writes)."""
    head = RecordBuilder()
    DataEnd(data_section_crc=0).write(head)  # 0: no data-section CRC (the chunks carry their own)
    data_end = head.end()
    summary_start = result.data_end_offset + len(data_end)
    builder = RecordBuilder()
    offsets: list[SummaryOffset] = []
    statistics = Statistics(
        attachment_count=len(result.attachment_indexes),
        channel_count=len(result.channels),
        channel_message_counts=dict(result.channel_message_counts),
        chunk_count=len(result.chunk_indexes),
        message_count=result.message_count,
        message_end_time=result.message_end_ns,
        message_start_time=result.message_start_ns,
        metadata_count=len(result.metadata_indexes),
        schema_count=len(result.schemas),
    )
    _group(builder, offsets, summary_start, Opcode.SCHEMA, list(result.schemas.values()))
    _group(builder, offsets, summary_start, Opcode.CHANNEL, list(result.channels.values()))
    _group(builder, offsets, summary_start, Opcode.STATISTICS, [statistics])
    _group(builder, offsets, summary_start, Opcode.CHUNK_INDEX, result.chunk_indexes)
    _group(builder, offsets, summary_start, Opcode.ATTACHMENT_INDEX, result.attachment_indexes)
    _group(builder, offsets, summary_start, Opcode.METADATA_INDEX, result.metadata_indexes)
    summary_offset_start = summary_start + builder.count
    for summary_offset in offsets:
        summary_offset.write(builder)
    summary = builder.end()
    footer_head = struct.pack(
        "<BQQQ", Opcode.FOOTER, _FOOTER_CONTENT_BYTES, summary_start, summary_offset_start
    )
    crc = zlib.crc32(footer_head, zlib.crc32(summary))
    tail = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc).write(
        tail
    )
    return data_end + summary + tail.end() + MCAP_MAGIC


def recover(source: Path, target: Path) -> ScanResult:
    """Copy every complete record of `source` into the new file `target` and finish it with a summary.

    McapFileError when `source` has no complete header or `target` cannot be written (a partial
    target is removed)."""
    result = scan(source)
    try:
        with source.open("rb") as src, target.open("xb") as dst:
            left = result.data_end_offset
            while left > 0:
                block = src.read(min(left, _COPY_BLOCK_BYTES))
                if not block:
                    raise McapFileError(f"{source}: changed while being recovered")
                dst.write(block)
                left -= len(block)
            dst.write(summary_bytes(result))
    except FileExistsError:
        raise McapFileError(f"{target}: exists already: expected a new file") from None
    except OSError as exc:
        target.unlink(missing_ok=True)
        raise McapFileError(f"{target}: cannot write ({exc.strerror or exc})") from None
    return result


def footer_only_bytes(result: ScanResult) -> bytes:
    """A data end, a footer without a summary and the closing magic (50 bytes): a valid MCAP file whose
    readers go through it from the start (no index), for when the summary does not fit."""
    del result  # the same for every file: no summary refers to its records
    builder = RecordBuilder()
    DataEnd(data_section_crc=0).write(builder)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    return builder.end() + MCAP_MAGIC


def _write_at(fd: int, data: bytes, offset: int) -> None:
    written = 0
    while written < len(data):  # unbuffered: a full disk shows at once, nothing is held back
        written += os.pwrite(fd, data[written:], offset + written)


def finish_in_place(path: Path, *, fsync: bool = True) -> ScanResult:
    """Cut the file at `path` after its last complete record and append a summary (a few kB), or
    when that does not fit a footer without one (`footer_only_bytes`; `indexed` False).

    The cut frees the space of the broken tail first, so on a full disk this usually fits. OSError
    when not even the footer fits: the file is then left cut at its last complete record (every
    complete record readable; `recover` finishes a copy elsewhere)."""
    result = scan(path)
    fd = os.open(path, os.O_RDWR)
    try:
        os.ftruncate(fd, result.data_end_offset)
        for make_tail in (summary_bytes, footer_only_bytes):
            tail = make_tail(result)
            try:
                _write_at(fd, tail, result.data_end_offset)
                if fsync:
                    os.fsync(fd)
            except OSError:
                # Whatever part of it went in is not valid: back to the last complete record.
                os.ftruncate(fd, result.data_end_offset)
                if make_tail is footer_only_bytes:
                    raise
                continue
            result.indexed = make_tail is summary_bytes
            break
    finally:
        os.close(fd)
    result.complete = True
    result.file_size = result.data_end_offset + len(tail)
    return result
