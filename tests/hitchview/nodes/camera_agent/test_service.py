"""The camera-agent in-process over a router on 127.0.0.1, reading MJPEG over HTTP from a server the
test runs on 127.0.0.1, an image folder and a video file.

Each test frame carries its number in its pixels (16 black / white cells), so the test can tell
which frame it got: a slow consumer gets recent frames, never a backlog; a dropped stream is
reconnected (counted) and frames flow again; wrong-size and undecodable frames are dropped and
counted; the calibration and the mounting come at 1 Hz.
"""

from __future__ import annotations

import http.server
import itertools
import socketserver
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import zenoh
from numpy.typing import NDArray

from hitchview.adapters.images import decode_image
from hitchview.adapters.transforms import transforms_by_frames
from hitchview.config.vehicle import load_vehicle
from hitchview.core.vocabulary import NS_PER_S, now_ns
from hitchview.errors import ConfigError
from hitchview.msgs import (
    CameraCalibration,
    CompressedImage,
    FrameTransforms,
    ServiceHealth,
    ns_from_timestamp,
)
from hitchview.nodes.camera_agent.capture import Backoff, Capture, LatestFrame
from hitchview.nodes.camera_agent.service import CameraAgentService, CameraAgentSettings
from hitchview.nodes.camera_agent.sources import CapturedFrame, SourceLostError
from hitchview.service import Health, LatestSubscriber, load_settings, running_service
from hitchview.testing import SIM_VEHICLE
from hitchview.transport import QueueSubscriber, keys
from hitchview.transport.testing import wait_until

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
CAMERA = "cam1"
SERVICE = f"camera-agent-{CAMERA}"
SIZE = 480  # the sim vehicle's cameras are 480x480
EXAMPLE = Path(__file__).resolve().parents[4] / "services" / "camera-agent" / "settings.example.yaml"
BITS = 16
CELL_PX = SIZE // BITS
STREAM_FPS = 30.0
SLOW_CONSUMER_S = 0.3  # the consumer's pause after each frame: 9 stream frames
# A frame the slow consumer takes is at most this many frames behind the server's newest (a backlog
# of 0.3 s pauses would be far more); generous for a loaded 2-core machine.
MAX_BEHIND_FRAMES = 12
MAX_AGE_S = 0.5
# A 1 s video file: at 10 fps a frame is skipped only if the agent's publishing thread stalls for a
# whole 100 ms, which keeps most of the frames coming on a loaded 2-core machine.
VIDEO_FRAMES = 10
VIDEO_FPS = 10.0
# The calibration and the mounting are sent at run start and then every 1 / rate: at the default
# 1 Hz the file ends before the second send, and the first can precede the subscriptions' match.
VIDEO_STATIC_RATE_HZ = 20.0
WAIT_S = 10.0
UNUSED_ROUTER = "tcp/127.0.0.1:7447"  # services constructed, never connected


# --- frames that carry their number ------------------------------------------------------------------
def numbered_frame(number: int, width: int = SIZE, height: int = SIZE) -> NDArray[np.uint8]:
    """A grey BGR frame with `number` in binary in its top band (white cell = 1)."""
    image = np.full((height, width, 3), 64, np.uint8)
    cell = width // BITS
    for bit in range(BITS):
        if number >> bit & 1:
            image[:cell, bit * cell : (bit + 1) * cell] = 255
        else:
            image[:cell, bit * cell : (bit + 1) * cell] = 0
    return image


def frame_number(image: NDArray[np.uint8]) -> int:
    cell = image.shape[1] // BITS
    centre = cell // 2
    return sum(1 << bit for bit in range(BITS) if image[centre, bit * cell + centre].mean() > 128)


def received_number(msg: CompressedImage) -> int:
    return frame_number(decode_image(msg.data))


