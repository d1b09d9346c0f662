"""The recorder as a service: every sample of the configured key expressions into one MCAP file.

    services/recorder/main.py --settings services/recorder/settings.example.yaml

Subscribes to `keys` (default: `hitchview/<vehicle>/**`, everything of the vehicle) and writes each
sample's payload, byte for byte, through `hitchview.recording.McapWriter`: topic = the sample's key,
schema = the key's in the layout (`keys.find_spec`); a key outside the layout is recorded with the
protobuf schema its zenoh encoding names when that schema is registered, else dropped and counted
(`unknown_dropped`). A sample whose encoding names another schema than its key's is dropped and
counted (`wrong_schema_dropped`): one schema per channel. A payload that does not decode as its
schema (`hitchview.msgs.decode`: protobuf, then the schema's checks) is dropped and counted
(`malformed_dropped`, and `dropped_malformed` in health): a recording holds only messages its
readers can decode. The bytes written are still the payload's own. log_time = publish_time = the local
receive time (the replay's timeline); the message's own stamps are inside the payload.

Zenoh's callbacks only queue a sample; one writer thread writes them (a slow disk never blocks the
session). The queue holds `queue_depth` samples; beyond that a sample is dropped and counted
(`queue_overflow`). When the service stops (SIGTERM), the queue is written out and the file
finished: last chunk, summary and indexes.

Durability: the open chunk is closed, written and (with `fsync`) fsynced `flush_period_s` after its
first message, or earlier when it reaches `chunk_size_bytes`. A SIGKILL or a power loss costs at most
the open chunk (about `flush_period_s` of traffic); `hitchview mcap recover` restores the rest.

`output`: a file path ending in `.mcap`, or a directory (the file is `DEFAULT_FILE_PATTERN` in it);
`{vehicle}` and `{time}` (UTC start, `20240131T120000Z`) are filled in. With `split_size_mb` or
`split_duration_s` the recording is a sequence of files `<stem>-0000.mcap`, `<stem>-0001.mcap`, ...
(`part_path`), each finished (summary and indexes) before the next one starts.

A full disk stops the recording before a write fails: once the disk has less than `min_free_mb`
left (checked at every chunk), the file is finished as at a stop. A write that fails all the same
(another writer filled the disk, an I/O error) stops it too: the file is cut after its last complete
record and finished in place (`recording.recover.finish_in_place`: with its summary, or a footer
only when that does not fit; left cut, still readable by `hitchview mcap recover`, when not even
that fits). Either way the error goes into the log and the health (ERROR, with the message) and the
service keeps running, dropping and counting what arrives (`dropped_after_error`) until it is
restarted: it does not crash-loop on a full disk.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import zenoh
from pydantic import Field, field_validator

from hitchview.config.vehicle import VehicleConfig
from hitchview.core.vocabulary import NS_PER_S, now_ns
from hitchview.errors import ConfigError, DecodeError
from hitchview.msgs import ServiceHealth, codec
from hitchview.recording.mcap_writer import DEFAULT_CHUNK_SIZE_BYTES, Compression, McapWriter
from hitchview.recording.recover import McapFileError, finish_in_place
from hitchview.service import HealthStatus, Service, ServiceContext, ServiceSettings
from hitchview.transport import keys, schema_from_encoding

__all__ = [
    "DEFAULT_FILE_PATTERN",
    "SERVICE_NAME",
    "RecorderService",
    "RecorderSettings",
    "output_path",
    "part_path",
]

_log = logging.getLogger(__name__)

SERVICE_NAME = "recorder"
MCAP_LIBRARY = "hitchview-recorder"
MCAP_SUFFIX = ".mcap"
DEFAULT_FILE_PATTERN = "{vehicle}-{time}.mcap"
TIME_FORMAT = "%Y%m%dT%H%M%SZ"
# ~10 s of six 15 Hz cameras plus the rest: a disk that stalls that long loses samples, counted.
DEFAULT_QUEUE_DEPTH = 2000
# The writer looks at its stop this often while the queue is empty, s.
POLL_S = 0.1
# Bytes per second is measured over at least this long, s.
RATE_WINDOW_S = 1.0
# Log the first write error and then one in this many.
LOG_EVERY_N = 100
# JPEG payloads (most of the bytes) do not compress: lz4 costs a fraction of zstd's CPU for them
# (`hitchview bench recorder`; services/recorder/README.md).
DEFAULT_COMPRESSION: Compression = "lz4"
# A chunk closes this long after its first message at the latest, s: what a kill may cost.
DEFAULT_FLUSH_PERIOD_S = 1.0
BYTES_PER_MB = 1_000_000
# Digits of a split file's sequence number.
PART_DIGITS = 4
# Free space below which the recording stops with its file finished, MB: room for the chunks written
# between two checks (one at most, 4 MiB by default) and a long file's summary (~1 MB an hour).
DEFAULT_MIN_FREE_MB = 32.0


def output_path(output: str, vehicle: str, start: datetime) -> Path:
    """The file `output` names: itself if it ends in .mcap, else DEFAULT_FILE_PATTERN inside it."""
    fields = {"vehicle": vehicle, "time": start.strftime(TIME_FORMAT)}
    text = output.format(**fields)
    path = Path(text)
    if path.suffix != MCAP_SUFFIX:
        path = path / DEFAULT_FILE_PATTERN.format(**fields)
    return path


def part_path(path: Path, index: int) -> Path:
    """The `index`-th file (from 0) of a split recording: `<stem>-0000.mcap`, `<stem>-0001.mcap`, ..."""
    return path.with_name(f"{path.stem}-{index:0{PART_DIGITS}d}{path.suffix}")


class RecorderSettings(ServiceSettings):
    """The recorder's settings (see the module docstring)."""

    keys: list[str] | None = None
    output: str = f"recordings/{DEFAULT_FILE_PATTERN}"
    compression: Compression = DEFAULT_COMPRESSION
    chunk_size_bytes: int = Field(default=DEFAULT_CHUNK_SIZE_BYTES, gt=0)
    flush_period_s: float = Field(default=DEFAULT_FLUSH_PERIOD_S, gt=0.0)
    fsync: bool = True
    split_size_mb: float | None = Field(default=None, gt=0.0)
    split_duration_s: float | None = Field(default=None, gt=0.0)
    min_free_mb: float = Field(default=DEFAULT_MIN_FREE_MB, ge=0.0)
    queue_depth: int = Field(default=DEFAULT_QUEUE_DEPTH, gt=0)

    @property
    def splits(self) -> bool:
        return self.split_size_mb is not None or self.split_duration_s is not None

    @field_validator("keys")
    @classmethod
    def _key_expressions(cls, exprs: list[str] | None) -> list[str] | None:
        if exprs is None:
            return None
        if not exprs:
            raise ValueError("expected at least one key expression (null: everything of the vehicle)")
        for expr in exprs:
            try:
                zenoh.KeyExpr(expr)
            except zenoh.ZError:
                raise ValueError(f"{expr!r} is not a zenoh key expression") from None
        return exprs

    @field_validator("output")
    @classmethod
    def _output_fields(cls, output: str) -> str:
        try:
            output.format(vehicle="v", time="t")
        except (KeyError, IndexError, ValueError):
            raise ValueError(f"{output!r}: only {{vehicle}} and {{time}} may be filled in") from None
        return output


