"""The supervisor: restarts with backoff, leaves finished processes alone, stops in order."""

from __future__ import annotations

import itertools
import sys
import time
from pathlib import Path

from hitchview.stack.supervisor import ProcessSpec, Supervisor


def _python(tmp_path: Path, name: str, code: str) -> ProcessSpec:
    return ProcessSpec(name, (sys.executable, "-c", code), tmp_path)


def _poll_until(supervisor: Supervisor, condition, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        supervisor.poll()
        time.sleep(0.02)


def test_a_crashing_process_is_restarted_with_doubling_backoff(tmp_path: Path) -> None:
    starts = tmp_path / "starts"
    code = (
        f"import time; open({str(starts)!r}, 'a').write(repr(time.monotonic()) + '\\n'); raise SystemExit(3)"
    )
    supervisor = Supervisor([_python(tmp_path, "crasher", code)], tmp_path / "logs", backoff_min_s=0.2)
    supervisor.start()
    try:
        # Four starts written (a restart is counted when it is scheduled, before its process runs).
        _poll_until(supervisor, lambda: starts.exists() and len(starts.read_text().split()) >= 4)
        assert supervisor.restarts()["crasher"] >= 3
    finally:
        supervisor.stop()
    times = [float(line) for line in starts.read_text().split()]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    # 0.2, 0.4, 0.8 s (plus the interpreter's start each time): each wait at least doubles.
    assert gaps[0] >= 0.2 and gaps[1] >= 0.4 and gaps[2] >= 0.8
    assert supervisor.children["crasher"].exit_codes[:3] == [3, 3, 3]


def test_a_process_that_finishes_is_not_restarted(tmp_path: Path) -> None:
    supervisor = Supervisor([_python(tmp_path, "done", "pass")], tmp_path / "logs", backoff_min_s=0.05)
    supervisor.start()
    try:
        _poll_until(supervisor, lambda: supervisor.children["done"].finished)
        time.sleep(0.2)
        supervisor.poll()
        assert supervisor.restarts()["done"] == 0
    finally:
        supervisor.stop()


def test_stop_terminates_services_before_the_router_and_kills_stragglers(tmp_path: Path) -> None:
    order = tmp_path / "order"
    handler = (
        "import signal, sys, time\n"
        "def stop(*_):\n"
        f"    open({str(order)!r}, 'a').write(sys.argv[1] + '\\n'); sys.exit(0)\n"
        "signal.signal(signal.SIGTERM, stop)\n"
        "while True: time.sleep(0.01)\n"
    )
    stubborn = (
        "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN)\nwhile True: time.sleep(0.01)"
    )
    specs = [
        ProcessSpec("router", (sys.executable, "-c", handler, "router"), tmp_path),
        ProcessSpec("service", (sys.executable, "-c", handler, "service"), tmp_path),
        ProcessSpec("stubborn", (sys.executable, "-c", stubborn), tmp_path),
    ]
    supervisor = Supervisor(specs, tmp_path / "logs")
    supervisor.start()
    time.sleep(1.0)  # let the handlers install
    codes = supervisor.stop(grace_s=1.0)
    assert codes["router"] == 0 and codes["service"] == 0
    assert codes["stubborn"] == -9  # SIGKILL after the grace
    assert order.read_text().split() == ["service", "router"]
    assert (tmp_path / "logs" / "router.log").is_file()
