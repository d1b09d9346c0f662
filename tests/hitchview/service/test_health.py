"""Health: counters from subscribers, publishers and the service, rates, latency, errors, status."""

from __future__ import annotations

from collections.abc import Callable

import zenoh

import hitchview
from hitchview.msgs import ImuOrientation, ServiceHealth, now_ns
from hitchview.service import ERROR_DEGRADES_S, Health, HealthStatus
from hitchview.transport import Publisher, QueueSubscriber, encoding_for, keys
from hitchview.transport.testing import lossless_publisher, lossless_put, wait_until

VEHICLE = "truck1"
SERVICE = "probe"
T0_NS = 1_700_000_000_000_000_000
WAIT_S = 5.0


def _imu(i: int) -> ImuOrientation:
    return ImuOrientation(stamp_ns=T0_NS + i, frame_id="tractor", source_address=0x80)


def test_counters_flow_in_from_subscribers_publishers_and_the_service(
    connect: Callable[[], zenoh.Session],
) -> None:
    service_session, other = connect(), connect()
    key_in = keys.imu_orientation(VEHICLE, "tractor")
    key_out = keys.imu_orientation(VEHICLE, "trailer")
    with (
        Health(service_session, VEHICLE, SERVICE) as health,
        QueueSubscriber(service_session, key_in, ImuOrientation, depth=2) as sub,
        Publisher(service_session, key_out, ImuOrientation) as out,
        lossless_publisher(other, key_in, ImuOrientation) as source,
    ):
        health.watch(sub)
        health.watch_publisher(out)
        health.add_counters(lambda: {"frames": 7, "received": 10**9})  # the runtime's names win
        assert source.wait_for_subscribers(WAIT_S)
        for i in range(5):
            source.put(_imu(i))
        lossless_put(other, key_in, b"\xff garbage", encoding_for(ImuOrientation))
        # `received` counts a sample before its delivery counts the overflow: wait on both.
        assert wait_until(
            lambda: sub.received == 5 and sub.dropped_overflow == 3 and sub.dropped_malformed == 1, WAIT_S
        )
        out.put(ImuOrientation(stamp_ns=T0_NS, frame_id="trailer"))
        health.count_input(2)
        health.count_output(3)
        health.count_malformed(4)
        health.count_dropped(5)
        counters = health.counters()
    assert counters["received"] == 5 + 2
    assert counters["published"] == 1 + 3
    assert counters["dropped_malformed"] == 1 + 4
    assert counters["dropped_overflow"] == 3  # depth 2, nobody took any of the 5
    assert counters["dropped"] == 5 and counters["dropped_wrong_schema"] == 0
    assert counters["frames"] == 7


def test_rates_and_latency_cover_one_period(connect: Callable[[], zenoh.Session]) -> None:
    with Health(connect(), VEHICLE, SERVICE) as health:
        published_ns = now_ns()
        for latency_ms in (5, 1, 9):
            health.record_latency(published_ns - latency_ms * 1_000_000, published_ns)
        health.count_input(10)
        first = health.report()
        second = health.report()
    assert first.metrics["input_rate_hz"] > 0.0 and first.metrics["output_rate_hz"] == 0.0
    assert first.metrics["latency_p50_ms"] == 5.0 and first.metrics["latency_max_ms"] == 9.0
    # A new period: no inputs and no latencies since the first report.
    assert second.metrics["input_rate_hz"] == 0.0
    assert "latency_p50_ms" not in second.metrics
    assert second.counters["received"] == 10


def test_status_starting_ok_degraded_and_the_service_hook(connect: Callable[[], zenoh.Session]) -> None:
    with Health(connect(), VEHICLE, SERVICE) as health:
        assert health.report().status == ServiceHealth.STATUS_STARTING
        health.count_output()
        assert health.report().status == ServiceHealth.STATUS_OK
        health.record_error("camera cam3: decode failed\nstack trace line")
        report = health.report()
        assert report.status == ServiceHealth.STATUS_DEGRADED
        assert report.message.endswith("camera cam3: decode failed")
        assert report.counters["errors"] == 1 and 0.0 <= report.metrics["last_error_age_s"] < ERROR_DEGRADES_S
        health.set_status_hook(lambda: HealthStatus(ServiceHealth.STATUS_ERROR, "no input"))
        report = health.report()
        assert (report.status, report.message) == (ServiceHealth.STATUS_ERROR, "no input")
        health.set_status_hook(lambda: None)  # back to the default rule
        assert health.report().status == ServiceHealth.STATUS_DEGRADED


def test_published_reports_and_the_last_one_stopping(connect: Callable[[], zenoh.Session]) -> None:
    service_session, observer = connect(), connect()
    with (
        QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth) as sub,
        Health(service_session, VEHICLE, SERVICE, period_s=0.05) as health,
    ):
        health.start()  # the first reports may go out before the route is up: later ones arrive
        first = sub.get(timeout_s=WAIT_S)
        assert first is not None
        assert first.msg.frame_id == SERVICE and first.msg.status == ServiceHealth.STATUS_STARTING
        assert first.msg.pid > 0 and first.msg.version == hitchview.__version__
        assert sub.get(timeout_s=WAIT_S) is not None  # periodic
        health.stop()
        statuses = []
        while (received := sub.get(timeout_s=WAIT_S)) is not None:
            statuses.append(received.msg.status)
            if received.msg.status == ServiceHealth.STATUS_STOPPING:
                break
        assert statuses[-1] == ServiceHealth.STATUS_STOPPING
