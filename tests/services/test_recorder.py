"""The recorder started from services/recorder/ as a process, against a router on 127.0.0.1.

Its liveliness token and health appear, it records what is published, and SIGTERM stops it within
2 s with exit status 0 and a finished MCAP file (summary and index) holding those messages. Killed
with SIGKILL mid-write, it loses at most its open chunk: `hitchview mcap recover` restores the rest.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from hitchview.core.vocabulary import NS_PER_S, now_ns
from hitchview.msgs import ImuOrientation, ServiceHealth
from hitchview.testing import SERVICE_STOP_BOUND_S, SIM_VEHICLE, stop_service_process
from hitchview.transport import QueueSubscriber, client_config, keys, open_session
from hitchview.transport.testing import local_router, lossless_publisher, wait_until

REPO = Path(__file__).resolve().parents[2]
MAIN = REPO / "services" / "recorder" / "main.py"
VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
SERVICE = "recorder"
T0_NS = 1_700_000_000_000_000_000
N_MESSAGES = 10
START_WAIT_S = 30.0  # a process start imports numpy and zenoh: generous on a loaded 2-core machine
WAIT_S = 5.0
EXIT_WAIT_S = 10.0
POLL_S = 0.05


def _environment() -> dict[str, str]:
    """This tree's library first on the path; no HITCHVIEW_* of the caller leaking into the settings."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("HITCHVIEW_")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO / "shared"), env.get("PYTHONPATH")) if p)
    return env


@pytest.fixture
def router() -> Iterator[str]:
    with local_router() as endpoint:
        yield endpoint


@pytest.fixture
def observer(router: str) -> Iterator[zenoh.Session]:
    with open_session(client_config(router)) as session:
        yield session


def _alive(session: zenoh.Session) -> bool:
    replies = session.liveliness().get(keys.alive(VEHICLE, "*"), timeout=1.0)
    return any(r.ok is not None and str(r.ok.key_expr) == keys.alive(VEHICLE, SERVICE) for r in replies)