# --- an MJPEG-over-HTTP camera on 127.0.0.1 ----------------------------------------------------------
class MjpegCamera:
    """Serves `multipart/x-mixed-replace` JPEG frames, numbered from 0; `drop` closes every stream and
    answers 503 until `restore`."""

    def __init__(self, fps: float = STREAM_FPS, size: tuple[int, int] = (SIZE, SIZE)) -> None:
        self.period_s = 1.0 / fps
        self.size = size
        self.newest = -1
        self._lock = threading.Lock()
        self._generation = 0
        self._down = False
        self.connections = 0
        camera = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                camera.serve(self)

            def log_message(self, *args: Any) -> None:
                pass

        self._server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Handler)
        self._server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self._server.server_address[1]}/{{camera}}.mjpg"
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()

    def serve(self, handler: http.server.BaseHTTPRequestHandler) -> None:
        with self._lock:
            down, generation = self._down, self._generation
            self.connections += not down
        if down:
            handler.send_error(503, "camera down")
            return
        handler.send_response(200)
        handler.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
        handler.end_headers()
        try:
            while generation == self._generation:
                with self._lock:
                    self.newest += 1
                    number = self.newest
                _, jpeg = cv2.imencode(".jpg", numbered_frame(number, *self.size))
                data = jpeg.tobytes()
                head = f"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n"
                handler.wfile.write(head.encode() + data + b"\r\n")
                handler.wfile.flush()
                time.sleep(self.period_s)
        except (BrokenPipeError, ConnectionResetError):
            pass
        handler.close_connection = True

    def drop(self) -> None:
        with self._lock:
            self._down = True
            self._generation += 1

    def restore(self) -> None:
        with self._lock:
            self._down = False

    def close(self) -> None:
        self.drop()
        self._server.shutdown()
        self._server.server_close()


@pytest.fixture
def mjpeg() -> Iterator[MjpegCamera]:
    camera = MjpegCamera()
    yield camera
    camera.close()


def _settings(router: str, source: dict[str, Any], **extra: Any) -> CameraAgentSettings:
    return CameraAgentSettings.model_validate(
        {
            "vehicle": str(SIM_VEHICLE),
            "router": router,
            "camera": CAMERA,
            "source": source,
            "reconnect_min_s": 0.2,
            "reconnect_max_s": 0.5,
            "read_timeout_s": 1.0,
            **extra,
        }
    )


# --- the judging tests --------------------------------------------------------------------------------
def test_a_slow_consumer_gets_the_newest_frames_and_a_dropped_stream_comes_back(
    router_endpoint: str, mjpeg: MjpegCamera, connect: Callable[[], zenoh.Session]
) -> None:
    # Latest wins on the consumer's side too, as the BEV renderer subscribes.
    images = LatestSubscriber(connect(), keys.camera_image(VEHICLE, CAMERA), CompressedImage)
    settings = _settings(router_endpoint, {"kind": "stream", "url": mjpeg.url})
    with images, running_service(CameraAgentService, settings) as svc:
        health = svc.ctx.health
        # Slow: one frame, then a pause of 9 stream frames. Each frame taken is one of the newest.
        numbers, stamps = [], []
        for _ in range(6):
            received = images.wait_newer(WAIT_S)
            assert received is not None, "no frame"
            newest = mjpeg.newest  # read before this test's own decode of the frame
            number = received_number(received.msg)
            assert newest - number <= MAX_BEHIND_FRAMES, (newest, number)
            stamp_ns = ns_from_timestamp(received.msg.timestamp)
            # Captured just now, no backlog: capture to arrival here (the agent and the transport),
            # not counting how late this thread woke to take it.
            assert 0 <= received.received_ns - stamp_ns < MAX_AGE_S * NS_PER_S
            assert received.msg.frame_id == f"{CAMERA}_optical" and received.msg.format == "jpeg"
            numbers.append(number)
            stamps.append(stamp_ns)
            time.sleep(SLOW_CONSUMER_S)
        assert numbers == sorted(numbers) and stamps == sorted(stamps)
        assert min(b - a for a, b in itertools.pairwise(numbers)) >= 3  # frames skipped
        assert images.superseded > 0  # the consumer skipped what it had no time for

        # The camera goes away and comes back: the agent reconnects and frames flow again.
        mjpeg.drop()
        dropped_at = mjpeg.newest
        assert wait_until(lambda: health.counters()["stream_drops"] >= 1, WAIT_S)
        assert wait_until(lambda: health.counters()["open_failures"] >= 1, WAIT_S)  # 503 while down
        report = health.report()
        assert report.status == ServiceHealth.STATUS_DEGRADED and "source lost" in report.message
        mjpeg.restore()
        assert wait_until(lambda: health.counters()["reconnects"] >= 1, WAIT_S)
        assert mjpeg.connections >= 2

        def fresh() -> bool:
            received = images.wait_newer(0.1)
            return received is not None and received_number(received.msg) > dropped_at

        assert wait_until(fresh, WAIT_S), "no frame after the reconnect"
        counters = health.counters()
        assert counters["frames_published"] >= 7 and counters["received"] >= counters["frames_published"]
        assert counters["frames_wrong_size"] == 0 and counters["dropped_malformed"] == 0


