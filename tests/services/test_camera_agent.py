"""The camera-agent started from services/camera-agent/ as a process, against a router on 127.0.0.1.

Started as its service list entry starts it (HITCHVIEW_CAMERA from the entry), reading an image
folder: its liveliness token and health appear under `camera-agent-<camera>`, images come on the
camera's key, and SIGTERM stops it within 2 s with exit status 0.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import zenoh

from hitchview.core.vocabulary import NS_PER_S
from hitchview.msgs import CompressedImage, ServiceHealth
from hitchview.service import load_service_list
from hitchview.testing import SERVICE_STOP_BOUND_S, SIM_VEHICLE, stop_service_process
from hitchview.transport import QueueSubscriber, client_config, keys, open_session
from hitchview.transport.testing import local_router, loopback_endpoint, wait_until

REPO = Path(__file__).resolve().parents[2]
VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
ENTRY = "camera-agent-cam3"
SIZE = 480  # the sim vehicle's cameras
START_WAIT_S = 30.0  # a process start imports numpy, OpenCV and zenoh: generous on 2 loaded cores
WAIT_S = 5.0
EXIT_WAIT_S = 10.0
POLL_S = 0.05
ERROR_EXIT_STATUS = 2


def _environment(extra: dict[str, str]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HITCHVIEW_")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO / "shared"), env.get("PYTHONPATH")) if p)
    return {**env, **extra}


def _wait(predicate: Callable[[], bool], process: subprocess.Popen[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert process.poll() is None, f"the agent exited: {process.communicate()[1][-2000:]}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(POLL_S)


def _alive(session: zenoh.Session, name: str) -> bool:
    replies = session.liveliness().get(keys.alive(VEHICLE, "*"), timeout=1.0)
    return any(r.ok is not None and str(r.ok.key_expr) == keys.alive(VEHICLE, name) for r in replies)


def test_the_agent_process_as_its_entry_runs_it(tmp_path: Path) -> None:
    (entry,) = [e for e in load_service_list(REPO / "services" / "services.yaml") if e.name == ENTRY]
    camera = entry.environment["HITCHVIEW_CAMERA"]
    folder = tmp_path / camera
    folder.mkdir()
    for n in range(3):
        cv2.imwrite(str(folder / f"{n}.png"), np.full((SIZE, SIZE, 3), 80 * n, np.uint8))
    settings = tmp_path / "camera-agent.yaml"
    settings.write_text(
        f"vehicle: {SIM_VEHICLE}\ncamera: cam1\n"
        f"source: {{kind: folder, path: '{tmp_path}/{{camera}}', fps: 10.0}}\n"
    )
    with local_router() as router, open_session(client_config(router)) as observer:
        health = QueueSubscriber(observer, keys.health(VEHICLE, ENTRY), ServiceHealth, depth=100)
        images = QueueSubscriber(observer, keys.camera_image(VEHICLE, camera), CompressedImage, depth=100)
        # The entry's command and environment, this test's settings file and router.
        argv = [sys.executable, *entry.command()[1:]]
        argv[argv.index("--settings") + 1] = str(settings)
        process = subprocess.Popen(
            argv,
            cwd=REPO,
            env=_environment({**entry.environment, "HITCHVIEW_ROUTER": router}),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            _wait(lambda: _alive(observer, ENTRY), process, START_WAIT_S)
            image = images.get(timeout_s=WAIT_S)
            assert image is not None and image.msg.frame_id == f"{camera}_optical"
            report = health.get(timeout_s=WAIT_S)
            assert report is not None and report.msg.frame_id == ENTRY and report.msg.pid == process.pid

            signalled_ns = stop_service_process(process, EXIT_WAIT_S)
        finally:
            if process.poll() is None:
                process.kill()
                process.communicate(timeout=EXIT_WAIT_S)
        deadline = time.monotonic() + WAIT_S
        last = None
        while time.monotonic() < deadline and (last is None or last.status != ServiceHealth.STATUS_STOPPING):
            received = health.get(timeout_s=POLL_S)
            last = received.msg if received is not None else last
        assert last is not None and last.status == ServiceHealth.STATUS_STOPPING
        assert last.stamp_ns - signalled_ns < SERVICE_STOP_BOUND_S * NS_PER_S
        assert last.counters["frames_published"] >= 1
        # The router drops the token on its own time.
        assert wait_until(lambda: not _alive(observer, ENTRY), WAIT_S)
        health.close()
        images.close()


def test_a_camera_the_vehicle_lacks_is_one_line_and_status_2(tmp_path: Path) -> None:
    settings = tmp_path / "camera-agent.yaml"
    settings.write_text(
        f"vehicle: {SIM_VEHICLE}\nrouter: {loopback_endpoint()}\ncamera: cam9\n"
        "source: {kind: stream, url: 'rtsp://127.0.0.1:9/{camera}'}\n"
    )
    process = subprocess.Popen(
        [sys.executable, str(REPO / "services" / "camera-agent" / "main.py"), "--settings", str(settings)],
        env=_environment({}),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _, stderr = process.communicate(timeout=START_WAIT_S)
    assert process.returncode == ERROR_EXIT_STATUS
    assert stderr.strip().splitlines() == [
        f"camera-agent: error: {SIM_VEHICLE}: camera: no camera 'cam9' "
        "(the vehicle has cam1, cam2, cam3, cam4, cam5, cam6)"
    ]
