"""The visual-estimator started from services/visual-estimator/ as a process, against a router on 127.0.0.1.

Its liveliness token and health appear, it estimates from the simulator's side-camera JPEGs, a
malformed image is dropped and counted in its health, and SIGTERM stops it within 2 s with exit
status 0.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from hitchview.adapters.images import compressed_image, encode_jpeg
from hitchview.config.vehicle import load_vehicle
from hitchview.core.vocabulary import NS_PER_S
from hitchview.geometry.rotations import rpy_deg_from_matrix
from hitchview.msgs import ArticulationEstimate, CompressedImage, ServiceHealth
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.testing import SERVICE_STOP_BOUND_S, SIM_VEHICLE, stop_service_process
from hitchview.transport import QueueSubscriber, client_config, keys, open_session
from hitchview.transport.testing import local_router, loopback_endpoint, lossless_publisher, wait_until

REPO = Path(__file__).resolve().parents[2]
MAIN = REPO / "services" / "visual-estimator" / "main.py"
VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
SERVICE = "visual-estimator"
# A frame of the articulate manoeuvre at about 30 deg (5 fps, frame 10).
SCENARIO_FPS = 5.0
FRAME = 10
JPEG_QUALITY = 90
YAW_TOLERANCE_DEG = 1.0
# A process start imports numpy, OpenCV and zenoh: generous on a loaded 2-core machine.
START_WAIT_S = 30.0
WAIT_S = 10.0  # bound on each wait for delivery (health comes every second)
EXIT_WAIT_S = 10.0  # how long to wait for the process before killing it (a failed test, not a hang)
POLL_S = 0.05
ERROR_EXIT_STATUS = 2


def _environment() -> dict[str, str]:
    """This tree's library first on the path; no HITCHVIEW_* of the caller leaking into the settings."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("HITCHVIEW_")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO / "shared"), env.get("PYTHONPATH")) if p)
    return env


def _settings_file(tmp_path: Path, router: str, extra: str = "") -> Path:
    path = tmp_path / "visual-estimator.yaml"
    path.write_text(f"vehicle: {SIM_VEHICLE}\nrouter: {router}\nrate_hz: 10\n{extra}")
    return path


def _start(settings: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(MAIN), "--settings", str(settings)],
        env=_environment(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.fixture(scope="module")
def shot() -> tuple[int, float, dict[str, bytes]]:
    """(capture stamp, true articulation yaw, the paired cameras' JPEGs) of one simulated frame."""
    vehicle = load_vehicle(VEHICLE)
    config = ScenarioConfig(world="parking", vehicle=vehicle, manoeuvre="articulate", fps=SCENARIO_FPS)
    scenario = Scenario(config)
    try:
        stamp_ns = scenario.stamp_ns(FRAME)
        pose = scenario.pose_at_ns(stamp_ns)
        images = scenario.raycaster.render(pose)
    finally:
        scenario.close()
    cams = {cam for pair in vehicle.visual_pairs for cam in (pair.tractor_camera, pair.trailer_camera)}
    jpegs = {cam: encode_jpeg(images[cam], JPEG_QUALITY) for cam in sorted(cams)}
    return stamp_ns, rpy_deg_from_matrix(pose.R_tractor_from_trailer)[2], jpegs


@pytest.fixture
def router() -> Iterator[str]:
    with local_router() as endpoint:
        yield endpoint


@pytest.fixture
def observer(router: str) -> Iterator[zenoh.Session]:
    with open_session(client_config(router)) as session:
        yield session


@pytest.fixture
def estimator(router: str, tmp_path: Path) -> Iterator[subprocess.Popen[str]]:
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
        assert process.poll() is None, f"the estimator exited: {process.communicate()[1][-2000:]}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(POLL_S)


def _health(sub: QueueSubscriber[ServiceHealth], done: Callable[[ServiceHealth], bool]) -> ServiceHealth:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        received = sub.get(timeout_s=POLL_S)
        if received is not None and done(received.msg):
            return received.msg
    raise AssertionError("no such health report")


def test_the_estimator_process(
    estimator: subprocess.Popen[str], observer: zenoh.Session, shot: tuple[int, float, dict[str, bytes]]
) -> None:
    stamp_ns, truth_yaw_deg, jpegs = shot
    health = QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)
    out = QueueSubscriber(observer, keys.articulation_visual(VEHICLE), ArticulationEstimate, depth=100)
    _wait(lambda: _alive(observer), estimator, START_WAIT_S)
    first = _health(health, lambda h: True)
    assert first.frame_id == SERVICE and first.pid == estimator.pid

    cameras = {
        cam: lossless_publisher(observer, keys.camera_image(VEHICLE, cam), CompressedImage) for cam in jpegs
    }
    try:
        for publisher in cameras.values():
            assert publisher.wait_for_subscribers(WAIT_S)
        # A truncated JPEG: dropped and counted, the estimator goes on.
        truncated = jpegs["cam2"][: len(jpegs["cam2"]) // 2]
        cameras["cam2"].put(compressed_image(truncated, "jpeg", stamp_ns, "cam2"))
        # The two counts go up one after the other: a report may fall between them.
        counted = ("dropped_malformed", "images_malformed")
        report = _health(health, lambda h: all(h.counters[name] >= 1 for name in counted))
        assert report.counters["dropped_malformed"] == 1 and report.counters["images_malformed"] == 1
        for cam, data in jpegs.items():
            cameras[cam].put(compressed_image(data, "jpeg", stamp_ns, cam))
        received = out.get(timeout_s=WAIT_S)
        assert received is not None and received.msg.stamp_ns == stamp_ns
        assert abs(received.msg.rotation.yaw_deg - truth_yaw_deg) < YAW_TOLERANCE_DEG
    finally:
        for publisher in cameras.values():
            publisher.close()

    signalled_ns = stop_service_process(estimator, EXIT_WAIT_S)
    last = _health(health, lambda h: h.status == ServiceHealth.STATUS_STOPPING)
    assert last.stamp_ns - signalled_ns < SERVICE_STOP_BOUND_S * NS_PER_S
    assert last.counters["dropped_malformed"] == 1 and last.counters["estimates_published"] == 1
    assert wait_until(lambda: not _alive(observer), WAIT_S)  # the router drops the token on its own time


def test_a_bad_setting_is_one_line_and_status_2(tmp_path: Path) -> None:
    settings = _settings_file(tmp_path, loopback_endpoint(), "max_skew_ms: -1\n")
    process = _start(settings)
    _, stderr = process.communicate(timeout=START_WAIT_S)
    assert process.returncode == ERROR_EXIT_STATUS
    lines = stderr.strip().splitlines()
    assert lines == [
        f"visual-estimator: error: {settings}: max_skew_ms: Input should be greater than or equal to 0"
    ]
