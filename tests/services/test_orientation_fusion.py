"""The orientation-fusion started from services/orientation-fusion/ as a process, against a router on
127.0.0.1.

Its liveliness token and health appear, it starts from a visual estimate and fuses IMU orientations
into a FusedOrientation, a malformed payload is dropped and counted in its health, and SIGTERM stops
it within 2 s with exit status 0; a bad setting is one line and status 2.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from hitchview.adapters.visual import articulation_estimate
from hitchview.core.samples import VisualMeasurement
from hitchview.core.vocabulary import NS_PER_S
from hitchview.geometry.rotations import matrix_from_rpy_deg
from hitchview.msgs import ArticulationEstimate, FusedOrientation, ImuOrientation, ServiceHealth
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
MAIN = REPO / "services" / "orientation-fusion" / "main.py"
VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
SERVICE = "orientation-fusion"
SOURCE_ADDRESSES = {"tractor": 0x80, "trailer": 0x81}  # the sim vehicle's IMUs
T0_NS = 1_700_000_000_000_000_000
IMU_PERIOD_NS = 50_000_000  # 20 Hz, both bodies at the same stamps
IMU_SAMPLES = 20
TRACTOR_YAW_DEG = 10.0
ARTICULATION_DEG = 20.0
TOLERANCE_DEG = 0.5
VISUAL_SIGMAS_DEG = (5.0, 5.0, 0.5)
# A process start imports numpy, filterpy and zenoh: generous on a loaded 2-core machine.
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
    path = tmp_path / "orientation-fusion.yaml"
    path.write_text(f"vehicle: {SIM_VEHICLE}\nrouter: {router}\n{extra}")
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
def fusion(router: str, tmp_path: Path) -> Iterator[subprocess.Popen[str]]:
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
        assert process.poll() is None, f"the service exited: {process.communicate()[1][-2000:]}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(POLL_S)


def _first(sub: QueueSubscriber[ServiceHealth] | QueueSubscriber[FusedOrientation], done: Callable) -> object:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        received = sub.get(timeout_s=POLL_S)
        if received is not None and done(received.msg):
            return received.msg
    raise AssertionError("no such message")


def _orientation(body: str, k: int) -> ImuOrientation:
    yaw_deg = TRACTOR_YAW_DEG + (ARTICULATION_DEG if body == "trailer" else 0.0)
    return ImuOrientation(
        stamp_ns=T0_NS + k * IMU_PERIOD_NS,
        frame_id=body,
        source_address=SOURCE_ADDRESSES[body],
        yaw_deg=yaw_deg,
        valid_mask=ImuOrientation.VALID_ROLL | ImuOrientation.VALID_PITCH | ImuOrientation.VALID_YAW,
    )


def test_the_fusion_process(fusion: subprocess.Popen[str], observer: zenoh.Session) -> None:
    health = QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)
    fused = QueueSubscriber(observer, keys.orientation_fused(VEHICLE), FusedOrientation, depth=1000)
    _wait(lambda: _alive(observer), fusion, START_WAIT_S)
    first = _first(health, lambda h: True)
    assert isinstance(first, ServiceHealth) and first.frame_id == SERVICE and first.pid == fusion.pid

    imus = {
        body: lossless_publisher(observer, keys.imu_orientation(VEHICLE, body), ImuOrientation)
        for body in ("tractor", "trailer")
    }
    visual = lossless_publisher(observer, keys.articulation_visual(VEHICLE), ArticulationEstimate)
    for publisher in (*imus.values(), visual):
        assert publisher.wait_for_subscribers(WAIT_S)
    # A malformed payload on an IMU input: dropped and counted, the service goes on.
    # Lossless: the counts below are exact.
    lossless_put(
        observer,
        keys.imu_orientation(VEHICLE, "tractor"),
        b"\xff\x00 not an ImuOrientation",
        encoding_for(ImuOrientation),
    )
    report = _first(health, lambda h: h.counters["dropped_malformed"] >= 1)
    assert isinstance(report, ServiceHealth) and report.counters["dropped_malformed"] == 1

    # Half the samples, a confident estimate of the articulation (the start), the other half.
    covariance = np.diag(np.square(np.radians(VISUAL_SIGMAS_DEG)))
    measurement = VisualMeasurement(
        T0_NS + IMU_SAMPLES // 4 * IMU_PERIOD_NS,
        matrix_from_rpy_deg(0.0, 0.0, ARTICULATION_DEG),
        0.9,
        covariance,
    )
    for k in range(IMU_SAMPLES):
        if k == IMU_SAMPLES // 2:
            visual.put(articulation_estimate(measurement))
        for body, publisher in imus.items():
            publisher.put(_orientation(body, k))
        time.sleep(0.005)
    last_ns = T0_NS + (IMU_SAMPLES - 1) * IMU_PERIOD_NS
    final = _first(fused, lambda m: m.stamp_ns == last_ns and m.status == FusedOrientation.STATUS_OK)
    assert isinstance(final, FusedOrientation)
    assert abs(final.relative.yaw_deg - ARTICULATION_DEG) < TOLERANCE_DEG
    assert final.last_visual_stamp_ns == measurement.stamp_ns
    # The last fused stamp may come from one body while the other's last sample is still on its way:
    # every sample fed before the stop, so that the STOPPING report below counts them all.
    _first(health, lambda h: h.counters["imu_samples"] == 2 * IMU_SAMPLES)

    signalled_ns = stop_service_process(fusion, EXIT_WAIT_S)
    last = _first(health, lambda h: h.status == ServiceHealth.STATUS_STOPPING)
    assert isinstance(last, ServiceHealth)
    assert last.stamp_ns - signalled_ns < SERVICE_STOP_BOUND_S * NS_PER_S
    assert last.counters["dropped_malformed"] == 1 and last.counters["imu_samples"] == 2 * IMU_SAMPLES
    assert last.counters["visual_accepted"] == 1
    assert wait_until(lambda: not _alive(observer), WAIT_S)  # the router drops the token on its own time
    for publisher in (*imus.values(), visual):
        publisher.close()


def test_a_bad_setting_is_one_line_and_status_2(tmp_path: Path) -> None:
    settings = _settings_file(tmp_path, loopback_endpoint(), "rate_hz: 0\n")
    process = _start(settings)
    _, stderr = process.communicate(timeout=START_WAIT_S)
    assert process.returncode == ERROR_EXIT_STATUS
    lines = stderr.strip().splitlines()
    assert lines == [f"orientation-fusion: error: {settings}: rate_hz: Input should be greater than 0"]
