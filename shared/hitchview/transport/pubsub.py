"""Typed publishers and subscribers: one schema per key, payload = `hitchview.msgs.encode(msg)`.

The zenoh encoding of every sample is `application/protobuf;<schema full name>`, so a third-party
subscriber (or the recorder) can tell what a key carries without the layout. A subscriber drops,
and counts, a sample whose encoding names another schema or whose payload does not decode: a bad
publisher never raises into zenoh's callback thread.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import zenoh
from google.protobuf.message import Message

from hitchview.closing import Closeable
from hitchview.errors import DecodeError
from hitchview.msgs import codec
from hitchview.transport import keys

__all__ = [
    "ENCODING_PREFIX",
    "Publisher",
    "QueueSubscriber",
    "Received",
    "Subscriber",
    "encoding_for",
    "schema_from_encoding",
]

_log = logging.getLogger(__name__)

M = TypeVar("M", bound=Message)

ENCODING_PREFIX = "application/protobuf"
# Log the first bad sample of a subscriber and then one in this many (a broken publisher at 100 Hz
# must not flood the log).
LOG_EVERY_N = 100
# Polling period while waiting for zenoh's routing to report a matching subscriber, seconds.
_MATCH_POLL_S = 0.005
# After a subscriber matches, wait this long for the route to carry data.
ROUTE_SETTLE_S = 0.2
# QueueSubscriber default depth: about one second of the fastest keys (100 Hz).
DEFAULT_QUEUE_DEPTH = 100
# How long closing a ring-buffered subscriber waits for its pump thread, s.
PUMP_JOIN_S = 2.0


def _matching(publisher: zenoh.Publisher) -> bool:
    """Whether zenoh knows a subscriber matching the publisher's key.

    zenoh's stub types `matching_status` as a bool; it is a MatchingStatus object, which is truthy
    whatever it says, so its `matching` field is the answer.
    """
    return bool(publisher.matching_status.matching)  # type: ignore[attr-defined]


def encoding_for(schema: codec.SchemaRef) -> zenoh.Encoding:
    """`application/protobuf;<schema full name>` for a registered schema."""
    return zenoh.Encoding.APPLICATION_PROTOBUF.with_schema(codec.schema_name(schema))


def schema_from_encoding(encoding: zenoh.Encoding | str) -> str | None:
    """Schema name carried by a protobuf encoding; None when the sample declares no protobuf schema."""
    text = str(encoding)
    prefix, sep, schema = text.partition(";")
    if prefix != ENCODING_PREFIX or not sep or not schema:
        return None
    return schema


def _check_key_schema(key: str, schema: type[Message]) -> None:
    expected = keys.schema_name_for_key(key)  # KeyError when not in the layout
    actual = schema.DESCRIPTOR.full_name
    if expected != actual:
        raise ValueError(f"key {key!r} carries {expected}, not {actual} (one schema per key)")


class _Declared(Closeable):
    """A zenoh publisher or subscriber held by one of ours: closed once, usable as a context manager."""

    _closed: bool = False

    def _undeclare(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Undeclare it (idempotent; closing the session also does it)."""
        if not self._closed:
            self._closed = True
            self._undeclare()


class Publisher(_Declared, Generic[M]):
    """Publishes messages of one schema on one concrete key.

    check_key: require the key to be in the layout (`hitchview.transport.keys`) with this schema.
    priority / congestion_control / express: passed to zenoh (None keeps zenoh's defaults, i.e.
    DROP under congestion, which is right for sensor streams).
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        schema: type[M],
        *,
        check_key: bool = True,
        priority: zenoh.Priority | None = None,
        congestion_control: zenoh.CongestionControl | None = None,
        express: bool | None = None,
    ) -> None:
        if not keys.is_concrete(key):
            raise ValueError(f"cannot publish on wildcard key {key!r}")
        self.schema: type[M] = codec.schema_class(schema)  # type: ignore[assignment]
        if check_key:
            _check_key_schema(key, self.schema)
        self.key = key
        self.schema_name = self.schema.DESCRIPTOR.full_name
        self.published = 0
        self._closed = False
        self._publisher = session.declare_publisher(
            key,
            encoding=encoding_for(self.schema),
            priority=priority,
            congestion_control=congestion_control,
            express=express,
        )

    def put(self, msg: M) -> None:
        """Encode (validating: ValueError if malformed) and publish `msg`; TypeError on a wrong type."""
        if type(msg) is not self.schema:
            raise TypeError(f"publisher on {self.key!r} takes {self.schema_name}, got {type(msg).__name__}")
        self.put_encoded(codec.encode(msg))

    def put_encoded(self, payload: bytes) -> None:
        """Publish bytes already encoded in this schema (replay from MCAP: no transcoding)."""
        self._publisher.put(payload)
        self.published += 1

    def _undeclare(self) -> None:
        self._publisher.undeclare()  # type: ignore[no-untyped-call, unused-ignore]  # zenoh stub: unannotated (strict-only check)

    def has_subscribers(self) -> bool:
        """Whether zenoh currently knows of a subscriber matching this key."""
        return _matching(self._publisher)

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Block up to `timeout_s` seconds until a matching subscriber is known; return whether one is."""
        deadline = time.monotonic() + timeout_s
        while not _matching(self._publisher):
            if time.monotonic() >= deadline:
                return False
            time.sleep(_MATCH_POLL_S)
        # Matching is reported before the router's data route is in place (seen in tests: the
        # first sample was sometimes lost); a short settle makes "matched" mean "deliverable".
        time.sleep(ROUTE_SETTLE_S)
        return True


