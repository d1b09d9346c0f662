"""The replay as a service: an MCAP recording published back onto Zenoh on its original timeline.

    services/replay/main.py --settings services/replay/settings.example.yaml

Reads a file of `hitchview sim render` or the recorder, and puts every message of the
channels whose topic intersects one of `keys` (zenoh key expressions) on that topic, the recorded
bytes as they are, with the zenoh encoding `application/protobuf;<the channel's schema>` (what the
live publisher declared). Nothing is transcoded: the messages' stamps stay the recorded ones, and
consumers go by the stamps (architecture.md: a replay publishes on the original timeline). A
channel that is not protobuf is skipped and counted (`channels_skipped`).

Timing: message i goes out `(log_time_i - log_time_0) / rate` after the first one; `rate` 1.0 is
real time, 2.0 twice as fast, 0 as fast as possible. At every rate zenoh blocks rather than drops
under congestion: a replay reproduces a recording, so a message late by a few ms (the due times are
from the start, so the timeline catches up) is better than a missing one, and a recorder downstream
keeps every message. With `loop` the file starts over
after its last message (the timeline again from its start). A complete file is read in log-time
order through its index; a file without a summary (truncated: a recorder killed without its
SIGTERM) is read in file order and its complete messages are published, then the replay ends with a
one-line error naming the file. A file that is not MCAP is an error before anything is published.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import zenoh
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Message, Schema
from pydantic import Field, field_validator

from hitchview.config.vehicle import VehicleConfig
from hitchview.core.vocabulary import NS_PER_S
from hitchview.msgs.codec import MCAP_MESSAGE_ENCODING
from hitchview.recording.recover import MCAP_MAGIC, McapFileError  # the one error of an unreadable recording
from hitchview.service import HealthStatus, Service, ServiceContext, ServiceSettings
from hitchview.transport.pubsub import ENCODING_PREFIX

__all__ = [
    "SERVICE_NAME",
    "McapFileError",
    "ReplayService",
    "ReplaySettings",
    "check_mcap_file",
    "read_messages",
]

_log = logging.getLogger(__name__)

SERVICE_NAME = "replay"
# Everything, whatever the vehicle.
DEFAULT_KEYS = ("hitchview/**",)
# The longest wait before looking at the stop again, s.
POLL_S = 0.1
# Log the first publish error and then one in this many.
LOG_EVERY_N = 100


class ReplaySettings(ServiceSettings):
    """The replay's settings (see the module docstring)."""

    path: str = Field(min_length=1)
    rate: float = Field(default=1.0, ge=0.0)
    loop: bool = False
    keys: list[str] = Field(default_factory=lambda: list(DEFAULT_KEYS), min_length=1)
    wait_subscribers_s: float = Field(default=0.0, ge=0.0)

    @field_validator("keys")
    @classmethod
    def _key_expressions(cls, exprs: list[str]) -> list[str]:
        for expr in exprs:
            try:
                zenoh.KeyExpr(expr)
            except zenoh.ZError:
                raise ValueError(f"{expr!r} is not a zenoh key expression") from None
        return exprs


