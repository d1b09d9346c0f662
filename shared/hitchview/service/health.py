"""One health implementation for every service: counters, rates, latency, errors -> ServiceHealth.

    health = Health(session, vehicle, "can-gateway")
    health.watch(subscriber)          # its received / malformed / dropped counts flow in
    health.watch_publisher(publisher) # its published count flows in
    health.count_input(); health.record_latency(msg.stamp_ns); health.record_error("...")
    health.start()                    # a report every HEALTH_PERIOD_S on hitchview/<vehicle>/health/<service>
    ...
    health.stop()                     # the last report, STATUS_STOPPING

Counters (monotonic since start): `received` (decoded subscription samples + `count_input`),
`published` (samples put by watched publishers + `count_output`), `dropped_malformed`,
`dropped_wrong_schema`, `dropped_overflow`, `dropped` (`count_dropped`), `superseded` (latest-wins
samples never taken: skipped, by design), `errors` (`record_error` + subscriber callback errors),
then the service's own (`add_counters`; the runtime's names win a clash).
Metrics over the last period: `input_rate_hz`, `output_rate_hz`, `drop_rate_hz`, and when the
period saw any, `latency_p50_ms` / `latency_max_ms` (publish time - capture stamp); when an error
was ever recorded, `last_error_age_s`.
Status: the service's status hook (default: STARTING until the first input or output, then OK);
an OK turns DEGRADED for `ERROR_DEGRADES_S` after an error, the message saying which.
"""

from __future__ import annotations

import collections
import logging
import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import zenoh

import hitchview
from hitchview.closing import Closeable
from hitchview.core.vocabulary import NS_PER_MS, NS_PER_S, now_ns
from hitchview.msgs import ServiceHealth
from hitchview.transport import Publisher, keys

__all__ = [
    "ERROR_DEGRADES_S",
    "HEALTH_PERIOD_S",
    "CounterSource",
    "Health",
    "HealthStatus",
]

_log = logging.getLogger(__name__)

HEALTH_PERIOD_S = 1.0
# A recorded error keeps an otherwise OK service DEGRADED this long, s.
ERROR_DEGRADES_S = 10.0
# Latencies kept per period for the percentiles (the newest win); bounds memory at high rates.
MAX_LATENCY_SAMPLES = 10_000
# Log the first failed health put and then one in this many.
LOG_EVERY_N = 100
# Subscriber counters summed into the runtime's counters of the same name.
_SUMMED = ("dropped_malformed", "dropped_wrong_schema", "dropped_overflow", "superseded")

Status = ServiceHealth.Status


@dataclass(frozen=True, slots=True)
class HealthStatus:
    """What a service says about itself: a ServiceHealth status and, unless OK, why."""

    status: Status
    message: str = ""


class CounterSource(Protocol):
    """A subscriber (typed, queue or latest-wins): `counters()` with at least `received`."""

    def counters(self) -> Mapping[str, int]: ...