@dataclass(frozen=True, slots=True)
class _Sample:
    key: str
    schema: str
    payload: bytes
    received_ns: int


class RecorderService(Service[RecorderSettings]):
    """Records the configured key expressions into MCAP (see the module docstring)."""

    name = SERVICE_NAME
    settings_class = RecorderSettings

    def __init__(self, settings: RecorderSettings, vehicle: VehicleConfig) -> None:
        super().__init__(settings, vehicle)
        self.base_path = output_path(settings.output, vehicle.name, datetime.now(UTC))
        self.path = part_path(self.base_path, 0) if settings.splits else self.base_path
        try:  # before connecting: a bad output is a setting's error
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream: IO[bytes] | None = self.path.open("xb")
        except OSError as exc:
            raise ConfigError(
                f"output {self.path}: cannot create the recording ({exc.strerror or exc})"
            ) from None
        self.paths = [self.path]
        self.key_expressions = settings.keys or [keys.all_keys(vehicle.name)]
        self._queue: queue.Queue[_Sample] = queue.Queue(maxsize=settings.queue_depth)
        self._lock = threading.Lock()
        self._keys_seen: set[str] = set()
        self._counters = dict.fromkeys(
            (
                "messages_written",
                "messages_durable",
                "messages_lost",
                "bytes_written",
                "files_written",
                "write_errors",
                "malformed_dropped",
                "unknown_dropped",
                "wrong_schema_dropped",
                "queue_overflow",
                "ignored_delete",
                "dropped_after_error",
            ),
            0,
        )
        self._rate_mark = (time.monotonic(), 0)
        self._bytes_per_s = 0
        self._subscribers: list[Any] = []
        self._writer: McapWriter | None = None
        self._ctx: ServiceContext | None = None
        # The first message's receive time in the open file, ns; when its open chunk began, monotonic s.
        self._file_start_ns: int | None = None
        self._unflushed_since_s: float | None = None
        # Messages written into the open file (what a failed file may lose).
        self._file_messages = 0
        # Payload bytes since the free space was last looked at.
        self._bytes_since_space_check = 0
        # Set once when a write fails: the recording has stopped, this says why (the health message).
        self.failure: str | None = None

    def setup(self, ctx: ServiceContext) -> None:
        assert self._stream is not None
        self._ctx = ctx
        self._start_file(self._stream)
        self._check_space(ctx)
        for expr in self.key_expressions:
            self._subscribers.append(ctx.session.declare_subscriber(expr, self._on_sample))
        _log.info("%s: recording %s into %s", ctx.service, ", ".join(self.key_expressions), self.path)

    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                sample: _Sample | None = self._queue.get(timeout=POLL_S)
            except queue.Empty:
                sample = None
            if sample is not None:
                self._write(ctx, sample)
            self._flush_if_due(ctx)
        self._undeclare()
        while True:  # what arrived before the stop goes in too
            try:
                self._write(ctx, self._queue.get_nowait())
            except queue.Empty:
                break
        self._finish()

    def counters(self) -> Mapping[str, int]:
        now_s = time.monotonic()
        with self._lock:
            out = dict(self._counters)
            out["keys_seen"] = len(self._keys_seen)
            mark_s, mark_bytes = self._rate_mark
            if now_s - mark_s >= RATE_WINDOW_S:
                self._bytes_per_s = round((out["bytes_written"] - mark_bytes) / (now_s - mark_s))
                self._rate_mark = (now_s, out["bytes_written"])
            out["bytes_per_s"] = self._bytes_per_s
            out["stopped_by_error"] = int(self.failure is not None)
        return out

    def status(self) -> HealthStatus | None:
        failure = self.failure
        if failure is not None:
            return HealthStatus(ServiceHealth.STATUS_ERROR, failure)
        return None

    @property
    def keys_seen(self) -> set[str]:
        with self._lock:
            return set(self._keys_seen)

    def close(self) -> None:
        self._undeclare()
        self._finish()

    # --- internals ----------------------------------------------------------------------------------
    def _count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._counters[name] += n

    def _count_dropped(self) -> None:
        if self._ctx is not None:
            self._ctx.count_dropped()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        """On a zenoh thread: decide the schema and queue the bytes; never raises."""
        received_ns = now_ns()
        if sample.kind != zenoh.SampleKind.PUT:
            self._count("ignored_delete")
            return
        key = str(sample.key_expr)
        declared = schema_from_encoding(sample.encoding)
        try:
            schema = keys.find_spec(key).schema
        except KeyError:
            if declared is None or declared not in codec.schema_names():
                self._count("unknown_dropped")
                self._count_dropped()
                return
            schema = declared
        if declared is not None and declared != schema:
            self._count("wrong_schema_dropped")
            self._count_dropped()
            return
        try:
            self._queue.put_nowait(_Sample(key, schema, sample.payload.to_bytes(), received_ns))
        except queue.Full:
            self._count("queue_overflow")
            self._count_dropped()

    def _start_file(self, stream: IO[bytes]) -> None:
        """A writer on the freshly created `stream` (the file at `self.path`), with the metadata."""
        assert self._ctx is not None
        s = self.settings
        self._stream = stream
        self._writer = McapWriter(
            stream, library=MCAP_LIBRARY, compression=s.compression, chunk_size_bytes=s.chunk_size_bytes
        )
        self._writer.add_metadata(
            "hitchview.recorder",
            {
                "vehicle": self._ctx.vehicle_name,
                "keys": ",".join(self.key_expressions),
                "started_ns": str(now_ns()),
                "part": str(len(self.paths) - 1),
            },
        )
        self._file_start_ns = None
        self._file_messages = 0

    def _write(self, ctx: ServiceContext, sample: _Sample) -> None:
        ctx.count_input()
        if self.failure is None and self._split_due(sample.received_ns):
            self._next_file(ctx)
        self._bytes_since_space_check += len(sample.payload)
        if self._bytes_since_space_check >= self.settings.chunk_size_bytes:
            self._check_space(ctx)
        writer = self._writer
        if self.failure is not None or writer is None:
            self._count("dropped_after_error")
            ctx.count_dropped()
            return
        try:  # decoded on the writer thread, not zenoh's: a check only, the payload is written as is
            codec.decode(sample.schema, sample.payload)
        except DecodeError as exc:
            self._count("malformed_dropped")
            ctx.count_malformed()
            n = self._counters["malformed_dropped"]
            if n == 1 or n % LOG_EVERY_N == 0:
                _log.warning("%s: dropped malformed sample #%d: %s", sample.key, n, exc)
            return
        try:
            writer.write_encoded(sample.key, sample.schema, sample.payload, sample.received_ns)
        except ValueError as exc:  # a key that changed its schema
            self._write_error(ctx, f"cannot write {sample.key}: {exc}")
            return
        except OSError as exc:  # a full disk (the chunk that was closing), an I/O error
            self._file_messages += 1  # it went into the chunk that failed: written, then lost
            self._count("messages_written")
            self._fail(ctx, exc)
            return
        if self._file_start_ns is None:
            self._file_start_ns = sample.received_ns
        if self._unflushed_since_s is None:
            self._unflushed_since_s = time.monotonic()
        self._file_messages += 1
        ctx.count_output()
        with self._lock:
            self._counters["messages_written"] += 1
            self._counters["bytes_written"] += len(sample.payload)
            self._keys_seen.add(sample.key)

    def _write_error(self, ctx: ServiceContext, text: str) -> None:
        self._count("write_errors")
        ctx.record_error(text)
        n = self._counters["write_errors"]
        if n == 1 or n % LOG_EVERY_N == 0:
            _log.warning("%s: %s (#%d)", ctx.service, text, n)

    def _flush_if_due(self, ctx: ServiceContext) -> None:
        since_s = self._unflushed_since_s
        if since_s is None or time.monotonic() - since_s < self.settings.flush_period_s:
            return
        self._flush(ctx)

    def _flush(self, ctx: ServiceContext) -> bool:
        """Close the open chunk and hand it to the disk; False (and the recording stopped) if that fails."""
        writer = self._writer
        if writer is None or self.failure is not None:
            return False
        n = writer.messages_unflushed
        try:
            writer.flush(fsync=self.settings.fsync)
        except OSError as exc:
            self._fail(ctx, exc)
            return False
        self._unflushed_since_s = None
        self._count("messages_durable", n)
        self._check_space(ctx)
        return True

    def _check_space(self, ctx: ServiceContext) -> None:
        """Stop the recording, its file finished, once the disk has less than `min_free_mb` left."""
        self._bytes_since_space_check = 0
        min_free_mb = self.settings.min_free_mb
        if min_free_mb <= 0.0 or self._writer is None or self.failure is not None:
            return
        try:
            disk = os.statvfs(self.path.parent)
        except OSError:  # the writes themselves will say what is wrong
            return
        free_bytes = disk.f_bavail * disk.f_frsize
        if free_bytes >= min_free_mb * BYTES_PER_MB:
            return
        if self._finish_file(ctx):  # else _fail has said why
            self.failure = (
                f"recording stopped: disk full: {free_bytes / BYTES_PER_MB:.1f} MB free on "
                f"{self.path.parent}, less than min_free_mb {min_free_mb:g}; {self.path} finished with "
                f"its {self._file_messages} messages"
            )
            self._report_failure(ctx)

    def _split_due(self, received_ns: int) -> bool:
        s, writer = self.settings, self._writer
        if writer is None or self._file_start_ns is None:
            return False
        if (
            s.split_duration_s is not None
            and received_ns - self._file_start_ns >= s.split_duration_s * NS_PER_S
        ):
            return True
        return s.split_size_mb is not None and writer.size_bytes >= s.split_size_mb * BYTES_PER_MB

    def _next_file(self, ctx: ServiceContext) -> None:
        """Finish the open file and start the next one of the sequence (or stop on a failure)."""
        if not self._finish_file(ctx):
            return
        path = part_path(self.base_path, len(self.paths))
        try:
            stream = path.open("xb")
        except OSError as exc:
            self.failure = f"recording stopped: cannot create {path} ({exc.strerror or exc})"
            self._report_failure(ctx)
            return
        self.path = path
        self.paths.append(path)
        try:
            self._start_file(stream)
        except OSError as exc:
            self._fail(ctx, exc)
            return
        _log.info("%s: recording into %s", ctx.service, path)

    def _finish_file(self, ctx: ServiceContext | None) -> bool:
        """The last chunk, summary and indexes of the open file, fsynced, closed; False on a failure."""
        writer, self._writer = self._writer, None
        stream, self._stream = self._stream, None
        if writer is None or stream is None:
            return False
        try:
            n = writer.messages_unflushed
            writer.finish()
            stream.flush()
            if self.settings.fsync:
                os.fsync(stream.fileno())
            stream.close()
        except OSError as exc:
            self._writer, self._stream = writer, stream
            self._fail(ctx, exc)
            return False
        self._unflushed_since_s = None
        with self._lock:
            self._counters["messages_durable"] += n
            self._counters["files_written"] += 1
        _log.info("%s: %d messages, closed", self.path, self._file_messages)
        return True

    def _fail(self, ctx: ServiceContext | None, exc: OSError) -> None:
        """A write of the open file failed: stop recording, keep what the file holds (finished in place
        if there is room for the summary, else cut after its last complete record), say so."""
        writer, self._writer = self._writer, None
        stream, self._stream = self._stream, None
        if writer is not None:
            writer.abandon()
        if stream is not None:
            with contextlib.suppress(OSError):  # the buffered rest cannot go in either
                stream.close()
        reason = f"cannot write {self.path} ({exc.strerror or exc})"
        try:
            kept = finish_in_place(self.path, fsync=self.settings.fsync)
        except McapFileError:  # not even its header reached the disk: it holds nothing
            self.path.unlink(missing_ok=True)
            outcome = f"{self.path} held no complete record and was removed"
            lost = self._file_messages
        except OSError as salvage_exc:
            outcome = (
                f"no room for its summary ({salvage_exc.strerror or salvage_exc}): {self.path} is cut "
                "after its last complete record, `hitchview mcap recover` finishes a copy"
            )
            lost = 0
        else:
            how = "finished" if kept.indexed else "finished without a summary (no room for it)"
            outcome = f"{self.path} {how} with its {kept.message_count} complete messages"
            lost = max(0, self._file_messages - kept.message_count)
            self._count("files_written")
        with self._lock:
            self._counters["messages_lost"] += lost
        self.failure = f"recording stopped: {reason}; {outcome}"
        self._report_failure(ctx)

    def _report_failure(self, ctx: ServiceContext | None) -> None:
        assert self.failure is not None
        self._count("write_errors")
        _log.error("%s", self.failure)
        if ctx is not None:
            ctx.record_error(self.failure)

    def _undeclare(self) -> None:
        while self._subscribers:
            with contextlib.suppress(zenoh.ZError):
                self._subscribers.pop().undeclare()

    def _finish(self) -> None:
        """The last chunk, summary and indexes; the file closed (idempotent)."""
        if self._writer is None:
            stream, self._stream = self._stream, None
            if stream is not None:  # never connected: no recording, no empty file left behind
                stream.close()
                self.path.unlink(missing_ok=True)
            return
        self._finish_file(self._ctx)