def _wait(predicate: Callable[[], bool], process: subprocess.Popen[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert process.poll() is None, f"the recorder exited: {process.communicate()[1][-2000:]}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(POLL_S)


def _health(sub: QueueSubscriber[ServiceHealth], done: Callable[[ServiceHealth], bool]) -> ServiceHealth:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        received = sub.get(timeout_s=POLL_S)
        if received is not None and done(received.msg):
            return received.msg
    raise AssertionError("no such health report")


def _start_recorder(
    tmp_path: Path, router: str, more_settings: str = ""
) -> tuple[Path, subprocess.Popen[str]]:
    """The recorder's process (services/recorder/main.py) recording into tmp_path/drive.mcap, with
    `more_settings` (YAML lines) beside the vehicle, router and output; the output's path and the process."""
    out = tmp_path / "drive.mcap"
    settings = tmp_path / "recorder.yaml"
    settings.write_text(f"vehicle: {SIM_VEHICLE}\nrouter: {router}\noutput: {out}\n{more_settings}")
    process = subprocess.Popen(
        [sys.executable, str(MAIN), "--settings", str(settings)],
        env=_environment(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return out, process


def test_the_recorder_process(router: str, observer: zenoh.Session, tmp_path: Path) -> None:
    health = QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)
    key = keys.imu_orientation(VEHICLE, "tractor")
    # The test's key only, not the health: messages_written then counts only what the test sends.
    out, process = _start_recorder(tmp_path, router, f"keys: [{key}]\n")
    try:
        _wait(lambda: _alive(observer), process, START_WAIT_S)
        first = _health(health, lambda h: True)
        assert first.frame_id == SERVICE and first.pid == process.pid
        with lossless_publisher(observer, key, ImuOrientation) as imu:
            assert imu.wait_for_subscribers(WAIT_S)
            for i in range(N_MESSAGES):
                imu.put(ImuOrientation(stamp_ns=T0_NS + i, frame_id="tractor", source_address=0x80))
            _health(health, lambda h: h.counters["messages_written"] >= N_MESSAGES)
        signalled_ns = stop_service_process(process, EXIT_WAIT_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate(timeout=EXIT_WAIT_S)
    last = _health(health, lambda h: h.status == ServiceHealth.STATUS_STOPPING)
    assert last.stamp_ns - signalled_ns < SERVICE_STOP_BOUND_S * NS_PER_S  # the file finished before it
    assert wait_until(lambda: not _alive(observer), WAIT_S)  # the router drops the token on its own time
    with out.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary() is not None
        recorded = [m for _, ch, m in reader.iter_messages() if ch.topic == key]
    assert len(recorded) == N_MESSAGES


# --- SIGKILL mid-write --------------------------------------------------------------------------------
PUBLISH_PERIOD_S = 0.01  # 100 Hz
FLUSH_PERIOD_S = 1.0  # the default: a chunk closes a second after its first message at the latest
# The writer thread and the OS on a loaded 2-core machine: how late a chunk may close beyond its period.
SCHEDULING_SLACK_S = 1.0
RECORD_BEFORE_KILL_S = 3.0
CLI_TIMEOUT_S = 60


def test_sigkill_mid_write_loses_at_most_the_last_chunk(
    router: str, observer: zenoh.Session, tmp_path: Path
) -> None:
    """Publishing goes on while the recorder is killed with SIGKILL; `hitchview mcap recover` then
    restores every message but those of the open chunk (received within its flush period of the kill)."""
    health = QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)
    out, process = _start_recorder(tmp_path, router, f"flush_period_s: {FLUSH_PERIOD_S}\n")
    sent: list[int] = []
    stop_publishing = threading.Event()
    key = keys.imu_orientation(VEHICLE, "tractor")
    try:
        _wait(lambda: _alive(observer), process, START_WAIT_S)
        with lossless_publisher(observer, key, ImuOrientation) as imu:
            assert imu.wait_for_subscribers(WAIT_S)

            def publish() -> None:
                while not stop_publishing.is_set():
                    stamp_ns = now_ns()
                    imu.put(ImuOrientation(stamp_ns=stamp_ns, frame_id="tractor", source_address=0x80))
                    sent.append(stamp_ns)
                    time.sleep(PUBLISH_PERIOD_S)

            publisher = threading.Thread(target=publish, daemon=True)
            publisher.start()
            time.sleep(RECORD_BEFORE_KILL_S)
            _health(health, lambda h: h.counters["messages_durable"] > 0)  # chunks are closing
            killed_ns = now_ns()
            process.kill()  # SIGKILL: no summary, the open chunk never written
            process.wait(timeout=EXIT_WAIT_S)
            time.sleep(PUBLISH_PERIOD_S * 10)  # still publishing after the kill
            stop_publishing.set()
            publisher.join(timeout=EXIT_WAIT_S)
    finally:
        stop_publishing.set()
        if process.poll() is None:
            process.kill()
        process.communicate(timeout=EXIT_WAIT_S)
    assert process.returncode == -signal.SIGKILL

    info = _cli(["mcap", "info", str(out)])
    assert info.returncode == 0 and "TRUNCATED" in info.stdout, info.stderr
    fixed = tmp_path / "fixed.mcap"
    recovered_run = _cli(["mcap", "recover", str(out), "-o", str(fixed)])
    assert recovered_run.returncode == 0, recovered_run.stderr
    with fixed.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary() is not None
        recovered = [
            ImuOrientation.FromString(m.data).stamp_ns
            for _, ch, m in reader.iter_messages(log_time_order=False)
            if ch.topic == key
        ]
    # What was recovered is what was sent, in order, without a gap ...
    assert recovered and recovered == sent[: len(recovered)]
    # ... and only the open chunk's messages (the last second before the kill) are missing.
    missing_before_kill = [s for s in sent[len(recovered) :] if s < killed_ns]
    bound_ns = round((FLUSH_PERIOD_S + SCHEDULING_SLACK_S) * NS_PER_S)
    oldest_s = (killed_ns - missing_before_kill[0]) / NS_PER_S if missing_before_kill else 0.0
    assert all(killed_ns - s < bound_ns for s in missing_before_kill), (
        f"{len(missing_before_kill)} lost, the oldest {oldest_s:.2f} s before the kill"
    )


def _cli(argv: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hitchview.cli", *argv],
        env=_environment(),
        capture_output=True,
        text=True,
        timeout=CLI_TIMEOUT_S,
        check=False,
    )
