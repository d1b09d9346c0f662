"""The visual-estimator in-process over a router on 127.0.0.1: the simulator's side-camera JPEGs in,
an ArticulationEstimate at the frames' capture stamp and within 1 deg of the truth out; malformed
images are dropped and counted, and estimates go on."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from hitchview.adapters.images import compressed_image, encode_compressed_image, encode_jpeg
from hitchview.config.vehicle import load_vehicle
from hitchview.errors import ConfigError
from hitchview.geometry.rotations import rpy_deg_from_matrix
from hitchview.msgs import ArticulationEstimate, CompressedImage, ImuOrientation, ServiceHealth, encode
from hitchview.nodes.visual_estimator.frames import select_stamps
from hitchview.nodes.visual_estimator.service import VisualEstimatorService, VisualEstimatorServiceSettings
from hitchview.service import load_settings, running_service
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.testing import SIM_VEHICLE
from hitchview.transport import Publisher, QueueSubscriber, Received, Subscriber, encoding_for, keys
from hitchview.transport.testing import lossless_publisher, wait_until
from hitchview.visual.estimator import VisualEstimatorSettings

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
SERVICE = "visual-estimator"
EXAMPLE = Path(__file__).resolve().parents[4] / "services" / "visual-estimator" / "settings.example.yaml"
# The articulate manoeuvre at 5 fps: frame 0 is straight, frame 10 about 30 deg.
SCENARIO_FPS = 5.0
SCENARIO_S = 10.0
FRAMES = (0, 10)
JPEG_QUALITY = 90
YAW_TOLERANCE_DEG = 1.0
WAIT_S = 10.0  # bound on each wait (an estimate takes ~30 ms; health comes every second)
MS = 1_000_000


@dataclass(frozen=True)
class SimShot:
    stamp_ns: int
    truth_yaw_deg: float
    jpegs: dict[str, bytes]


@pytest.fixture(scope="module")
def shots() -> list[SimShot]:
    """The paired cameras' JPEGs at FRAMES, rendered once for the module (~0.1 s each)."""
    vehicle = load_vehicle(VEHICLE)
    config = ScenarioConfig(
        world="parking", vehicle=vehicle, manoeuvre="articulate", duration_s=SCENARIO_S, fps=SCENARIO_FPS
    )
    scenario = Scenario(config)
    cams = {cam for pair in vehicle.visual_pairs for cam in (pair.tractor_camera, pair.trailer_camera)}
    out = []
    try:
        for index in FRAMES:
            stamp_ns = scenario.stamp_ns(index)
            pose = scenario.pose_at_ns(stamp_ns)
            images = scenario.raycaster.render(pose)
            yaw_deg = rpy_deg_from_matrix(pose.R_tractor_from_trailer)[2]
            out.append(
                SimShot(stamp_ns, yaw_deg, {cam: encode_jpeg(images[cam], JPEG_QUALITY) for cam in cams})
            )
    finally:
        scenario.close()
    return out


@pytest.fixture
def settings(router_endpoint: str) -> VisualEstimatorServiceSettings:
    return VisualEstimatorServiceSettings(vehicle=str(SIM_VEHICLE), router=router_endpoint, rate_hz=10.0)


@pytest.fixture
def cameras(connect: Callable[[], zenoh.Session]) -> Iterator[dict[str, Publisher[CompressedImage]]]:
    session = connect()
    vehicle = load_vehicle(VEHICLE)
    publishers = {
        cam.id: lossless_publisher(session, keys.camera_image(VEHICLE, cam.id), CompressedImage)
        for cam in vehicle.cameras
    }
    yield publishers
    for publisher in publishers.values():
        publisher.close()


def _publish(cameras: dict[str, Publisher[CompressedImage]], shot: SimShot) -> None:
    for cam, data in shot.jpegs.items():
        cameras[cam].put(compressed_image(data, "jpeg", shot.stamp_ns, cam))