@dataclass(frozen=True)
class Received(Generic[M]):
    """A decoded sample: the message, the concrete key it came on, and local receive time (ns epoch)."""

    msg: M
    key: str
    received_ns: int


class _TypedSubscriber(_Declared, Generic[M]):
    """Decoding, counting and `latest()`; subclasses decide what happens to each message."""

    # Counters a subclass adds; they must exist before the first sample can arrive.
    _EXTRA_COUNTERS: tuple[str, ...] = ()

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        schema: type[M],
        *,
        check_key: bool,
        ring_capacity: int | None = None,
    ) -> None:
        self.schema: type[M] = codec.schema_class(schema)  # type: ignore[assignment]
        if check_key:
            _check_key_schema(key, self.schema)
        self.key = key
        self.schema_name = self.schema.DESCRIPTOR.full_name
        self._lock = threading.Lock()
        self._latest: Received[M] | None = None
        self._counters = {
            "received": 0,
            "dropped_malformed": 0,
            "dropped_wrong_schema": 0,
            "ignored_delete": 0,
            "callback_errors": 0,
            **dict.fromkeys(self._EXTRA_COUNTERS, 0),
        }
        self._closed = False
        self._pump: threading.Thread | None = None
        self._subscriber: zenoh.Subscriber[None] | zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]]
        if ring_capacity is None:
            self._subscriber = session.declare_subscriber(key, self._on_sample)
        else:
            # Samples wait in zenoh's own ring buffer (newest kept) and a thread of ours takes them:
            # zenoh's receiving thread never waits for the GIL. With a Python callback it does, for as
            # long as another thread holds the GIL (a numpy call on a megapixel image: 10 ms and more),
            # and six large images arriving together then back up to the router, which drops
            # fragmented samples after 50 ms of congestion.
            if ring_capacity < 1:
                raise ValueError(f"ring_capacity must be >= 1, got {ring_capacity}")
            ring = session.declare_subscriber(key, zenoh.handlers.RingChannel(ring_capacity))
            self._subscriber = ring
            self._pump = threading.Thread(
                target=self._pump_loop, args=(ring.handler,), name=f"pump-{key}", daemon=True
            )
            self._pump.start()

    # --- counters (read without the lock: int reads are atomic, values are monotonic) ---
    @property
    def received(self) -> int:
        """Samples decoded and delivered."""
        return self._counters["received"]

    @property
    def dropped_malformed(self) -> int:
        """Samples dropped because their payload did not decode as the schema."""
        return self._counters["dropped_malformed"]

    @property
    def dropped_wrong_schema(self) -> int:
        """Samples dropped because their encoding named another schema."""
        return self._counters["dropped_wrong_schema"]

    @property
    def callback_errors(self) -> int:
        """Exceptions raised by the user's callback (caught, logged, counted)."""
        return self._counters["callback_errors"]

    def counters(self) -> dict[str, int]:
        """Snapshot of all counters, for ServiceHealth.counters."""
        with self._lock:
            return dict(self._counters)

    def latest(self) -> M | None:
        """The newest decoded message, or None before the first one."""
        latest = self._latest
        return None if latest is None else latest.msg

    def latest_received(self) -> Received[M] | None:
        """The newest decoded sample with its key and receive time, or None."""
        return self._latest

    def _count(self, name: str) -> int:
        with self._lock:
            self._counters[name] += 1
            return self._counters[name]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on a zenoh thread: must never raise.
        received_ns = codec.now_ns()
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                self._count("ignored_delete")
                return
            key = str(sample.key_expr)
            declared = schema_from_encoding(sample.encoding)
            if declared is not None and declared != self.schema_name:
                n = self._count("dropped_wrong_schema")
                if n == 1 or n % LOG_EVERY_N == 0:
                    _log.warning(
                        "%s: dropped sample #%d declaring schema %s, expected %s",
                        key,
                        n,
                        declared,
                        self.schema_name,
                    )
                return
            try:
                msg = codec.decode(self.schema, sample.payload.to_bytes())
            except DecodeError as exc:
                n = self._count("dropped_malformed")
                if n == 1 or n % LOG_EVERY_N == 0:
                    _log.warning("%s: dropped malformed sample #%d: %s", key, n, exc)
                return
            received = Received(msg=msg, key=key, received_ns=received_ns)
            with self._lock:
                self._latest = received
                self._counters["received"] += 1
            self._deliver(received)
        except Exception:
            n = self._count("callback_errors")
            if n == 1 or n % LOG_EVERY_N == 0:
                _log.exception("%s: error #%d handling a sample", self.key, n)

    def _pump_loop(self, handler: zenoh.handlers.Handler[zenoh.Sample]) -> None:
        while True:
            try:
                # On the handler, not the subscriber: undeclaring the subscriber meanwhile closes
                # the channel (recv raises) instead of contending for the subscriber object.
                sample = handler.recv()
            except zenoh.ZError:  # closed: undeclared, or the session closed
                return
            self._on_sample(sample)

    def _undeclare(self) -> None:
        self._subscriber.undeclare()  # type: ignore[no-untyped-call, unused-ignore]  # zenoh stub: unannotated (strict-only check)
        if self._pump is not None and self._pump is not threading.current_thread():
            self._pump.join(PUMP_JOIN_S)

    def _deliver(self, received: Received[M]) -> None:
        raise NotImplementedError


