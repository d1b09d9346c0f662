"""The sim service in-process over a router on 127.0.0.1: camera JPEGs of the configured size stamped
on the drive's timeline, calibrations, CAN batches that decode to both IMUs' samples at 20 Hz, truth
on truth/tf and truth/bev/image; a finite drive ends by itself; bad settings are one line."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from hitchview.adapters.can import messages_from_batch
from hitchview.adapters.images import image_from_compressed
from hitchview.can.j1939 import ImuDecoder, imu_mounts
from hitchview.config.vehicle import load_vehicle
from hitchview.errors import ConfigError
from hitchview.msgs import (
    CameraCalibration,
    CanFrameBatch,
    CompressedImage,
    FrameTransforms,
    ns_from_timestamp,
)
from hitchview.nodes.sim.service import SimService, SimSettings, natural_lap_s
from hitchview.service import ServiceContext, load_settings, running_service
from hitchview.testing import SIM_VEHICLE
from hitchview.transport import QueueSubscriber, keys
from hitchview.transport.testing import wait_until

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
EXAMPLE = Path(__file__).resolve().parents[4] / "services" / "sim" / "settings.example.yaml"
SIZE = (96, 80)  # small: a frame renders in a few ms
SLOW_SIZE = (640, 480)  # six of these take far longer than a 10 ms frame
FPS = 5.0
DURATION_S = 2.0
IMU_RATE_HZ = 20.0
END_WAIT_S = 20.0  # the drive plus building the world, on a loaded machine
DELIVERY_WAIT_S = 5.0  # for the last messages still on their way when the service has ended
MS = 1_000_000
NS_PER_S = 1_000_000_000


def _collect(subs: Mapping[str, QueueSubscriber[Any]], expected: Mapping[str, int]) -> dict[str, list[Any]]:
    """The messages of each subscriber, taken until those named in `expected` hold at least that many
    (or DELIVERY_WAIT_S passes): a service that has ended has closed its session, but the last
    frame's images, CAN batch and truth may still be between the router and here."""
    got: dict[str, list[Any]] = {name: [] for name in subs}

    def complete() -> bool:
        for name, sub in subs.items():
            got[name].extend(received.msg for received in sub.drain())
        return all(len(got[name]) >= n for name, n in expected.items())

    wait_until(complete, DELIVERY_WAIT_S)
    return got


@pytest.fixture
def blocking_outputs(monkeypatch: pytest.MonkeyPatch) -> None:
    """Services' publishers block rather than drop under congestion, for tests that count every
    output. The sim publishes live data with zenoh's default DROP (a sensor's policy), and with the
    router, the sim and the test sharing one process, a loaded host loses some (at a load of 13 on
    2 cores, 2 of 6 runs lost CAN batches, truth and images even after waiting for them)."""
    declare = ServiceContext.publisher

    def blocking(ctx: ServiceContext, key: str, schema: Any, **options: Any) -> Any:
        options.setdefault("congestion_control", zenoh.CongestionControl.BLOCK)
        return declare(ctx, key, schema, **options)

    monkeypatch.setattr(ServiceContext, "publisher", blocking)