class Estimates:
    """Every ArticulationEstimate received, by stamp."""

    def __init__(self, session: zenoh.Session) -> None:
        self.by_stamp: dict[int, ArticulationEstimate] = {}
        self._sub = Subscriber(session, keys.articulation_visual(VEHICLE), ArticulationEstimate, self._on)

    def _on(self, received: Received[ArticulationEstimate]) -> None:
        self.by_stamp[received.msg.stamp_ns] = received.msg

    def wait(self, stamp_ns: int) -> ArticulationEstimate:
        assert wait_until(lambda: stamp_ns in self.by_stamp, WAIT_S), f"no estimate stamped {stamp_ns}"
        return self.by_stamp[stamp_ns]

    def close(self) -> None:
        self._sub.close()


@pytest.fixture
def estimates(connect: Callable[[], zenoh.Session]) -> Iterator[Estimates]:
    collector = Estimates(connect())
    yield collector
    collector.close()


def _check(msg: ArticulationEstimate, shot: SimShot) -> None:
    assert msg.stamp_ns == shot.stamp_ns  # every frame of the set was captured then
    assert abs(msg.rotation.yaw_deg - shot.truth_yaw_deg) < YAW_TOLERANCE_DEG
    assert (msg.frame_id, msg.child_frame_id) == ("tractor", "trailer")
    assert [p.pair for p in msg.pairs] == ["cam2-cam3", "cam6-cam5"]
    assert any(p.used for p in msg.pairs)
    for pair in msg.pairs:
        assert pair.inlier_count <= pair.match_count
        if pair.used:
            assert abs(pair.yaw_deg - shot.truth_yaw_deg) < YAW_TOLERANCE_DEG
    assert len(msg.covariance) == 9 and 0.0 < msg.confidence <= 1.0