@pytest.mark.parametrize("passthrough", [True, False])
def test_an_mjpeg_stream_is_published_as_the_cameras_own_jpeg_or_encoded_here(
    router_endpoint: str, mjpeg: MjpegCamera, connect: Callable[[], zenoh.Session], passthrough: bool
) -> None:
    images = QueueSubscriber(connect(), keys.camera_image(VEHICLE, CAMERA), CompressedImage)
    settings = _settings(
        router_endpoint, {"kind": "stream", "url": mjpeg.url}, jpeg_passthrough=passthrough, jpeg_quality=50
    )
    with images, running_service(CameraAgentService, settings) as svc:
        received = [images.get(WAIT_S) for _ in range(3)]
        # A frame is counted after it is put: wait for the counts of those three.
        health = svc.ctx.health
        assert wait_until(lambda: health.counters()["frames_published"] >= 3, WAIT_S)
        counters = health.counters()
    for msg in received:
        assert msg is not None, "no frame"
        # The server's own bytes for that frame (cv2.imencode is deterministic), or not.
        served = cv2.imencode(".jpg", numbered_frame(received_number(msg.msg)))[1].tobytes()
        assert (msg.msg.data == served) is passthrough
        assert msg.msg.format == "jpeg" and decode_image(msg.msg.data).shape == (SIZE, SIZE, 3)
    assert (counters["frames_passed_through"] == counters["frames_published"] >= 3) is passthrough


def test_wrong_size_stream_frames_are_dropped_and_counted(
    router_endpoint: str, connect: Callable[[], zenoh.Session]
) -> None:
    camera = MjpegCamera(size=(320, 240))
    try:
        settings = _settings(router_endpoint, {"kind": "stream", "url": camera.url})
        with running_service(CameraAgentService, settings) as svc:
            health = svc.ctx.health
            assert wait_until(lambda: health.counters()["frames_wrong_size"] >= 3, WAIT_S)
            report = health.report()
            assert report.counters["frames_published"] == 0
            assert report.counters["dropped_malformed"] >= 3
            assert report.status == ServiceHealth.STATUS_DEGRADED
            assert "320x240" in report.message and "480x480" in report.message
    finally:
        camera.close()