class Subscriber(_TypedSubscriber[M]):
    """Subscribes to `key` (may contain '*' in place of a layout parameter) and decodes `schema`.

    callback(received) runs on a zenoh thread for every decoded sample; keep it short (hand work
    to your own thread). With callback None, only `latest()` is kept (e.g. the newest calibration).
    ring_capacity: samples wait in a zenoh ring buffer of this many (the oldest dropped, uncounted:
    for streams where the newest is what counts) and the callback runs on a thread of the
    subscriber's own, so that zenoh's receiving thread never waits for the GIL.
    Malformed payloads are dropped and counted in `dropped_malformed`, never raised.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        schema: type[M],
        callback: Callable[[Received[M]], None] | None = None,
        *,
        check_key: bool = True,
        ring_capacity: int | None = None,
    ) -> None:
        self._callback = callback
        super().__init__(session, key, schema, check_key=check_key, ring_capacity=ring_capacity)

    def _deliver(self, received: Received[M]) -> None:
        if self._callback is not None:
            self._callback(received)


class QueueSubscriber(_TypedSubscriber[M]):
    """Subscriber that queues decoded samples for a service's own thread.

    The queue holds at most `depth` samples; when full the oldest is discarded and counted in
    `dropped_overflow` (a slow consumer sees fresh data, not an ever-growing backlog).
    """

    _EXTRA_COUNTERS = ("dropped_overflow",)

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        schema: type[M],
        *,
        depth: int = DEFAULT_QUEUE_DEPTH,
        check_key: bool = True,
    ) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._queue: collections.deque[Received[M]] = collections.deque(maxlen=depth)
        self._ready = threading.Condition()
        super().__init__(session, key, schema, check_key=check_key)

    @property
    def dropped_overflow(self) -> int:
        """Samples discarded unread because the queue was full."""
        return self._counters["dropped_overflow"]

    def _deliver(self, received: Received[M]) -> None:
        with self._ready:
            if len(self._queue) == self._queue.maxlen:
                self._count("dropped_overflow")
            self._queue.append(received)
            self._ready.notify()

    def get(self, timeout_s: float | None = None) -> Received[M] | None:
        """Oldest queued sample; waits up to `timeout_s` seconds (None: forever), None on timeout."""
        with self._ready:
            if not self._ready.wait_for(lambda: bool(self._queue), timeout=timeout_s):
                return None
            return self._queue.popleft()

    def drain(self) -> list[Received[M]]:
        """Every queued sample, oldest first, without waiting."""
        with self._ready:
            items = list(self._queue)
            self._queue.clear()
            return items