def check_mcap_file(path: Path) -> None:
    """McapFileError naming `path` when it cannot be read or does not start as MCAP does."""
    try:
        with path.open("rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise McapFileError(f"{path}: cannot read the recording ({exc.strerror or exc})") from None
    if head != MCAP_MAGIC:
        raise McapFileError(f"{path}: not an MCAP file (no MCAP magic at its start)")


def _has_summary(stream: IO[bytes]) -> bool:
    try:
        return SeekingReader(stream).get_summary() is not None
    except (McapError, ValueError, EOFError, OSError):  # e.g. no footer: truncated
        return False
    finally:
        stream.seek(0)


def read_messages(path: Path) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Every message of the file at `path`: in log-time order through the index of a complete file,
    in file order (every complete record) for one without a summary, then McapFileError."""
    check_mcap_file(path)
    count = 0
    with path.open("rb") as stream:
        if _has_summary(stream):
            reader: SeekingReader | NonSeekingReader = SeekingReader(stream)
            ordered = True
        else:
            reader, ordered = NonSeekingReader(stream), False
        try:
            for item in reader.iter_messages(log_time_order=ordered):
                count += 1
                yield item
        except Exception as exc:  # the mcap library raises many kinds for a cut or corrupt file
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise McapFileError(
                f"{path}: truncated or corrupt MCAP after {count} messages ({type(exc).__name__}: {reason})"
            ) from None
    if not ordered:
        raise McapFileError(f"{path}: truncated MCAP (no summary): replayed its {count} complete messages")


class ReplayService(Service[ReplaySettings]):
    """Publishes a recording on its timeline (see the module docstring)."""

    name = SERVICE_NAME
    settings_class = ReplaySettings

    def __init__(self, settings: ReplaySettings, vehicle: VehicleConfig) -> None:
        super().__init__(settings, vehicle)
        self.path = Path(settings.path)
        check_mcap_file(self.path)  # before connecting
        self._filters = [zenoh.KeyExpr(expr) for expr in settings.keys]
        self._publishers: dict[int, Any] = {}  # channel id -> zenoh publisher; None: skipped
        self._lock = threading.Lock()
        self._counters = dict.fromkeys(
            (
                "messages_published",
                "bytes_published",
                "channels",
                "channels_skipped",
                "passes",
                "publish_errors",
            ),
            0,
        )
        self._session: zenoh.Session | None = None
        self._first_publish = threading.Event()

    def setup(self, ctx: ServiceContext) -> None:
        self._session = ctx.session
        _log.info(
            "%s: %s at rate %s%s, keys %s",
            ctx.service,
            self.path,
            self.settings.rate,
            ", looping" if self.settings.loop else "",
            ", ".join(self.settings.keys),
        )

    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        while not stop.is_set():
            self._one_pass(ctx, stop)
            with self._lock:
                self._counters["passes"] += 1
            if not self.settings.loop:
                return

    def counters(self) -> Mapping[str, int]:
        with self._lock:
            return dict(self._counters)

    def status(self) -> HealthStatus | None:
        return None

    def close(self) -> None:
        for publisher in self._publishers.values():
            if publisher is not None:
                with contextlib.suppress(zenoh.ZError):
                    publisher.undeclare()
        self._publishers.clear()

    # --- internals ----------------------------------------------------------------------------------
    def _publisher(self, ctx: ServiceContext, schema: Schema | None, channel: Channel) -> Any:
        if channel.id in self._publishers:
            return self._publishers[channel.id]
        publisher = None
        wanted = any(f.intersects(zenoh.KeyExpr(channel.topic)) for f in self._filters)
        if wanted and channel.message_encoding == MCAP_MESSAGE_ENCODING and schema is not None:
            assert self._session is not None
            publisher = self._session.declare_publisher(
                channel.topic,
                encoding=zenoh.Encoding(f"{ENCODING_PREFIX};{schema.name}"),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            if self.settings.wait_subscribers_s > 0.0:
                _wait_matching(publisher, self.settings.wait_subscribers_s)
            with self._lock:
                self._counters["channels"] += 1
        elif wanted:
            with self._lock:
                self._counters["channels_skipped"] += 1
            _log.warning("%s: channel %s is not protobuf: skipped", ctx.service, channel.topic)
        self._publishers[channel.id] = publisher
        return publisher

    def _one_pass(self, ctx: ServiceContext, stop: threading.Event) -> None:
        rate = self.settings.rate
        first_log_ns: int | None = None
        start_s = time.monotonic()
        for schema, channel, message in read_messages(self.path):
            if stop.is_set():
                return
            publisher = self._publisher(ctx, schema, channel)
            if publisher is None:
                continue
            if first_log_ns is None:
                first_log_ns, start_s = message.log_time, time.monotonic()
            if rate > 0.0:
                due_s = start_s + (message.log_time - first_log_ns) / NS_PER_S / rate
                while (wait_s := due_s - time.monotonic()) > 0.0:
                    if stop.wait(min(wait_s, POLL_S)):
                        return
            try:
                publisher.put(message.data)
            except zenoh.ZError as exc:
                with self._lock:
                    self._counters["publish_errors"] += 1
                    n = self._counters["publish_errors"]
                ctx.record_error(f"cannot publish on {channel.topic}: {exc}")
                if n == 1 or n % LOG_EVERY_N == 0:
                    _log.warning("%s: cannot publish on %s (#%d): %s", ctx.service, channel.topic, n, exc)
                continue
            ctx.count_output()
            with self._lock:
                self._counters["messages_published"] += 1
                self._counters["bytes_published"] += len(message.data)


def _wait_matching(publisher: Any, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not publisher.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.005)
