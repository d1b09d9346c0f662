"""bench e2e's pieces: the clip cache key, the drop count from BEV metadata, the restamping player."""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
from pathlib import Path
from typing import IO

import numpy as np
import zenoh

from hitchview.adapters.images import compressed_image, encode_jpeg
from hitchview.benchmarks.e2e import (
    CanRecord,
    Clip,
    E2eBenchOptions,
    SensorPlayer,
    clip_key,
    count_dropped,
    count_unrecorded,
    cpu_ms_per_bev,
    load_clip,
    save_clip,
    shm_segments,
)
from hitchview.config.vehicle import WHEEL_LOADER_NAME, load_vehicle
from hitchview.core.vocabulary import NS_PER_S, now_ns
from hitchview.msgs import CanFrameBatch, CompressedImage, ns_from_timestamp
from hitchview.recording.mcap_writer import McapWriter
from hitchview.stack.monitor import BevRecord
from hitchview.transport import keys
from hitchview.transport.config import client_config, open_session
from hitchview.transport.pubsub import Publisher, Received, Subscriber
from hitchview.transport.testing import local_router

# Generous: the player's first frames and a CAN batch arrive well within this on a loaded host.
ARRIVAL_TIMEOUT_S = 20.0
# The vehicle's IMU source address is irrelevant here: the player sends the clip's frames as they are.
VDS_ID = 0x18FEE880


def test_the_clip_key_follows_the_scenario_parameters() -> None:
    base = E2eBenchOptions()
    assert clip_key(base) == clip_key(E2eBenchOptions(seconds=5.0, json=True))  # not clip parameters
    assert clip_key(base) != clip_key(E2eBenchOptions(fps=10.0))
    assert clip_key(base) != clip_key(E2eBenchOptions(clip_s=2.0))
    assert clip_key(base) != clip_key(E2eBenchOptions(seed=1))


def test_a_saved_clip_loads_back_and_a_partial_one_does_not(tmp_path: Path) -> None:
    clip = Clip(15.0, [{"cam1": b"\xff\xd8a", "cam2": b"\xff\xd8b"}], [CanRecord(5, VDS_ID, b"\x01\x02")])
    save_clip(clip, tmp_path / "key", {"fps": 15.0})
    assert load_clip(tmp_path / "key") == clip
    (tmp_path / "key" / "0000-cam2.jpg").unlink()
    assert load_clip(tmp_path / "key") is None


def test_dropped_frames_are_the_sent_stamps_no_bev_used() -> None:
    sent = {"cam1": [1, 2, 3], "cam2": [1, 2, 3]}
    records = [
        BevRecord(10, 1, {"cam1": 1, "cam2": 1}),
        BevRecord(20, 3, {"cam1": 3}),  # cam2's frame 3 was stale
    ]
    # cam1: 2 dropped; cam2: 2 and 3 dropped.
    assert count_dropped(sent, records) == 3
    assert count_dropped(sent, []) == 6


def test_the_renderer_s_cpu_per_bev_leaves_out_a_restarted_renderer() -> None:
    ticks0, ticks1 = {"bev-renderer": 100, "recorder": 5}, {"bev-renderer": 400, "recorder": 50}
    pids = {"bev-renderer": 7, "recorder": 8}
    # 300 ticks at 100 Hz: 3 s of CPU over 30 BEVs.
    assert cpu_ms_per_bev(ticks0, ticks1, pids, pids, 100, 30) == 100.0
    assert cpu_ms_per_bev(ticks0, ticks1, pids, {**pids, "bev-renderer": 9}, 100, 30) is None
    assert cpu_ms_per_bev(ticks0, ticks1, pids, pids, 100, 0) is None


def test_unrecorded_frames_are_the_sent_stamps_the_recording_lacks(tmp_path: Path) -> None:
    vehicle = "wheel-loader"
    recording = tmp_path / "e2e.mcap"
    jpeg = encode_jpeg(np.zeros((8, 8, 3), np.uint8), 90)
    with recording.open("wb") as stream, McapWriter(stream, library="test") as writer:
        for cam, stamp_ns in (("cam1", 1), ("cam1", 3), ("cam2", 1), ("cam2", 2), ("cam2", 3)):
            msg = compressed_image(jpeg, "jpeg", stamp_ns, f"{cam}_optical")
            writer.write(keys.camera_image(vehicle, cam), msg, log_time_ns=stamp_ns)
        # Another key with a stamp of a missing frame does not count as that frame.
        writer.write(keys.bev_image(vehicle), compressed_image(jpeg, "jpeg", 2, "bev"), log_time_ns=2)
    sent = {"cam1": [1, 2, 3], "cam2": [1, 2, 3], "cam3": [1]}
    # cam1's frame 2 and cam3's frame 1 (cam3 has no channel at all).
    assert count_unrecorded(sent, recording, vehicle) == 2
    assert count_unrecorded({"cam2": [1, 2, 3]}, recording, vehicle) == 0