def test_an_image_folder_in_order_with_bad_files_counted(
    router_endpoint: str, tmp_path: Path, connect: Callable[[], zenoh.Session]
) -> None:
    folder = tmp_path / CAMERA
    folder.mkdir()
    cv2.imwrite(str(folder / "a0.png"), numbered_frame(0))
    cv2.imwrite(str(folder / "a1.jpg"), numbered_frame(1))
    (folder / "a2.jpg").write_bytes(b"not a JPEG")  # malformed
    cv2.imwrite(str(folder / "a3.png"), numbered_frame(3, 320, 240))  # the wrong size
    cv2.imwrite(str(folder / "a4.png"), numbered_frame(4))
    (folder / "notes.txt").write_text("not an image: ignored")
    session = connect()
    images = QueueSubscriber(session, keys.camera_image(VEHICLE, CAMERA), CompressedImage, depth=100)
    settings = _settings(
        router_endpoint, {"kind": "folder", "path": str(tmp_path / "{camera}"), "fps": 20.0, "loop": True}
    )
    with running_service(CameraAgentService, settings) as svc:
        got: list[tuple[int, int]] = []
        while len(got) < 7:
            received = images.get(timeout_s=WAIT_S)
            assert received is not None, f"frames so far: {got}"
            got.append((received_number(received.msg), ns_from_timestamp(received.msg.timestamp)))
        # A bad file is counted by the capture (frames_malformed) and the runtime (dropped_malformed)
        # one after the other, a wrong-size one by the runtime and then the service: wait for a
        # snapshot taken between two such drops.
        health = svc.ctx.health

        def counted(c: Mapping[str, int]) -> bool:
            return (
                c["frames_malformed"] >= 1
                and c["frames_wrong_size"] >= 1
                and c["dropped_malformed"] == c["frames_malformed"] + c["frames_wrong_size"]
            )

        assert wait_until(lambda: counted(health.counters()), WAIT_S), health.counters()
        superseded = health.counters()["superseded"]
    numbers = [n for n, _ in got]
    cycle = [0, 1, 4]
    # Name order, looping. The agent keeps only the newest frame for folders too (latest wins, the
    # README), so a stalled publishing thread skips one: each skip the order implies must be counted.
    # How far each frame is along the cycle from the one before (a whole lap back to the same one).
    steps = [(cycle.index(b) - cycle.index(a) - 1) % len(cycle) + 1 for a, b in itertools.pairwise(numbers)]
    assert sum(step - 1 for step in steps) <= superseded, (numbers, superseded)
    stamps = [s for _, s in got]
    assert stamps == sorted(stamps)
    images.close()


def test_a_video_file_without_loop_ends_the_service(
    router_endpoint: str, tmp_path: Path, connect: Callable[[], zenoh.Session]
) -> None:
    path = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), VIDEO_FPS, (SIZE, SIZE))
    assert writer.isOpened()
    for number in range(VIDEO_FRAMES):
        writer.write(numbered_frame(number))
    writer.release()
    session = connect()
    images = QueueSubscriber(session, keys.camera_image(VEHICLE, CAMERA), CompressedImage, depth=100)
    calibration = QueueSubscriber(session, keys.camera_calibration(VEHICLE, CAMERA), CameraCalibration)
    tf = QueueSubscriber(session, keys.tf(VEHICLE), FrameTransforms)
    settings = _settings(
        router_endpoint,
        {"kind": "video", "path": str(path), "loop": False},
        static_rate_hz=VIDEO_STATIC_RATE_HZ,
    )
    svc = running_service(CameraAgentService, settings).start()
    try:
        assert svc.join(WAIT_S), "the service did not end with its file"
    finally:
        svc.stop()
    numbers: list[int] = []

    def last_frame_in() -> bool:
        numbers.extend(received_number(received.msg) for received in images.drain())
        return numbers[-1:] == [VIDEO_FRAMES - 1]

    assert wait_until(last_frame_in, WAIT_S), f"the file's last frame is not out: {numbers}"
    # In order, from the first one delivered (the first may precede the subscription's match) to
    # the last; each one missing a skip the agent counted (latest wins for files too, as above).
    missing = set(range(numbers[0], VIDEO_FRAMES)) - set(numbers)
    assert len(numbers) >= 5 and numbers == sorted(set(numbers))
    assert len(missing) <= svc.ctx.health.counters()["superseded"], (numbers, missing)
    cal = calibration.get(timeout_s=1.0)
    assert cal is not None
    assert (cal.msg.width, cal.msg.height, cal.msg.frame_id) == (SIZE, SIZE, f"{CAMERA}_optical")
    mounting = tf.get(timeout_s=1.0)
    assert mounting is not None
    assert list(transforms_by_frames(mounting.msg)) == [("tractor", f"{CAMERA}_optical")]
    for sub in (images, calibration, tf):
        sub.close()


