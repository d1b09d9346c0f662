"""The runtime end to end, in-process over 127.0.0.1: token, health, typed I/O, errors, stop."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh

from hitchview.msgs import ImuOrientation, ServiceHealth
from hitchview.service import (
    RouterUnreachableError,
    RunningService,
    Service,
    ServiceContext,
    ServiceSettings,
    running_service,
)
from hitchview.service.catalog import ServiceEntry
from hitchview.testing import SIM_VEHICLE
from hitchview.transport import Publisher, QueueSubscriber, client_config, encoding_for, keys, open_session
from hitchview.transport.config import router_config
from hitchview.transport.router import open_router
from hitchview.transport.security import AccessControl, load_credentials_file
from hitchview.transport.testing import (
    local_router,
    loopback_endpoint,
    lossless_publisher,
    lossless_put,
    wait_until,
    write_credentials_file,
)

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
SERVICE = "relay"
T0_NS = 1_700_000_000_000_000_000
WAIT_S = 5.0
STOP_BOUND_S = 2.0  # the runtime's requirement
POLL_S = 0.02


class RelaySettings(ServiceSettings):
    fail_after: int | None = None  # raise after this many messages (to test a failing service)


class Relay(Service[RelaySettings]):
    """Tractor orientations in, the same as trailer orientations out."""

    name = SERVICE
    settings_class = RelaySettings

    def setup(self, ctx: ServiceContext) -> None:
        self.inbox = ctx.queue(keys.imu_orientation(ctx.vehicle_name, "tractor"), ImuOrientation)
        # Blocks rather than drops under congestion: the tests count every output.
        self.out = ctx.publisher(
            keys.imu_orientation(ctx.vehicle_name, "trailer"),
            ImuOrientation,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self.relayed = 0

    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        while not stop.is_set():
            received = self.inbox.get(timeout_s=POLL_S)
            if received is None:
                continue
            msg = received.msg
            msg.frame_id = "trailer"
            self.out.put(msg)
            ctx.record_latency(msg.stamp_ns)
            self.relayed += 1
            if self.settings.fail_after is not None and self.relayed >= self.settings.fail_after:
                raise RuntimeError("relay gave up")

    def counters(self) -> dict[str, int]:
        return {"relayed": getattr(self, "relayed", 0)}


def _settings(endpoint: str, **extra: Any) -> RelaySettings:
    return RelaySettings(vehicle=str(SIM_VEHICLE), router=endpoint, **extra)


def _alive(session: zenoh.Session, service: str = SERVICE) -> bool:
    replies = session.liveliness().get(keys.alive(VEHICLE, "*"), timeout=1.0)
    return any(r.ok is not None and str(r.ok.key_expr) == keys.alive(VEHICLE, service) for r in replies)


def _health_until(
    sub: QueueSubscriber[ServiceHealth], done: Callable[[ServiceHealth], bool]
) -> ServiceHealth:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        received = sub.get(timeout_s=POLL_S)
        if received is not None and done(received.msg):
            return received.msg
    raise AssertionError("no such health report")


def test_a_service_end_to_end(router_endpoint: str, connect: Callable[[], zenoh.Session]) -> None:
    observer = connect()
    health = QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)
    out = QueueSubscriber(observer, keys.imu_orientation(VEHICLE, "trailer"), ImuOrientation, depth=100)
    # Whether a report carried latencies: each report holds those of its own period only.
    latency_reported: list[bool] = []

    def relayed_all(h: ServiceHealth) -> bool:
        latency_reported.append("latency_p50_ms" in h.metrics)
        c = h.counters
        return c["dropped_malformed"] == 1 and c["received"] == c["published"] == c["relayed"] == 3

    with running_service(Relay, _settings(router_endpoint)) as service:
        with lossless_publisher(observer, keys.imu_orientation(VEHICLE, "tractor"), ImuOrientation) as source:
            assert wait_until(lambda: _alive(observer), WAIT_S)
            first = _health_until(health, lambda h: True)
            assert first.frame_id == SERVICE and first.status == ServiceHealth.STATUS_STARTING
            assert source.wait_for_subscribers(WAIT_S)
            for i in range(3):
                source.put(ImuOrientation(stamp_ns=T0_NS + i, frame_id="tractor"))
            lossless_put(
                observer, keys.imu_orientation(VEHICLE, "tractor"), b"\xff\xfe", encoding_for(ImuOrientation)
            )
            got = [out.get(timeout_s=WAIT_S) for _ in range(3)]
            assert [r.msg.stamp_ns for r in got if r is not None] == [T0_NS, T0_NS + 1, T0_NS + 2]
            # One report with every count: a report taken between two of them is passed over.
            _health_until(health, relayed_all)
            assert service.ctx.health.counters()["dropped_malformed"] == 1
        stopped_at = time.monotonic()
        service.stop(STOP_BOUND_S)
        stop_s = time.monotonic() - stopped_at
    assert stop_s < STOP_BOUND_S
    last = _health_until(health, lambda h: h.status == ServiceHealth.STATUS_STOPPING)
    latency_reported.append("latency_p50_ms" in last.metrics)
    assert last.counters["published"] == 3 and last.message == ""
    assert any(latency_reported)
    # The router drops the token when it sees the session close, a moment after the stop.
    assert wait_until(lambda: not _alive(observer), WAIT_S)


def test_a_failing_service_says_why_and_raises(
    router_endpoint: str, connect: Callable[[], zenoh.Session]
) -> None:
    observer = connect()
    health = QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)
    service = running_service(Relay, _settings(router_endpoint, fail_after=1)).start()
    with Publisher(observer, keys.imu_orientation(VEHICLE, "tractor"), ImuOrientation) as source:
        assert source.wait_for_subscribers(WAIT_S)
        source.put(ImuOrientation(stamp_ns=T0_NS, frame_id="tractor"))
        assert service.join(WAIT_S)
    with pytest.raises(RuntimeError, match="relay gave up"):
        service.stop()
    last = _health_until(health, lambda h: h.status == ServiceHealth.STATUS_STOPPING)
    assert last.message == "stopped by an error: relay gave up"


def test_a_router_that_starts_later_is_waited_for(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="hitchview.service.runtime")
    endpoint = loopback_endpoint()
    service = RunningService(Relay, _settings(endpoint))  # connect_timeout_s None: keep trying
    ready = threading.Thread(target=service.start, kwargs={"timeout_s": 3 * WAIT_S}, daemon=True)
    ready.start()
    # The router comes up only after the service has tried and failed to reach it.
    assert wait_until(lambda: "not reachable yet" in caplog.text, WAIT_S)
    with open_router(router_config(endpoint)), open_session(client_config(endpoint)) as observer:
        ready.join(3 * WAIT_S)
        assert not ready.is_alive() and service.running
        assert wait_until(lambda: _alive(observer), WAIT_S)
        service.stop(STOP_BOUND_S)


def test_stop_while_waiting_for_the_router() -> None:
    service = RunningService(Relay, _settings(loopback_endpoint()))
    starter = threading.Thread(target=service.start, daemon=True)
    starter.start()
    assert wait_until(lambda: service.running, WAIT_S)
    stopped_at = time.monotonic()
    service.stop(STOP_BOUND_S)
    assert time.monotonic() - stopped_at < STOP_BOUND_S


def test_no_router_within_the_timeout_is_one_line() -> None:
    endpoint = loopback_endpoint()  # nothing listens there
    with pytest.raises(RouterUnreachableError, match=f"router {endpoint}: cannot reach") as info:
        running_service(Relay, _settings(endpoint, connect_timeout_s=0)).start()
    assert "\n" not in str(info.value)


def test_service_name_setting_names_health_and_token(
    router_endpoint: str, connect: Callable[[], zenoh.Session]
) -> None:
    observer = connect()
    with running_service(Relay, _settings(router_endpoint, service_name="relay2")) as service:
        assert service.ctx.service == "relay2"
        assert wait_until(lambda: _alive(observer, "relay2"), WAIT_S)
        assert not _alive(observer, SERVICE)


def test_a_service_resumes_when_its_router_comes_back() -> None:
    endpoint = loopback_endpoint()
    tractor, trailer = keys.imu_orientation(VEHICLE, "tractor"), keys.imu_orientation(VEHICLE, "trailer")

    def relayed_once(stamp_ns: int) -> bool:
        """Whether a message put on the tractor key comes back on the trailer key (routes may lag)."""
        with (
            open_session(client_config(endpoint)) as observer,
            QueueSubscriber(observer, trailer, ImuOrientation) as out,
            Publisher(observer, tractor, ImuOrientation) as source,
        ):
            assert source.wait_for_subscribers(WAIT_S)
            deadline = time.monotonic() + WAIT_S
            while time.monotonic() < deadline:
                source.put(ImuOrientation(stamp_ns=stamp_ns, frame_id="tractor"))
                received = out.get(timeout_s=10 * POLL_S)
                if received is not None and received.msg.stamp_ns == stamp_ns:
                    return True
            return False

    service = running_service(Relay, _settings(endpoint))
    try:
        with open_router(router_config(endpoint)):
            service.start()
            assert relayed_once(T0_NS)
        # The router went away and comes back on the same endpoint: the service never restarted.
        with open_router(router_config(endpoint)):
            assert relayed_once(T0_NS + 1)
            assert service.running
    finally:
        service.stop(STOP_BOUND_S)


def test_a_service_authenticates_with_its_bus_credentials(tmp_path: Path) -> None:
    # A router with access control on: the relay may put trailer orientations, the feeder tractor ones.
    entries = [
        ServiceEntry(
            name=name, main=f"services/{name}/main.py", settings=f"services/{name}/s.yaml", publishes=(put,)
        )
        for name, put in ((SERVICE, "imu/trailer/orientation"), ("feeder", "imu/tractor/orientation"))
    ]
    path = write_credentials_file(tmp_path / "credentials.yaml", [SERVICE, "feeder"], ["viewer"])
    wrong = write_credentials_file(tmp_path / "wrong.yaml", [SERVICE])  # another password
    users = load_credentials_file(path)
    with (
        local_router(AccessControl(users, entries)) as endpoint,
        open_session(client_config(endpoint, credentials=users.credentials_for("viewer"))) as observer,
        open_session(client_config(endpoint, credentials=users.credentials_for("feeder"))) as feeder,
        QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100) as health,
        QueueSubscriber(observer, keys.imu_orientation(VEHICLE, "trailer"), ImuOrientation) as out,
        running_service(Relay, _settings(endpoint, bus_credentials=str(path))),
        Publisher(feeder, keys.imu_orientation(VEHICLE, "tractor"), ImuOrientation) as source,
    ):
        # Its token, its health and its output pass the router's list.
        assert wait_until(lambda: _alive(observer), WAIT_S)
        assert _health_until(health, lambda h: True).frame_id
        assert source.wait_for_subscribers(WAIT_S)
        source.put(ImuOrientation(stamp_ns=T0_NS, frame_id="tractor"))
        received = out.get(timeout_s=WAIT_S)
        assert received is not None and received.msg.frame_id == "trailer"
        # With a wrong password the same service is refused, and says so on one line.
        refused = _settings(endpoint, connect_timeout_s=0, bus_credentials=str(wrong))
        with pytest.raises(RouterUnreachableError, match=f"refused user {SERVICE}"):
            running_service(Relay, refused).start()
