"""The can-gateway started from services/can-gateway/ as a process, against a router on 127.0.0.1.

Its liveliness token and health appear, it decodes a remote bus, a malformed payload on that bus is
dropped and counted in its health, and SIGTERM / SIGINT stop it within 2 s with exit status 0.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from hitchview.adapters.can import batch_from_messages
from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import NS_PER_S
from hitchview.msgs import CanFrameBatch, ImuOrientation, ServiceHealth
from hitchview.sim.imu import frames_for_sample
from hitchview.testing import SERVICE_STOP_BOUND_S, SIM_VEHICLE, stop_service_process
from hitchview.transport import QueueSubscriber, client_config, encoding_for, keys, open_session
from hitchview.transport.testing import (
    local_router,
    loopback_endpoint,
    lossless_publisher,
    lossless_put,
    wait_until,
)

REPO = Path(__file__).resolve().parents[2]
MAIN = REPO / "services" / "can-gateway" / "main.py"
VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
SERVICE = "can-gateway"
BUS = "can0"
TRACTOR_SA = 0x80  # the sim vehicle's tractor IMU
T0_NS = 1_700_000_000_000_000_000
# A process start imports numpy, python-can and zenoh: generous on a loaded 2-core machine.
START_WAIT_S = 30.0
WAIT_S = 5.0  # bound on each wait for delivery (health comes every second)
EXIT_WAIT_S = 10.0  # how long to wait for the process before killing it (a failed test, not a hang)
POLL_S = 0.05
ERROR_EXIT_STATUS = 2


def _environment() -> dict[str, str]:
    """This tree's library first on the path; no HITCHVIEW_* of the caller leaking into the settings."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("HITCHVIEW_")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO / "shared"), env.get("PYTHONPATH")) if p)
    return env


def _settings_file(tmp_path: Path, router: str, extra: str = "") -> Path:
    path = tmp_path / "can-gateway.yaml"
    path.write_text(f"vehicle: {SIM_VEHICLE}\nrouter: {router}\ninput: {{kind: remote, bus: {BUS}}}\n{extra}")
    return path


def _start(settings: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(MAIN), "--settings", str(settings)],
        env=_environment(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.fixture
def router() -> Iterator[str]:
    with local_router() as endpoint:
        yield endpoint


@pytest.fixture
def observer(router: str) -> Iterator[zenoh.Session]:
    with open_session(client_config(router)) as session:
        yield session


@pytest.fixture
def gateway(router: str, tmp_path: Path) -> Iterator[subprocess.Popen[str]]:
    process = _start(_settings_file(tmp_path, router))
    yield process
    if process.poll() is None:
        process.kill()
    process.communicate(timeout=EXIT_WAIT_S)


def _alive(session: zenoh.Session) -> bool:
    replies = session.liveliness().get(keys.alive(VEHICLE, "*"), timeout=1.0)
    return any(r.ok is not None and str(r.ok.key_expr) == keys.alive(VEHICLE, SERVICE) for r in replies)


def _wait(predicate: Callable[[], bool], process: subprocess.Popen[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert process.poll() is None, f"the gateway exited: {process.communicate()[1][-2000:]}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(POLL_S)


def _health(sub: QueueSubscriber[ServiceHealth], done: Callable[[ServiceHealth], bool]) -> ServiceHealth:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        received = sub.get(timeout_s=POLL_S)
        if received is not None and done(received.msg):
            return received.msg
    raise AssertionError("no such health report")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_the_gateway_process(
    gateway: subprocess.Popen[str], observer: zenoh.Session, signum: signal.Signals
) -> None:
    health = QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)
    imu = QueueSubscriber(observer, keys.imu_orientation(VEHICLE, "tractor"), ImuOrientation, depth=100)
    _wait(lambda: _alive(observer), gateway, START_WAIT_S)
    first = _health(health, lambda h: True)
    assert first.frame_id == SERVICE and first.pid == gateway.pid

    frames_key = keys.can_frames(VEHICLE, BUS)
    with lossless_publisher(observer, frames_key, CanFrameBatch) as bus:
        assert bus.wait_for_subscribers(WAIT_S)
        # A malformed payload on the remote-bus input: dropped and counted, the gateway goes on.
        # Lossless: the counts below are exact.
        lossless_put(observer, frames_key, b"\xff\x00 not a CanFrameBatch", encoding_for(CanFrameBatch))
        # The two counts go up one after the other: a report may fall between them.
        counted = ("dropped_malformed", "batches_malformed")
        report = _health(health, lambda h: all(h.counters[name] >= 1 for name in counted))
        assert report.counters["dropped_malformed"] == 1 and report.counters["batches_malformed"] == 1
        # A good batch still decodes into an orientation.
        sample = ImuSample(T0_NS, "tractor", TRACTOR_SA, 1.0, 2.0, 30.0)
        bus.put(batch_from_messages(frames_for_sample(sample), BUS))
        received = imu.get(timeout_s=WAIT_S)
        assert received is not None and received.msg.stamp_ns == T0_NS
        assert abs(received.msg.yaw_deg - 30.0) < 0.01

    signalled_ns = stop_service_process(gateway, EXIT_WAIT_S, signum)
    last = _health(health, lambda h: h.status == ServiceHealth.STATUS_STOPPING)
    assert last.stamp_ns - signalled_ns < SERVICE_STOP_BOUND_S * NS_PER_S
    assert last.counters["dropped_malformed"] == 1 and last.counters["samples_published"] == 1
    assert wait_until(lambda: not _alive(observer), WAIT_S)  # the router drops the token on its own time


def test_a_bad_setting_is_one_line_and_status_2(tmp_path: Path) -> None:
    settings = _settings_file(tmp_path, loopback_endpoint(), "max_seconds: -1\n")
    process = _start(settings)
    _, stderr = process.communicate(timeout=START_WAIT_S)
    assert process.returncode == ERROR_EXIT_STATUS
    lines = stderr.strip().splitlines()
    assert lines == [f"can-gateway: error: {settings}: max_seconds: Input should be greater than 0"]