# --- the pieces ---------------------------------------------------------------------------------------
class FakeReader:
    """A source as fast as the caller reads, numbered frames; fails after `fail_after` frames."""

    live = True

    def __init__(self, fail_after: int | None = None) -> None:
        self.index = 0
        self.fail_after = fail_after

    def read(self, stop: threading.Event) -> CapturedFrame | None:
        if self.fail_after is not None and self.index >= self.fail_after:
            raise SourceLostError("fake: dropped")
        time.sleep(0.002)
        self.index += 1
        return CapturedFrame(now_ns(), np.zeros((2, 2, 3), np.uint8), self.index - 1)

    def close(self) -> None:
        pass


class CountingHealth(Health):
    def __init__(self) -> None:  # no session: only the counting is used
        self.errors: list[str] = []
        self.malformed = 0

    def record_error(self, text: str) -> None:
        self.errors.append(text)

    def count_malformed(self, n: int = 1) -> None:
        self.malformed += n


def test_the_latest_frame_wins_and_a_lost_source_is_reopened_with_backoff() -> None:
    slot = LatestFrame()
    opened: list[float] = []

    def open_reader() -> FakeReader:
        opened.append(time.monotonic())
        if len(opened) in (2, 3):
            raise SourceLostError("fake: cannot open")
        return FakeReader(fail_after=50 if len(opened) == 1 else None)

    capture = Capture(open_reader, slot, Backoff(0.05, 0.2), CountingHealth(), "fake")
    capture.start()
    try:
        taken = []
        while len(taken) < 5:
            frame = slot.wait_newer(WAIT_S)
            assert frame is not None
            taken.append(frame.index)
            time.sleep(0.03)  # slower than the source
        assert wait_until(lambda: capture.counters()["reconnects"] == 1, WAIT_S)
    finally:
        capture.stop()
    counters = capture.counters()
    assert counters["stream_drops"] == 1 and counters["open_failures"] == 2
    assert slot.counters()["superseded"] > 0
    # Waits after the drop: first (0.05 s), then doubled twice (0.1, 0.2).
    waits = [b - a for a, b in itertools.pairwise(opened[1:])]
    assert waits[0] >= 0.09 and waits[1] >= 0.19


def test_settings_example_and_errors(tmp_path: Path) -> None:
    settings = load_settings(CameraAgentSettings, EXAMPLE, {"HITCHVIEW_CAMERA": "cam4"})
    assert settings.camera == "cam4" and settings.service_name == "camera-agent-cam4"
    assert load_settings(CameraAgentSettings, EXAMPLE, {}).service_name == "camera-agent-cam1"
    with pytest.raises(ConfigError, match="reconnect_max_s"):
        load_settings(CameraAgentSettings, EXAMPLE, {"HITCHVIEW_RECONNECT_MAX_S": "0.1"})
    # Checked before anything connects: a camera the vehicle lacks, a folder that is not there.
    vehicle = load_vehicle(SIM_VEHICLE)
    stream = {"kind": "stream", "url": "http://127.0.0.1:9/{camera}.mjpg"}
    with pytest.raises(ConfigError, match="no camera 'cam9'"):
        CameraAgentService(_settings(UNUSED_ROUTER, stream, camera="cam9"), vehicle)
    with pytest.raises(ConfigError, match="no such image folder"):
        CameraAgentService(
            _settings(UNUSED_ROUTER, {"kind": "folder", "path": str(tmp_path / "no")}), vehicle
        )
