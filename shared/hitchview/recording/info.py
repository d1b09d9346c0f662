"""What an MCAP file holds: channels, schemas, message counts, duration, rates (`hitchview mcap info`).

A finished file is described from its summary (statistics, channels, chunk indexes: no data read);
one without a usable summary from a scan of its complete records (`recover.scan`): a file whose
data section ends (a footer without a summary) is complete but not indexed; one cut short (a
recorder killed without SIGTERM) is said to be truncated, and where it stops.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from mcap.reader import SeekingReader
from mcap.records import Channel, Schema

from hitchview.core.vocabulary import NS_PER_S
from hitchview.recording.recover import MCAP_MAGIC, McapFileError, ScanResult, scan

__all__ = ["ChannelInfo", "McapInfo", "mcap_info"]

_BYTES_PER_MB = 1e6


@dataclass(frozen=True)
class ChannelInfo:
    """One channel: its topic (the Zenoh key), schema, encoding, how many messages, their mean rate."""

    topic: str
    schema: str
    message_encoding: str
    messages: int
    rate_hz: float


@dataclass
class McapInfo:
    """The description of one file (see the module docstring)."""

    path: str
    size_bytes: int
    # complete: the data section ends (a data end record); indexed: a summary and indexes were read.
    complete: bool
    indexed: bool
    problem: str
    library: str
    profile: str
    messages: int
    start_ns: int
    end_ns: int
    chunks: int
    compression: list[str]
    schemas: list[str]
    metadata: int
    attachments: int
    channels: list[ChannelInfo] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / NS_PER_S if self.messages else 0.0

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k != "channels"}
        out["truncated"] = not self.complete
        out["duration_s"] = self.duration_s
        out["channels"] = [c.__dict__ for c in self.channels]
        return out

    def lines(self) -> list[str]:
        """The human-readable description, one line each."""
        if self.complete and self.indexed:
            state = "complete (summary and indexes)"
        elif self.complete:
            state = (
                "complete, without a summary (described from its records; Rerun needs one: "
                "`hitchview mcap recover` writes a copy with it)"
            )
        else:
            state = (
                f"TRUNCATED ({self.problem}): its {self.messages} complete messages are listed "
                "(`hitchview mcap recover` writes a finished copy)"
            )
        out = [
            f"file:        {self.path} ({self.size_bytes / _BYTES_PER_MB:.1f} MB)",
            f"state:       {state}",
            f"library:     {self.library or '-'}" + (f"  profile: {self.profile}" if self.profile else ""),
            f"messages:    {self.messages}",
            f"start:       {_utc(self.start_ns) if self.messages else '-'}",
            f"end:         {_utc(self.end_ns) if self.messages else '-'}",
            f"duration:    {self.duration_s:.3f} s",
            f"chunks:      {self.chunks}  compression: {', '.join(self.compression) or 'none'}",
            f"metadata:    {self.metadata}  attachments: {self.attachments}",
            f"schemas:     {len(self.schemas)}",
            *(f"  {name}" for name in self.schemas),
            f"channels:    {len(self.channels)}",
        ]
        width = max((len(c.topic) for c in self.channels), default=0)
        for c in self.channels:
            out.append(f"  {c.topic:<{width}}  {c.messages:>8} msgs  {c.rate_hz:>8.2f} Hz  {c.schema}")
        return out


def _utc(stamp_ns: int) -> str:
    return datetime.fromtimestamp(stamp_ns / NS_PER_S, UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _rate_hz(count: int, start_ns: int, end_ns: int) -> float:
    # Mean rate over the file's span: n messages spaced evenly span (n - 1) periods.
    span_s = (end_ns - start_ns) / NS_PER_S
    return (count - 1) / span_s if count > 1 and span_s > 0 else 0.0


def _channel_infos(
    channels: Mapping[int, Channel],
    schemas: Mapping[int, Schema],
    counts: Mapping[int, int],
    start_ns: int,
    end_ns: int,
) -> list[ChannelInfo]:
    """Each channel's topic, schema name, message count and mean rate over [start_ns, end_ns]."""
    return [
        ChannelInfo(
            topic=ch.topic,
            schema=schemas[ch.schema_id].name if ch.schema_id in schemas else "(none)",
            message_encoding=ch.message_encoding,
            messages=counts.get(ch.id, 0),
            rate_hz=_rate_hz(counts.get(ch.id, 0), start_ns, end_ns),
        )
        for ch in channels.values()
    ]


def _from_summary(path: Path, size: int) -> McapInfo | None:
    """From the file's summary; None when it has none with statistics (truncated, or written without)."""
    try:
        with path.open("rb") as stream:
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                return None
            stream.seek(0)
            reader = SeekingReader(stream, validate_crcs=True)
            header = reader.get_header()
            summary = reader.get_summary()
    except Exception:  # untrusted bytes (no footer, a garbage one): the scan then says what is wrong
        return None
    if summary is None or summary.statistics is None:
        return None
    stats = summary.statistics
    channels = _channel_infos(
        summary.channels,
        summary.schemas,
        stats.channel_message_counts,
        stats.message_start_time,
        stats.message_end_time,
    )
    return McapInfo(
        path=str(path),
        size_bytes=size,
        complete=True,
        indexed=True,
        problem="",
        library=header.library,
        profile=header.profile,
        messages=stats.message_count,
        start_ns=stats.message_start_time,
        end_ns=stats.message_end_time,
        chunks=stats.chunk_count,
        compression=sorted({c.compression or "none" for c in summary.chunk_indexes}),
        schemas=sorted(s.name for s in summary.schemas.values()),
        metadata=stats.metadata_count,
        attachments=stats.attachment_count,
        channels=sorted(channels, key=lambda c: c.topic),
    )


def _from_scan(result: ScanResult) -> McapInfo:
    channels = _channel_infos(
        result.channels,
        result.schemas,
        result.channel_message_counts,
        result.message_start_ns,
        result.message_end_ns,
    )
    return McapInfo(
        path=str(result.path),
        size_bytes=result.file_size,
        complete=result.complete,
        indexed=False,
        problem=result.problem,
        library=result.header.library,
        profile=result.header.profile,
        messages=result.message_count,
        start_ns=result.message_start_ns,
        end_ns=result.message_end_ns,
        chunks=len(result.chunk_indexes),
        compression=sorted({c.compression or "none" for c in result.chunk_indexes}),
        schemas=sorted(s.name for s in result.schemas.values()),
        metadata=len(result.metadata_indexes),
        attachments=len(result.attachment_indexes),
        channels=sorted(channels, key=lambda c: c.topic),
    )


def mcap_info(path: Path) -> McapInfo:
    """The description of the MCAP file at `path`; McapFileError when it is not readable MCAP."""
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise McapFileError(f"{path}: cannot read ({exc.strerror or exc})") from None
    info = _from_summary(path, size)
    # No usable summary: the scan describes the complete records, or says why there are none.
    return info if info is not None else _from_scan(scan(path))
