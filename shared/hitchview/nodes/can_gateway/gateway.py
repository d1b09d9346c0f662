"""The can-gateway: CAN frames in, IMU orientations, raw frame batches and health out, over Zenoh.

    with open_session(client_config(endpoint)) as session:
        gateway = CanGateway(session, vehicle.name, imu_mounts(vehicle), bus="can0")
        gateway.run(bus_messages(bus, stop=stop), stop=stop)

Inputs are any iterator of `can.Message` (a python-can bus, a log file) or a `ZenohBus`: the
`CanFrameBatch`es another gateway publishes on `hitchview/<vehicle>/can/<bus>/frames` (a remote bus).
Outputs, all under `hitchview/<vehicle>/`:
- `imu/<body>/orientation`: one `ImuOrientation` per decoded VDS + VDS2 pair (`ImuDecoder`), stamped
  with the CAN receive time of the frame that completed it;
- `can/<bus>/frames`: the frames received, in `CanFrameBatch`es closed every `CAN_BATCH_PERIOD_NS` of frame
  time, `BATCH_MAX_AGE_S` of wall time or `BATCH_MAX_FRAMES` frames. Only for a local input: frames
  that came from Zenoh are never published again (no echo between gateways);
- `health/can-gateway`: the service runtime's `ServiceHealth` (`hitchview.service.Health`) with the
  gateway's counters and status (STARTING before the first frame, DEGRADED after `INPUT_STALE_S`
  without one). Run as a service (`hitchview.nodes.can_gateway.service`), the runtime owns it; a
  gateway built on a bare session makes its own, reporting while `run` runs and a last STOPPING report after.

Frames become batches and back through `hitchview.adapters.can`, exactly (identifier, flags, data,
integer ns stamps; received frames are `StampedMessage`s). Bad input is counted, never raised, and
goes into health's `dropped_malformed`: a malformed sample on the frames key, an invalid frame in a
batch (`frames_malformed`), an IMU group too short for its signals or a malformed identifier
(`rejected_short`, `rejected_malformed`). Frames of other PGNs or addresses are normal bus traffic,
`ignored`, not malformed.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import can
import zenoh

from hitchview.adapters.can import BatchCounts, batch_from_messages, messages_from_batch
from hitchview.adapters.imu import orientation_from_sample
from hitchview.can.j1939 import ImuDecoder, ImuMount, StampedMessage, frame_stamp_ns
from hitchview.closing import Closeable
from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import CAN_BATCH_PERIOD_NS, DEFAULT_CAN_BUS, NS_PER_S
from hitchview.msgs import CanFrameBatch, ImuOrientation, ServiceHealth
from hitchview.service.health import Health, HealthStatus
from hitchview.transport import Publisher, QueueSubscriber, keys

__all__ = [
    "BATCH_MAX_AGE_S",
    "BATCH_MAX_FRAMES",
    "INPUT_STALE_S",
    "SERVICE_NAME",
    "CanGateway",
    "ZenohBus",
]

_log = logging.getLogger(__name__)

SERVICE_NAME = "can-gateway"
# A batch is also closed this long (wall clock, s) after its first frame: a quiet live bus still
# delivers its last frames within one period.
BATCH_MAX_AGE_S = CAN_BATCH_PERIOD_NS / NS_PER_S
# A 1 Mbit/s bus carries at most ~18 classic frames per ms; 500 per batch bounds a burst (and the
# payload, <= ~40 kB) when a log is replayed as fast as possible.
BATCH_MAX_FRAMES = 500
# Health turns DEGRADED when a running input has delivered no frame for this long, s.
INPUT_STALE_S = 2.0
# Frames between the reader thread and the gateway loop: ~1 s of a busy J1939 bus. A full queue
# blocks the reader (a log waits; a live bus backs up into python-can's / the kernel's buffer).
INPUT_QUEUE_DEPTH = 2000
# Longest the loop or the reader blocks before looking at its stop event again, s.
POLL_S = 0.05
# On shutdown, how long to wait for the reader thread (an input blocking in recv), s.
READER_JOIN_TIMEOUT_S = 2.0
# ARI rates go into an orientation only when at most this much older than it: the CPAC sends every
# group once per 50 ms cycle, so one cycle late is still the current motion.
RATES_MAX_AGE_NS = 100_000_000
# Remote queue depth for a ZenohBus: 1 s of 10 ms batches.
REMOTE_QUEUE_DEPTH = 100
# Log the first publish error and then one in this many (a broken route at 100 Hz must not flood).
LOG_EVERY_N = 100


# ==== A remote bus ======================================================================================
class ZenohBus(Closeable):
    """A remote bus: the `CanFrameBatch`es on `hitchview/<vehicle>/can/<bus>/frames`, as frames.

    Malformed payloads are dropped and counted by the subscriber (`batches_malformed`), invalid frames
    in a valid batch by `messages_from_batch` (`frames_malformed`). A `CanGateway` given a ZenohBus
    never publishes its frames again.
    """

    def __init__(
        self, session: zenoh.Session, vehicle: str, bus: str, *, depth: int = REMOTE_QUEUE_DEPTH
    ) -> None:
        self.vehicle = vehicle
        self.bus = bus
        self.key = keys.can_frames(vehicle, bus)
        self._counts = BatchCounts()
        self._batches_received = 0
        self._on_malformed_frames: Callable[[int], None] | None = None
        self._subscriber = QueueSubscriber(session, self.key, CanFrameBatch, depth=depth)

    def count_malformed_frames_into(self, count: Callable[[int], None]) -> None:
        """Also report each batch's invalid frames to `count` (a gateway's `Health.count_malformed`)."""
        self._on_malformed_frames = count

    @property
    def subscription(self) -> QueueSubscriber[CanFrameBatch]:
        """The typed subscription of the frames key (its counters flow into the gateway's health)."""
        return self._subscriber

    def messages(
        self, stop: threading.Event | None = None, idle_timeout_s: float | None = None
    ) -> Iterator[StampedMessage]:
        """Frames of the batches received, in order; until `stop` is set or `idle_timeout_s` passes."""
        idle_since = time.monotonic()
        while stop is None or not stop.is_set():
            received = self._subscriber.get(timeout_s=POLL_S)
            if received is None:
                if idle_timeout_s is not None and time.monotonic() - idle_since >= idle_timeout_s:
                    return
                continue
            idle_since = time.monotonic()
            self._batches_received += 1
            malformed_before = self._counts.frames_malformed
            messages = messages_from_batch(received.msg, self._counts)
            malformed = self._counts.frames_malformed - malformed_before
            if malformed and self._on_malformed_frames is not None:
                self._on_malformed_frames(malformed)
            yield from messages

    def counters(self) -> dict[str, int]:
        """Counters for the gateway's health: batches received / malformed / overflowed, bad frames."""
        sub = self._subscriber.counters()
        return {
            "batches_received": self._batches_received,
            "batches_malformed": sub["dropped_malformed"] + sub["dropped_wrong_schema"],
            "batches_dropped_overflow": sub["dropped_overflow"],
            "frames_malformed": self._counts.frames_malformed,
        }

    def close(self) -> None:
        self._subscriber.close()


# ==== The gateway =======================================================================================
_END = object()  # the reader's "input exhausted"


@dataclass(frozen=True, slots=True)
class _ReaderFailed:
    error: BaseException


@dataclass(slots=True)
class _PendingBatch:
    messages: list[can.Message] = field(default_factory=list)
    first_stamp_ns: int = 0
    opened_monotonic_s: float = 0.0


class CanGateway(Closeable):
    """Decodes and republishes one bus (see the module docstring for keys and policies).

    session: an open zenoh session (the caller closes it). vehicle: the vehicle name of the keys.
    mounts: {source address: ImuMount}, e.g. `imu_mounts(load_vehicle(path))`. bus: the bus name of
    the frames key. publish_frames: publish raw batches (never for a ZenohBus input).
    block_when_congested: zenoh BLOCK instead of DROP, for replaying a log faster than real time.
    health: the service runtime's health to count into (None: one of its own on `health/<service>`).
    measure_latency: record each orientation's latency (publish time - CAN receive stamp); off for
    logs, whose stamps are the recording's.
    """

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str,
        mounts: Mapping[int, ImuMount],
        *,
        bus: str = DEFAULT_CAN_BUS,
        publish_frames: bool = True,
        block_when_congested: bool = False,
        service: str = SERVICE_NAME,
        health: Health | None = None,
        measure_latency: bool = True,
    ) -> None:
        self.vehicle = vehicle
        self.bus = bus
        self.service = service
        self.publish_frames = publish_frames
        self.decoder = ImuDecoder(mounts)
        congestion = zenoh.CongestionControl.BLOCK if block_when_congested else None
        self._imu_publishers: dict[str, Publisher[ImuOrientation]] = {
            body: Publisher(
                session, keys.imu_orientation(vehicle, body), ImuOrientation, congestion_control=congestion
            )
            for body in sorted({mount.body for mount in mounts.values()})
        }
        self._frames_publisher = Publisher(
            session, keys.can_frames(vehicle, bus), CanFrameBatch, congestion_control=congestion
        )
        self._owns_health = health is None
        self.health = Health(session, vehicle, service) if health is None else health
        self.measure_latency = measure_latency
        self._batch_counts = BatchCounts()
        self._pending = _PendingBatch()
        self._counters: dict[str, int] = dict.fromkeys(
            (
                "frames_received",
                "samples_published",
                "batches_published",
                "frames_published",
                "publish_errors",
            ),
            0,
        )
        self._remote_buses: list[ZenohBus] = []
        self._count_frames_as_input = True  # False while the input is a ZenohBus (its batches count)
        self._last_frame_monotonic_s: float | None = None
        for publisher in self._publishers():
            self.health.watch_publisher(publisher)
        self.health.add_counters(self._own_counters)
        if self._owns_health:
            self.health.set_status_hook(self.status)

    # --- public ---------------------------------------------------------------------------------------
    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Wait up to `timeout_s` s until every IMU key (and the frames key, when published) has a
        subscriber; whether they all do. For replays that must not lose their first samples."""
        deadline = time.monotonic() + timeout_s
        publishers = self._publishers() if self.publish_frames else list(self._imu_publishers.values())
        return all(p.wait_for_subscribers(max(0.0, deadline - time.monotonic())) for p in publishers)

    def counters(self) -> dict[str, int]:
        """Every counter the health message carries (monotonic since start): the runtime's
        (`received`, `published`, drops, ...) and the gateway's own."""
        return self.health.counters()

    def status(self) -> HealthStatus:
        """STARTING before the first frame, DEGRADED after `INPUT_STALE_S` without one, else OK."""
        last_s = self._last_frame_monotonic_s
        if last_s is None:
            return HealthStatus(ServiceHealth.STATUS_STARTING, "waiting for the first CAN frame")
        if time.monotonic() - last_s >= INPUT_STALE_S:
            return HealthStatus(
                ServiceHealth.STATUS_DEGRADED, f"no CAN frames for {INPUT_STALE_S:.1f} s or more"
            )
        return HealthStatus(ServiceHealth.STATUS_OK)

    def _own_counters(self) -> dict[str, int]:
        out = {
            **self.decoder.counts.as_dict(),
            **self._counters,
            "frames_unencodable": self._batch_counts.frames_unencodable,
        }
        for remote in self._remote_buses:
            out.update(remote.counters())
        return out

    def run(
        self,
        source: Iterable[can.Message] | ZenohBus,
        stop: threading.Event | None = None,
        max_seconds: float | None = None,
    ) -> dict[str, int]:
        """Process `source` until it ends, `stop` is set or `max_seconds` pass; returns the counters.

        The source is read on a thread of its own, so batches go out on time even while it blocks.
        Frames of a local source count as inputs; from a ZenohBus, its batches do (its subscription
        counts them, and its malformed payloads). An exception of the source (e.g. CanInputError for
        a broken log) is raised here after the shutdown (last batch published and, with a health of
        its own, a STOPPING report).
        """
        stop = stop if stop is not None else threading.Event()
        reader_stop = threading.Event()
        publish_frames = self.publish_frames
        self._count_frames_as_input = not isinstance(source, ZenohBus)
        if isinstance(source, ZenohBus):
            publish_frames = False  # frames that came from Zenoh go back out only as decoded samples
            if source not in self._remote_buses:
                self._remote_buses.append(source)
                self.health.watch(source.subscription)
                source.count_malformed_frames_into(self.health.count_malformed)
            frames: Iterable[can.Message] = source.messages(reader_stop)
        else:
            frames = source
        inbox: queue.Queue[object] = queue.Queue(maxsize=INPUT_QUEUE_DEPTH)
        reader = threading.Thread(
            target=_read_into, args=(frames, inbox, reader_stop), name=f"{self.service}-reader", daemon=True
        )
        deadline_s = None if max_seconds is None else time.monotonic() + max_seconds
        failure: BaseException | None = None
        if self._owns_health:
            self.health.start()
        reader.start()
        try:
            while not stop.is_set():
                now_s = time.monotonic()
                if deadline_s is not None and now_s >= deadline_s:
                    break
                # Wake for whichever comes first: a frame, the open batch's age limit, a poll.
                wake_s = now_s + POLL_S
                if self._pending.messages:
                    wake_s = min(wake_s, self._pending.opened_monotonic_s + BATCH_MAX_AGE_S)
                if deadline_s is not None:
                    wake_s = min(wake_s, deadline_s)
                try:
                    item = inbox.get(timeout=max(0.0, wake_s - now_s))
                except queue.Empty:
                    item = None
                if item is _END:
                    break
                if isinstance(item, _ReaderFailed):
                    failure = item.error
                    break
                if isinstance(item, can.Message):
                    self._handle(item, publish_frames)
                now_s = time.monotonic()
                pending = self._pending
                if pending.messages and now_s - pending.opened_monotonic_s >= BATCH_MAX_AGE_S:
                    self._flush()
        finally:
            reader_stop.set()
            self._flush()
            if self._owns_health:
                self.health.stop()
            reader.join(timeout=READER_JOIN_TIMEOUT_S)
            if reader.is_alive():
                _log.warning(
                    "%s: input reader still blocked after %.1f s", self.service, READER_JOIN_TIMEOUT_S
                )
        if failure is not None:
            raise failure
        return self.counters()

    def close(self) -> None:
        """Undeclare the publishers, and the own health (idempotent; closing the session does it too)."""
        for publisher in self._publishers():
            publisher.close()
        if self._owns_health:
            self.health.close()

    # --- internals ------------------------------------------------------------------------------------
    def _publishers(self) -> list[Publisher[Any]]:
        return [*self._imu_publishers.values(), self._frames_publisher]

    def _handle(self, message: can.Message, publish_frames: bool) -> None:
        self._counters["frames_received"] += 1
        if self._count_frames_as_input:
            self.health.count_input()
        self._last_frame_monotonic_s = time.monotonic()
        counts = self.decoder.counts
        malformed_before = counts.rejected_short + counts.rejected_malformed
        sample = self.decoder.feed(message)
        if counts.rejected_short + counts.rejected_malformed != malformed_before:
            self.health.count_malformed()
        if sample is not None:
            self._publish_sample(sample)
        if not publish_frames:
            return
        pending = self._pending
        stamp_ns = frame_stamp_ns(message)
        if pending.messages and (
            len(pending.messages) >= BATCH_MAX_FRAMES
            or stamp_ns - pending.first_stamp_ns >= CAN_BATCH_PERIOD_NS
        ):
            self._flush()
        if not pending.messages:
            pending.first_stamp_ns = stamp_ns
            pending.opened_monotonic_s = time.monotonic()
        pending.messages.append(message)

    def _publish_sample(self, sample: ImuSample) -> None:
        mount = self.decoder.imus[sample.source_address]
        rates = self.decoder.latest_rates.get(sample.source_address)
        if rates is not None and not 0 <= sample.stamp_ns - rates.stamp_ns <= RATES_MAX_AGE_NS:
            rates = None
        try:
            self._imu_publishers[mount.body].put(orientation_from_sample(sample, mount, rates))
        except (ValueError, zenoh.ZError) as exc:  # e.g. a frame without a receive time (stamp 0)
            self._publish_error("orientation", exc)
            return
        self._counters["samples_published"] += 1
        if self.measure_latency:
            self.health.record_latency(sample.stamp_ns)

    def _flush(self) -> None:
        pending = self._pending
        if not pending.messages:
            return
        batch = batch_from_messages(pending.messages, self.bus, counts=self._batch_counts)
        pending.messages = []
        if not batch.frames:
            return
        try:
            self._frames_publisher.put(batch)
        except (ValueError, zenoh.ZError) as exc:
            self._publish_error("frame batch", exc)
            return
        self._counters["batches_published"] += 1
        self._counters["frames_published"] += len(batch.frames)

    def _publish_error(self, what: str, exc: Exception) -> None:
        self._counters["publish_errors"] += 1
        self.health.record_error(f"cannot publish {what}: {exc}")
        n = self._counters["publish_errors"]
        if n == 1 or n % LOG_EVERY_N == 0:
            _log.warning("%s: cannot publish %s (#%d): %s", self.service, what, n, exc)


def _read_into(frames: Iterable[can.Message], inbox: queue.Queue[object], stop: threading.Event) -> None:
    """Reader thread: move frames into `inbox` (blocking while it is full) until the input ends or `stop`."""
    iterator = iter(frames)
    try:
        for message in iterator:
            while not stop.is_set():
                try:
                    inbox.put(message, timeout=POLL_S)
                    break
                except queue.Full:
                    continue
            if stop.is_set():
                return
        _put_final(inbox, _END, stop)
    except Exception as exc:  # handed to the gateway loop, which raises it after shutting down
        _put_final(inbox, _ReaderFailed(exc), stop)
    finally:
        close = getattr(iterator, "close", None)
        if close is not None:
            with contextlib.suppress(Exception):
                close()


def _put_final(inbox: queue.Queue[object], item: object, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            inbox.put(item, timeout=POLL_S)
            return
        except queue.Full:
            continue