@pytest.mark.usefixtures("blocking_outputs")
def test_a_finite_drive_publishes_what_the_sensors_would(
    router_endpoint: str, connect: Callable[[], zenoh.Session]
) -> None:
    session = connect()
    subs: dict[str, QueueSubscriber[Any]] = {
        "image": QueueSubscriber(session, keys.camera_image(VEHICLE, "*"), CompressedImage, depth=1000),
        "calibration": QueueSubscriber(
            session, keys.camera_calibration(VEHICLE, "*"), CameraCalibration, depth=1000
        ),
        "can": QueueSubscriber(session, keys.can_frames(VEHICLE, "can0"), CanFrameBatch, depth=1000),
        "truth": QueueSubscriber(session, keys.truth_tf(VEHICLE), FrameTransforms, depth=1000),
        "truth_bev": QueueSubscriber(session, keys.truth_bev_image(VEHICLE), CompressedImage, depth=1000),
    }
    settings = SimSettings(
        vehicle=str(SIM_VEHICLE),
        router=router_endpoint,
        world="parking",
        fps=FPS,
        duration_s=DURATION_S,
        size=SIZE,
        render_threads=1,
    )
    with running_service(SimService, settings) as svc:
        assert svc.join(END_WAIT_S), "a finite drive ends by itself"
        counters = svc.ctx.health.counters()
    cameras = [cam.id for cam in load_vehicle(VEHICLE).cameras]
    frames = int(DURATION_S * FPS) + 1
    expected = {
        "image": counters["frames_rendered"] * len(cameras),
        "calibration": len(cameras) * int(DURATION_S),
        "can": counters["can_batches"],
        "truth": frames,
        "truth_bev": counters["truth_bev_images"],
    }
    got = _collect(subs, expected)
    for sub in subs.values():
        sub.close()

    rendered = counters["frames_rendered"]
    # A frame not rendered in its period is skipped and counted (a loaded host skips many: 8 of 11
    # under six busy loops); how many it keeps up with is for a benchmark, not this test.
    assert rendered + counters["frames_skipped"] == frames
    assert rendered >= 1
    images = got["image"]
    assert len(images) == rendered * len(cameras)
    stamps = sorted({ns_from_timestamp(msg.timestamp) for msg in images})
    # The truth comes for every frame, from the drive's start (the first frame may be skipped).
    truth = got["truth"]
    assert len(truth) == frames
    start_ns = ns_from_timestamp(truth[0].transforms[0].timestamp)
    assert len(stamps) == rendered and stamps[0] >= start_ns
    # Every stamp lies on the frame grid of the drive's start.
    for stamp_ns in stamps:
        k = (stamp_ns - start_ns) * FPS / NS_PER_S
        assert abs(k - round(k)) < 1e-6
    stamp_ns, image = image_from_compressed(images[0])
    assert image.shape == (SIZE[1], SIZE[0], 3)
    assert {msg.frame_id for msg in images} == {f"{cam}_optical" for cam in cameras}
    assert {msg.width for msg in got["calibration"]} == {SIZE[0]}
    assert len(got["calibration"]) >= len(cameras) * int(DURATION_S)

    decoder = ImuDecoder(imu_mounts(load_vehicle(VEHICLE)))
    samples = [
        sample
        for batch in got["can"]
        for frame in messages_from_batch(batch)
        if (sample := decoder.feed(frame)) is not None
    ]
    per_imu = {sa: [s.stamp_ns for s in samples if s.source_address == sa] for sa in (0x80, 0x81)}
    for stamps_ns in per_imu.values():
        assert len(stamps_ns) == pytest.approx(DURATION_S * IMU_RATE_HZ, abs=2)
        assert np.allclose(np.diff(stamps_ns), NS_PER_S / IMU_RATE_HZ, atol=MS)
    assert counters["imu_samples"] == len(samples)
    for batch in got["can"]:  # each batch holds one window's frames
        assert batch.frame_id == "can0"
        assert ns_from_batch_span(batch) < 10 * MS

    assert [(t.parent_frame_id, t.child_frame_id) for t in truth[0].transforms] == [
        ("world", "bev"),
        ("bev", "tractor"),
        ("tractor", "trailer"),
    ]
    truth_stamps = [ns_from_timestamp(t.transforms[0].timestamp) for t in truth]
    assert np.allclose(np.diff(truth_stamps), NS_PER_S / FPS, atol=MS)
    assert set(stamps) <= set(truth_stamps)  # each rendered frame has its truth
    assert 1 <= len(got["truth_bev"]) <= int(DURATION_S) + 1  # 1 Hz, not every frame
    assert got["truth_bev"][0].format == "png"


def ns_from_batch_span(batch: CanFrameBatch) -> int:
    stamps = [frame.stamp_ns for frame in batch.frames]
    return max(stamps) - min(stamps)