def test_estimates_from_the_simulated_cameras_and_survives_malformed_images(
    settings: VisualEstimatorServiceSettings,
    shots: list[SimShot],
    cameras: dict[str, Publisher[CompressedImage]],
    estimates: Estimates,
    connect: Callable[[], zenoh.Session],
) -> None:
    observer = connect()
    health = QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)
    with running_service(VisualEstimatorService, settings) as svc:
        for publisher in cameras.values():
            if publisher.key.endswith(("cam2/image", "cam3/image", "cam5/image", "cam6/image")):
                assert publisher.wait_for_subscribers(WAIT_S)
        first, second = shots
        _publish(cameras, first)
        _check(estimates.wait(first.stamp_ns), first)

        # Malformed input on a paired camera, each dropped and counted, each taken before the next.
        key = keys.camera_image(VEHICLE, "cam2")
        good = first.jpegs["cam2"]
        no_stamp = encode(compressed_image(good, "jpeg", 0, "cam2"), validate=False)
        wrong_schema = ImuOrientation(stamp_ns=second.stamp_ns, frame_id="tractor")
        malformed: list[tuple[str, Callable[[], None]]] = [
            # The subscriber's checks: not protobuf, no capture stamp, another schema.
            ("dropped_malformed", lambda: observer.put(key, b"\xff\x00 not an image", encoding=_IMAGE)),
            ("dropped_malformed", lambda: observer.put(key, no_stamp, encoding=_IMAGE)),
            ("dropped_wrong_schema", lambda: observer.put(key, encode(wrong_schema), encoding=_IMU)),
            # The service's: a truncated JPEG, random bytes, an image of the wrong size.
            ("images_malformed", lambda: cameras["cam2"].put(_image(good[: len(good) // 2], second))),
            ("images_malformed", lambda: cameras["cam2"].put(_image(_random_bytes(), second))),
            (
                "images_malformed",
                lambda: cameras["cam2"].put(
                    encode_compressed_image(np.zeros((64, 64), np.uint8), "jpeg", second.stamp_ns, "cam2")
                ),
            ),
        ]
        for counter, put in malformed:
            before = svc.ctx.health.counters()[counter]
            put()
            assert wait_until(lambda c=counter, b=before: svc.ctx.health.counters()[c] > b, WAIT_S), counter
        assert svc.running

        # Estimates go on.
        _publish(cameras, second)
        _check(estimates.wait(second.stamp_ns), second)
        # The service counts an estimate after it puts it: the message can come first.
        assert wait_until(lambda: svc.ctx.health.counters()["estimates_published"] >= 2, WAIT_S)
        counters = svc.ctx.health.counters()
        assert (counters["dropped_malformed"], counters["dropped_wrong_schema"]) == (5, 1)
        assert counters["images_malformed"] == 3 and counters["errors"] == 0
        assert counters["estimates_published"] == 2

    # The reports over Zenoh say the same, the last one STOPPING; the estimates' latency is in one.
    reports: list[ServiceHealth] = []

    def stopped() -> bool:
        reports.extend(r.msg for r in health.drain())
        return any(h.status == ServiceHealth.STATUS_STOPPING for h in reports)

    assert wait_until(stopped, WAIT_S)
    assert reports[-1].counters["dropped_malformed"] == 5
    assert any("latency_p50_ms" in h.metrics for h in reports)


_IMAGE = encoding_for(CompressedImage)
_IMU = encoding_for(ImuOrientation)


def _image(data: bytes, shot: SimShot) -> CompressedImage:
    return compressed_image(data, "jpeg", shot.stamp_ns, "cam2")


def _random_bytes() -> bytes:
    return np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8).tobytes()


def test_a_frame_set_spans_at_most_the_skew_and_prefers_complete_pairs() -> None:
    pairs = [("cam2", "cam3"), ("cam6", "cam5")]
    skew = 50 * MS
    # The right pair 100 ms behind the left: the newest set with one complete pair wins.
    stamps = {"cam2": [0], "cam3": [10 * MS], "cam6": [100 * MS], "cam5": [120 * MS]}
    assert select_stamps(stamps, pairs, skew) == {"cam6": 100 * MS, "cam5": 120 * MS}
    # An older set with both pairs beats a newer one with one.
    stamps = {"cam2": [0, 200 * MS], "cam3": [10 * MS], "cam6": [20 * MS, 300 * MS], "cam5": [30 * MS]}
    assert select_stamps(stamps, pairs, skew) == {
        "cam2": 0,
        "cam3": 10 * MS,
        "cam6": 20 * MS,
        "cam5": 30 * MS,
    }
    # Nothing within the skew; and never the same set twice.
    assert select_stamps({"cam2": [0], "cam3": [60 * MS]}, pairs, skew) is None
    assert select_stamps({"cam2": [0], "cam3": [10 * MS]}, pairs, skew, newer_than_ns=10 * MS) is None
    assert select_stamps({"cam2": [0, 40 * MS], "cam3": [10 * MS]}, pairs, skew, newer_than_ns=10 * MS) == {
        "cam2": 40 * MS,
        "cam3": 10 * MS,
    }


def test_the_example_settings_are_the_estimator_s_defaults() -> None:
    settings = load_settings(VisualEstimatorServiceSettings, EXAMPLE, {})
    assert settings.estimator_settings() == VisualEstimatorSettings()
    assert (settings.rate_hz, settings.max_skew_ms) == (5.0, 50.0)


@pytest.mark.parametrize(
    ("variable", "value", "message"),
    [
        ("HITCHVIEW_DECODE_SCALE", "3", r"^HITCHVIEW_DECODE_SCALE: decode_scale: expected one of 1, 2, 4, 8"),
        (
            "HITCHVIEW_TOPDOWN_LATERAL_M",
            "[3, 1]",
            r"^HITCHVIEW_TOPDOWN_LATERAL_M: topdown_lateral_m: expected",
        ),
        ("HITCHVIEW_METHOD", "sideways", r"^HITCHVIEW_METHOD: method: "),
        ("HITCHVIEW_RATE_HZ", "0", r"^HITCHVIEW_RATE_HZ: rate_hz: "),
    ],
)
def test_a_bad_setting_names_its_variable_and_field(variable: str, value: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_settings(VisualEstimatorServiceSettings, EXAMPLE, {variable: value})