def test_the_player_publishes_restamped_frames_and_can_batches(router_endpoint: str) -> None:
    vehicle = load_vehicle(WHEEL_LOADER_NAME)
    small = encode_jpeg(np.zeros((8, 8, 3), np.uint8), 90)
    clip = Clip(
        15.0,
        [{camera.id: small for camera in vehicle.cameras}] * 2,
        [CanRecord(0, VDS_ID, bytes(8)), CanRecord(NS_PER_S // 20, VDS_ID, bytes(8))],
    )
    images: list[int] = []
    batches: list[int] = []
    got = threading.Event()

    def on_image(received: Received[CompressedImage]) -> None:
        images.append(ns_from_timestamp(received.msg.timestamp))
        if images and batches:
            got.set()

    def on_can(received: Received[CanFrameBatch]) -> None:
        batches.append(received.msg.stamp_ns)
        if images and batches:
            got.set()

    camera = vehicle.cameras[0].id
    with (
        open_session(client_config(router_endpoint)) as listener,
        open_session(client_config(router_endpoint)) as session,
    ):
        subscribers = [
            Subscriber(listener, keys.camera_image(vehicle.name, camera), CompressedImage, on_image),
            Subscriber(listener, keys.can_frames(vehicle.name, "can0"), CanFrameBatch, on_can),
        ]
        started_ns = now_ns()
        player = SensorPlayer(session, vehicle, clip)
        player.start()
        try:
            assert got.wait(ARRIVAL_TIMEOUT_S)
        finally:
            player.stop()
            for subscriber in subscribers:
                subscriber.close()
    # Restamped to the wall clock: the clip's own stamps are offsets, the sent ones are now.
    assert images[0] >= started_ns and batches[0] >= started_ns
    assert player.counters.frames_sent >= 1 and player.counters.calibrations >= 1
    assert player.sent_stamps_ns()[camera][0] == images[0]


# A subscriber in another process: prints one line per sample received, exits when stdin closes.
_SUBSCRIBER = """
import sys
from hitchview.transport.config import client_config, open_session
session = open_session(client_config(sys.argv[1]))
sub = session.declare_subscriber("bench/shm", lambda sample: print(len(sample.payload), flush=True))
print("ready", flush=True)
sys.stdin.read()
sub.undeclare()
session.close()
"""
# Above zenoh's shared-memory threshold (a few kB): an image's size.
SHM_PAYLOAD_BYTES = 1_000_000
BLOCK = zenoh.CongestionControl.BLOCK


def _lines(stream: IO[str]) -> queue.Queue[str]:
    """The lines of `stream` as they come ("" at its end), read on a thread: a wait on them is bounded."""
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        for line in stream:
            lines.put(line.strip())
        lines.put("")

    threading.Thread(target=read, daemon=True).start()
    return lines


def test_a_subscriber_in_another_process_maps_the_publisher_s_shared_memory_segment() -> None:
    assert shm_segments(os.getpid() + 10**7) == set()  # no such process: nothing, no error
    with local_router() as endpoint:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
        child = subprocess.Popen(
            [sys.executable, "-c", _SUBSCRIBER, endpoint],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        assert child.stdin is not None and child.stdout is not None
        lines = _lines(child.stdout)
        try:
            assert lines.get(timeout=ARRIVAL_TIMEOUT_S) == "ready"
            session = open_session(client_config(endpoint))
            try:
                # Blocking, not dropping, under congestion; its wait includes the route's settling
                # after the match (a sample put at the match itself was sometimes lost).
                publisher = Publisher(
                    session, "bench/shm", CompressedImage, check_key=False, congestion_control=BLOCK
                )
                assert publisher.wait_for_subscribers(ARRIVAL_TIMEOUT_S)
                publisher.put_encoded(bytes(SHM_PAYLOAD_BYTES))  # raw bytes: the child counts them
                assert lines.get(timeout=ARRIVAL_TIMEOUT_S) == str(SHM_PAYLOAD_BYTES)
                shared = shm_segments(os.getpid()) & shm_segments(child.pid)
                assert shared and all(name.endswith(".zenoh") for name in shared)
            finally:
                session.close()
        finally:
            child.stdin.close()
            try:
                child.wait(timeout=ARRIVAL_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                child.kill()
                raise