@pytest.mark.usefixtures("blocking_outputs")
def test_without_cameras_it_publishes_only_the_can_frames_and_the_truth(
    router_endpoint: str, connect: Callable[[], zenoh.Session]
) -> None:
    # Camera agents publish the cameras then: nothing of theirs may come from the sim.
    session = connect()
    camera_keys = (
        (keys.camera_image(VEHICLE, "*"), CompressedImage),
        (keys.camera_calibration(VEHICLE, "*"), CameraCalibration),
        (keys.tf(VEHICLE), FrameTransforms),
    )
    subs: dict[str, QueueSubscriber[Any]] = {
        key: QueueSubscriber(session, key, schema, depth=1000) for key, schema in camera_keys
    }
    subs["can"] = QueueSubscriber(session, keys.can_frames(VEHICLE, "can0"), CanFrameBatch, depth=1000)
    subs["truth"] = QueueSubscriber(session, keys.truth_tf(VEHICLE), FrameTransforms, depth=1000)
    settings = SimSettings(
        vehicle=str(SIM_VEHICLE), router=router_endpoint, fps=FPS, duration_s=DURATION_S, cameras=False
    )
    with running_service(SimService, settings) as svc:
        assert svc.join(END_WAIT_S), "a finite drive ends by itself"
        counters = svc.ctx.health.counters()
    frames = int(DURATION_S * FPS) + 1
    # Once the CAN batches and the truth are all here, a camera message would have come too.
    got = _collect(subs, {"can": counters["can_batches"], "truth": frames})
    for sub in subs.values():
        sub.close()
    assert [len(got[key]) for key, _ in camera_keys] == [0, 0, 0]
    assert counters["frames_rendered"] == 0
    assert counters["imu_samples"] == pytest.approx(2 * DURATION_S * IMU_RATE_HZ, abs=4)
    assert sum(len(batch.frames) for batch in got["can"]) == counters["can_frames"] > 0
    assert len(got["truth"]) == frames


def test_a_drive_rendered_slower_than_its_frame_rate_counts_only_its_own_frames_skipped(
    router_endpoint: str,
) -> None:
    # Frames far larger than the period allows: the sim is behind at every frame, the last one too.
    fps, duration_s = 100.0, 0.3
    settings = SimSettings(
        vehicle=str(SIM_VEHICLE),
        router=router_endpoint,
        fps=fps,
        duration_s=duration_s,
        size=SLOW_SIZE,
        render_threads=1,
        truth_bev_hz=0.0,
    )
    with running_service(SimService, settings) as svc:
        assert svc.join(END_WAIT_S), "a finite drive ends by itself"
        counters = svc.ctx.health.counters()
    assert counters["frames_skipped"] > 0
    assert counters["frames_rendered"] + counters["frames_skipped"] == int(duration_s * fps) + 1


def test_until_stopped_it_laps_and_stops_within_2_s(router_endpoint: str) -> None:
    settings = SimSettings(
        vehicle=str(SIM_VEHICLE), router=router_endpoint, fps=FPS, size=SIZE, lap_s=0.5, render_threads=1
    )
    assert settings.drive_s == 0.5
    svc = running_service(SimService, settings).start()
    try:
        assert svc.join(2.0) is False  # still running after more than a lap
        assert svc.ctx.health.counters()["laps"] >= 1
    finally:
        svc.stop(timeout_s=2.0)


def test_settings() -> None:
    example = load_settings(SimSettings, EXAMPLE, {})
    assert (example.world, example.manoeuvre, example.fps, example.duration_s) == (
        "parking",
        "figure8",
        10.0,
        0.0,
    )
    assert example.drive_s == natural_lap_s("figure8")
    assert example.cameras is True
    assert natural_lap_s("still") == 60.0
    for field, value in (("world", "moon"), ("manoeuvre", "moonwalk"), ("size", [0, 10]), ("fps", 0)):
        with pytest.raises(ConfigError, match=field):
            load_settings(
                SimSettings, None, {"HITCHVIEW_VEHICLE": VEHICLE, f"HITCHVIEW_{field.upper()}": str(value)}
            )
