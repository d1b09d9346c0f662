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

`output`: a file path ending in `.mcap`, or a directory (the file is `DEFAULT_FILE_PATTERN` in it);
`{vehicle}` and `{time}` (UTC start, `20240131T120000Z`) are filled in.
"""

from __future__ import annotations

import contextlib
import logging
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
from hitchview.core.vocabulary import now_ns
from hitchview.errors import ConfigError, DecodeError
from hitchview.msgs import codec
from hitchview.recording.mcap_writer import DEFAULT_CHUNK_SIZE_BYTES, Compression, McapWriter
from hitchview.service import HealthStatus, Service, ServiceContext, ServiceSettings
from hitchview.transport import keys, schema_from_encoding

__all__ = ["DEFAULT_FILE_PATTERN", "SERVICE_NAME", "RecorderService", "RecorderSettings", "output_path"]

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


def output_path(output: str, vehicle: str, start: datetime) -> Path:
    """The file `output` names: itself if it ends in .mcap, else DEFAULT_FILE_PATTERN inside it."""
    fields = {"vehicle": vehicle, "time": start.strftime(TIME_FORMAT)}
    text = output.format(**fields)
    path = Path(text)
    if path.suffix != MCAP_SUFFIX:
        path = path / DEFAULT_FILE_PATTERN.format(**fields)
    return path


class RecorderSettings(ServiceSettings):
    """The recorder's settings (see the module docstring)."""

    keys: list[str] | None = None
    output: str = f"recordings/{DEFAULT_FILE_PATTERN}"
    compression: Compression = "zstd"
    chunk_size_bytes: int = Field(default=DEFAULT_CHUNK_SIZE_BYTES, gt=0)
    queue_depth: int = Field(default=DEFAULT_QUEUE_DEPTH, gt=0)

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
        self.path = output_path(settings.output, vehicle.name, datetime.now(UTC))
        try:  # before connecting: a bad output is a setting's error
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream: IO[bytes] | None = self.path.open("xb")
        except OSError as exc:
            raise ConfigError(
                f"output {self.path}: cannot create the recording ({exc.strerror or exc})"
            ) from None
        self.key_expressions = settings.keys or [keys.all_keys(vehicle.name)]
        self._queue: queue.Queue[_Sample] = queue.Queue(maxsize=settings.queue_depth)
        self._lock = threading.Lock()
        self._keys_seen: set[str] = set()
        self._counters = dict.fromkeys(
            (
                "messages_written",
                "bytes_written",
                "write_errors",
                "malformed_dropped",
                "unknown_dropped",
                "wrong_schema_dropped",
                "queue_overflow",
                "ignored_delete",
            ),
            0,
        )
        self._rate_mark = (time.monotonic(), 0)
        self._bytes_per_s = 0
        self._subscribers: list[Any] = []
        self._writer: McapWriter | None = None
        self._ctx: ServiceContext | None = None

    def setup(self, ctx: ServiceContext) -> None:
        assert self._stream is not None
        self._ctx = ctx
        s = self.settings
        self._writer = McapWriter(
            self._stream, library=MCAP_LIBRARY, compression=s.compression, chunk_size_bytes=s.chunk_size_bytes
        )
        self._writer.add_metadata(
            "hitchview.recorder",
            {
                "vehicle": ctx.vehicle_name,
                "keys": ",".join(self.key_expressions),
                "started_ns": str(now_ns()),
            },
        )
        for expr in self.key_expressions:
            self._subscribers.append(ctx.session.declare_subscriber(expr, self._on_sample))
        _log.info("%s: recording %s into %s", ctx.service, ", ".join(self.key_expressions), self.path)

    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                sample = self._queue.get(timeout=POLL_S)
            except queue.Empty:
                continue
            self._write(ctx, sample)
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
        return out

    def status(self) -> HealthStatus | None:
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

    def _write(self, ctx: ServiceContext, sample: _Sample) -> None:
        ctx.count_input()
        writer = self._writer
        assert writer is not None, "setup() runs before run()"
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
        except (OSError, ValueError) as exc:  # a full disk, a key that changed its schema
            self._count("write_errors")
            ctx.record_error(f"cannot write {sample.key}: {exc}")
            n = self._counters["write_errors"]
            if n == 1 or n % LOG_EVERY_N == 0:
                _log.warning("%s: cannot write %s (#%d): %s", ctx.service, sample.key, n, exc)
            return
        ctx.count_output()
        with self._lock:
            self._counters["messages_written"] += 1
            self._counters["bytes_written"] += len(sample.payload)
            self._keys_seen.add(sample.key)

    def _undeclare(self) -> None:
        while self._subscribers:
            with contextlib.suppress(zenoh.ZError):
                self._subscribers.pop().undeclare()

    def _finish(self) -> None:
        """The last chunk, summary and indexes; the file closed (idempotent)."""
        writer, self._writer = self._writer, None
        stream, self._stream = self._stream, None
        try:
            if writer is not None:
                writer.finish()
        except OSError as exc:
            _log.error("%s: cannot finish the recording: %s", self.path, exc)
        finally:
            if stream is not None:
                stream.close()
                if writer is None:  # never connected: no recording, no empty file left behind
                    self.path.unlink(missing_ok=True)
        if writer is not None:
            _log.info("%s: %d messages, closed", self.path, self._counters["messages_written"])