class Health(Closeable):
    """Counts for one service and publishes its ServiceHealth (thread-safe: count from any thread)."""

    def __init__(
        self, session: zenoh.Session, vehicle: str, service: str, *, period_s: float = HEALTH_PERIOD_S
    ) -> None:
        if not period_s > 0.0:
            raise ValueError(f"health period must be > 0 s, got {period_s}")
        self.service = service
        self.period_s = period_s
        self._publisher = Publisher(session, keys.health(vehicle, service), ServiceHealth)
        self._lock = threading.Lock()
        self._own = dict.fromkeys(("received", "published", "dropped_malformed", "dropped", "errors"), 0)
        self._sources: list[CounterSource] = []
        self._published_sources: list[Callable[[], int]] = []
        self._extra: list[Callable[[], Mapping[str, int]]] = []
        self._status_hook: Callable[[], HealthStatus | None] | None = None
        self._latencies_ns: collections.deque[int] = collections.deque(maxlen=MAX_LATENCY_SAMPLES)
        self._last_error: tuple[float, str] | None = None
        self._started_s = time.monotonic()
        self._mark: tuple[float, int, int, int] = (self._started_s, 0, 0, 0)
        self._put_errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- what flows in ------------------------------------------------------------------------------
    def watch(self, source: CounterSource) -> None:
        """Sum a subscriber's counters into health (received, drops, callback errors)."""
        with self._lock:
            self._sources.append(source)

    def watch_publisher(self, publisher: Publisher[Any]) -> None:
        """Count what a publisher puts (`published`) as the service's output."""
        with self._lock:
            self._published_sources.append(lambda: publisher.published)

    def add_counters(self, counters: Callable[[], Mapping[str, int]]) -> None:
        """Add a service's own counters to every report."""
        with self._lock:
            self._extra.append(counters)

    def set_status_hook(self, hook: Callable[[], HealthStatus | None] | None) -> None:
        """The service's own status, asked at every report; a hook returning None leaves it to the
        default rule (STARTING until the first input or output, then OK)."""
        self._status_hook = hook

    def count_input(self, n: int = 1) -> None:
        """Inputs that did not come through a watched subscriber (e.g. CAN frames from a bus)."""
        self._add("received", n)

    def count_output(self, n: int = 1) -> None:
        """Outputs that did not go through a watched publisher."""
        self._add("published", n)

    def count_malformed(self, n: int = 1) -> None:
        """Malformed input the service found itself (dropped)."""
        self._add("dropped_malformed", n)

    def count_dropped(self, n: int = 1) -> None:
        """Other input dropped by the service (e.g. too old)."""
        self._add("dropped", n)

    def record_latency(self, stamp_ns: int, published_ns: int | None = None) -> None:
        """Latency of one output: its publish time (default now) minus the capture stamp of its data."""
        latency_ns = (now_ns() if published_ns is None else published_ns) - stamp_ns
        with self._lock:
            self._latencies_ns.append(latency_ns)

    def record_error(self, text: str) -> None:
        """A failure the service survived; counted, and the latest one goes into the message."""
        with self._lock:
            self._own["errors"] += 1
            self._last_error = (time.monotonic(), text.splitlines()[0] if text else "error")

    def _add(self, name: str, n: int) -> None:
        if n < 0:
            raise ValueError(f"{name}: count must be >= 0, got {n}")
        with self._lock:
            self._own[name] += n

    # --- what goes out ------------------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        """Every counter of the next report."""
        with self._lock:
            sources = list(self._sources)
            published_sources = list(self._published_sources)
            extra = list(self._extra)
            own = dict(self._own)
        out: dict[str, int] = {}
        for counters in extra:
            out.update(counters())
        standard = {**own, "dropped_wrong_schema": 0, "dropped_overflow": 0, "superseded": 0}
        for source in sources:
            counts = source.counters()
            standard["received"] += counts.get("received", 0)
            standard["errors"] += counts.get("callback_errors", 0)
            for name in _SUMMED:
                standard[name] += counts.get(name, 0)
        standard["published"] += sum(count() for count in published_sources)
        out.update(standard)
        return out

    def report(self, status: Status | None = None, message: str = "") -> ServiceHealth:
        """The ServiceHealth of now; `status` (with `message`) overrides the service's own.

        Each report starts a new period for the rates and latencies."""
        now_s = time.monotonic()
        counters = self.counters()
        drops = (
            counters["dropped_malformed"]
            + counters["dropped_wrong_schema"]
            + counters["dropped_overflow"]
            + counters["dropped"]
        )
        with self._lock:
            latencies = sorted(self._latencies_ns)
            self._latencies_ns.clear()
            mark_s, mark_in, mark_out, mark_drops = self._mark
            self._mark = (now_s, counters["received"], counters["published"], drops)
            last_error = self._last_error
        metrics: dict[str, float] = {}
        elapsed_s = now_s - mark_s
        if elapsed_s > 0.0:
            metrics["input_rate_hz"] = (counters["received"] - mark_in) / elapsed_s
            metrics["output_rate_hz"] = (counters["published"] - mark_out) / elapsed_s
            metrics["drop_rate_hz"] = (drops - mark_drops) / elapsed_s
        if latencies:
            metrics["latency_p50_ms"] = latencies[len(latencies) // 2] / NS_PER_MS
            metrics["latency_max_ms"] = latencies[-1] / NS_PER_MS
        if last_error is not None:
            metrics["last_error_age_s"] = now_s - last_error[0]
        said = self._status(counters, now_s, last_error) if status is None else HealthStatus(status, message)
        return ServiceHealth(
            stamp_ns=now_ns(),
            frame_id=self.service,
            status=said.status,
            counters=counters,
            metrics=metrics,
            message=said.message,
            uptime_ns=round((now_s - self._started_s) * NS_PER_S),
            pid=os.getpid(),
            version=hitchview.__version__,
        )

    def _status(
        self, counters: Mapping[str, int], now_s: float, last_error: tuple[float, str] | None
    ) -> HealthStatus:
        hook = self._status_hook
        said = hook() if hook is not None else None
        if said is None:
            if counters["received"] or counters["published"]:
                said = HealthStatus(ServiceHealth.STATUS_OK)
            else:
                said = HealthStatus(ServiceHealth.STATUS_STARTING, "no input or output yet")
        if said.status == ServiceHealth.STATUS_OK and last_error is not None:
            age_s = now_s - last_error[0]
            if age_s < ERROR_DEGRADES_S:
                return HealthStatus(
                    ServiceHealth.STATUS_DEGRADED, f"error {age_s:.0f} s ago: {last_error[1]}"
                )
        return said

    def publish(self, status: Status | None = None, message: str = "") -> ServiceHealth:
        """Build a report (see `report`) and put it; a failed put is logged and counted, not raised."""
        health = self.report(status, message)
        try:
            self._publisher.put(health)
        except (ValueError, zenoh.ZError) as exc:
            self._put_errors += 1
            if self._put_errors == 1 or self._put_errors % LOG_EVERY_N == 0:
                _log.warning("%s: cannot publish health (#%d): %s", self.service, self._put_errors, exc)
        return health

    # --- periodic reporting -------------------------------------------------------------------------
    def start(self) -> None:
        """Publish now and then every period on a thread of its own, until `stop`."""
        if self._thread is not None:
            raise RuntimeError(f"{self.service}: health reporting already started")
        self.publish()
        self._thread = threading.Thread(target=self._loop, name=f"{self.service}-health", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        next_s = time.monotonic() + self.period_s
        while not self._stop.wait(max(0.0, next_s - time.monotonic())):
            try:
                self.publish()
            except Exception:  # a broken counter hook must not end health reporting
                _log.exception("%s: health report failed", self.service)
            # Stay on the period's grid unless a whole period was missed.
            next_s = max(next_s + self.period_s, time.monotonic())

    def stop(self, message: str = "") -> ServiceHealth:
        """End periodic reporting and publish the last report: STATUS_STOPPING, with `message`."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        return self.publish(ServiceHealth.STATUS_STOPPING, message)

    def close(self) -> None:
        """Stop reporting (no final report) and undeclare the publisher (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self._publisher.close()
