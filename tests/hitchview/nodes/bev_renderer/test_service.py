"""The bev-renderer in-process over a router on 127.0.0.1: the simulator's six camera JPEGs and
FusedOrientation from the true poses in, the BEV image and its metadata out.

Without orientation the BEV is flat and says so; with outputs at 20 Hz around the frames' stamp
the poses are interpolated to it (the BEV matches one rendered with the true poses); a camera
never seen is missing; malformed payloads on every input are dropped and counted while renders
go on."""

from __future__ import annotations

import collections
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from hitchview.adapters.fusion import fused_orientation, fusion_output
from hitchview.adapters.images import compressed_image, decode_image, encode_compressed_image, encode_jpeg
from hitchview.bev.renderer import BevRenderer, BevSettings
from hitchview.config.vehicle import load_vehicle
from hitchview.core.poses import BodyPoses
from hitchview.errors import ConfigError
from hitchview.fusion.filter import DIM_X, FusionOutput
from hitchview.geometry.rotations import angle_between, rpy_deg_from_matrix
from hitchview.msgs import (
    BevFrameMetadata,
    CompressedImage,
    FusedOrientation,
    ServiceHealth,
    encode,
    ns_from_timestamp,
)
from hitchview.nodes.bev_renderer.orientation import OrientationHistory, OrientationSample
from hitchview.nodes.bev_renderer.service import BevRendererService, BevRendererServiceSettings
from hitchview.service import Health, load_settings, running_service
from hitchview.sim.motion import VehiclePose
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.testing import SIM_VEHICLE
from hitchview.transport import QueueSubscriber, Received, Subscriber, encoding_for, keys
from hitchview.transport.testing import lossless_publisher, wait_until

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
SERVICE = "bev-renderer"
EXAMPLE = Path(__file__).resolve().parents[4] / "services" / "bev-renderer" / "settings.example.yaml"
# The articulate manoeuvre at 5 fps: frame 0 is straight, frame 10 about 30 deg.
SCENARIO_FPS = 5.0
SCENARIO_S = 10.0
FRAMES = (0, 10)
JPEG_QUALITY = 90
MS = 1_000_000
# Fused outputs at 20 Hz from 175 ms before to 175 ms after the frames: none at their stamp.
ORIENTATION_PERIOD_NS = 50 * MS
ORIENTATION_OFFSETS_NS = range(-175 * MS, 176 * MS, ORIENTATION_PERIOD_NS)
# The pose interpolated between outputs 50 ms apart is this close to the truth at the frames' time.
INTERPOLATION_TOLERANCE_DEG = 0.1
ABSENT_CAMERA = "cam4"
WAIT_S = 15.0  # bound on each wait (a render takes ~30 ms, the first ~0.5 s; health comes every second)


@dataclass(frozen=True)
class SimShot:
    stamp_ns: int
    jpegs: dict[str, bytes]
    fused: list[FusedOrientation]  # at ORIENTATION_OFFSETS_NS around stamp_ns, from the true poses
    pose: VehiclePose


def _fused(pose: VehiclePose, stamp_ns: int) -> FusedOrientation:
    """What a perfect filter would publish at stamp_ns."""
    R_bev_from_tractor = pose.T_bev_from("tractor")[:3, :3]
    R_bev_from_trailer = pose.T_bev_from("trailer")[:3, :3]
    R_relative = pose.R_tractor_from_trailer
    roll, pitch, yaw = rpy_deg_from_matrix(R_relative)
    output = FusionOutput(
        stamp_ns=stamp_ns,
        roll_rel_deg=roll,
        pitch_rel_deg=pitch,
        yaw_rel_deg=yaw,
        roll_rate_deg_s=0.0,
        pitch_rate_deg_s=0.0,
        yaw_rate_deg_s=0.0,
        yaw_bias_deg=0.0,
        covariance=np.eye(DIM_X) * 0.01,
        R_tractor_from_trailer=R_relative,
        R_bev_from_tractor=R_bev_from_tractor,
        R_bev_from_trailer=R_bev_from_trailer,
        status="ok",
    )
    return fused_orientation(output)


@pytest.fixture(scope="module")
def shots() -> list[SimShot]:
    """Every camera's JPEG at FRAMES and the fused outputs around them, rendered once for the module."""
    vehicle = load_vehicle(VEHICLE)
    config = ScenarioConfig(
        world="parking", vehicle=vehicle, manoeuvre="articulate", duration_s=SCENARIO_S, fps=SCENARIO_FPS
    )
    scenario = Scenario(config)
    out = []
    try:
        for index in FRAMES:
            stamp_ns = scenario.stamp_ns(index)
            pose = scenario.pose_at_ns(stamp_ns)
            images = scenario.raycaster.render(pose)
            fused = [_fused(scenario.pose_at_ns(stamp_ns + d), stamp_ns + d) for d in ORIENTATION_OFFSETS_NS]
            jpegs = {cam: encode_jpeg(image, JPEG_QUALITY) for cam, image in images.items()}
            out.append(SimShot(stamp_ns, jpegs, fused, pose))
    finally:
        scenario.close()
    return out


@pytest.fixture
def settings(router_endpoint: str) -> BevRendererServiceSettings:
    return BevRendererServiceSettings(vehicle=str(SIM_VEHICLE), router=router_endpoint, rate_hz=10.0)


class Inputs:
    """Publishers of every camera's images and of the fused orientation."""

    def __init__(self, session: zenoh.Session) -> None:
        vehicle = load_vehicle(VEHICLE)
        # Every frame must arrive: zenoh drops a fragmented sample after 50 ms of congestion, and
        # the router, the service and this test share one process (and its GIL) while the first
        # render builds its tables. A camera drops (latest wins); this test blocks instead.
        self.cameras = {
            cam.id: lossless_publisher(session, keys.camera_image(VEHICLE, cam.id), CompressedImage)
            for cam in vehicle.cameras
        }
        # Every fused output must arrive too: the test waits for orientations_received to match.
        self.orientation = lossless_publisher(session, keys.orientation_fused(VEHICLE), FusedOrientation)

    def wait(self) -> None:
        for publisher in [*self.cameras.values(), self.orientation]:
            assert publisher.wait_for_subscribers(WAIT_S), publisher.key

    def frames(self, shot: SimShot, without: tuple[str, ...] = ()) -> None:
        for cam, data in shot.jpegs.items():
            if cam not in without:
                self.cameras[cam].put(compressed_image(data, "jpeg", shot.stamp_ns, cam))

    def close(self) -> None:
        for publisher in [*self.cameras.values(), self.orientation]:
            publisher.close()


@pytest.fixture
def inputs(connect: Callable[[], zenoh.Session]) -> Iterator[Inputs]:
    publishers = Inputs(connect())
    yield publishers
    publishers.close()


def _counted(health: Health, predicate: Callable[[Mapping[str, int]], bool]) -> bool:
    """Whether the service's counters come to satisfy `predicate`: a render is put before it is
    counted (`published`, then `renders` and its kind), so a BEV can arrive ahead of its counts."""
    return wait_until(lambda: predicate(health.counters()), WAIT_S)


class Outputs:
    """Every BEV image and metadata received, in order, by stamp.

    The first tick after frames arrive may render before the last of them is decoded: the same
    stamp can come more than once, with fewer cameras."""

    def __init__(self, session: zenoh.Session) -> None:
        self.images: dict[int, list[CompressedImage]] = collections.defaultdict(list)
        self.metadata: dict[int, list[BevFrameMetadata]] = collections.defaultdict(list)
        self._subs = [
            Subscriber(session, keys.bev_image(VEHICLE), CompressedImage, self._on_image),
            Subscriber(session, keys.bev_metadata(VEHICLE), BevFrameMetadata, self._on_metadata),
        ]

    def _on_image(self, received: Received[CompressedImage]) -> None:
        self.images[ns_from_timestamp(received.msg.timestamp)].append(received.msg)

    def _on_metadata(self, received: Received[BevFrameMetadata]) -> None:
        self.metadata[received.msg.stamp_ns].append(received.msg)

    def wait(self, stamp_ns: int, cameras: int) -> tuple[CompressedImage, BevFrameMetadata]:
        """The first BEV stamped `stamp_ns` that used `cameras` cameras (image and metadata)."""

        def found() -> int | None:
            for k, metadata in enumerate(list(self.metadata[stamp_ns])):
                if len(metadata.cameras_used) == cameras and len(self.images[stamp_ns]) > k:
                    return k
            return None

        assert wait_until(lambda: found() is not None, WAIT_S), (
            f"no BEV stamped {stamp_ns} of {cameras} cameras"
        )
        k = found()
        assert k is not None
        return self.images[stamp_ns][k], self.metadata[stamp_ns][k]

    def close(self) -> None:
        for sub in self._subs:
            sub.close()


@pytest.fixture
def outputs(connect: Callable[[], zenoh.Session]) -> Iterator[Outputs]:
    collector = Outputs(connect())
    yield collector
    collector.close()


def _mean_abs_diff(a: np.ndarray, b: np.ndarray, valid: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16))[valid > 0].mean())


def test_renders_the_simulated_cameras_interpolates_and_survives_malformed_input(
    settings: BevRendererServiceSettings,
    shots: list[SimShot],
    inputs: Inputs,
    outputs: Outputs,
    connect: Callable[[], zenoh.Session],
) -> None:
    vehicle = load_vehicle(VEHICLE)
    observer = connect()
    health = QueueSubscriber(observer, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)
    straight, turned = shots
    all_cams = [cam.id for cam in vehicle.cameras]
    with running_service(BevRendererService, settings) as svc:
        inputs.wait()

        # No orientation yet, one camera never seen: a flat BEV from the five others, saying so.
        inputs.frames(straight, without=(ABSENT_CAMERA,))
        image, metadata = outputs.wait(straight.stamp_ns, len(all_cams) - 1)
        assert decode_image(image.data).shape == (vehicle.bev.height, vehicle.bev.width, 3)
        assert (image.format, image.frame_id) == ("jpeg", "bev")
        assert (metadata.width, metadata.height) == (vehicle.bev.width, vehicle.bev.height)
        assert metadata.plane_mode == "flat" and metadata.orientation_stamp_ns == 0
        assert list(metadata.cameras_used) == [c for c in all_cams if c != ABSENT_CAMERA]
        assert list(metadata.cameras_missing) == [ABSENT_CAMERA] and not metadata.cameras_stale
        assert dict(metadata.camera_stamps_ns) == {c: straight.stamp_ns for c in metadata.cameras_used}
        assert set(metadata.camera_decode_scales) == set(metadata.cameras_used)
        assert metadata.m_per_px == vehicle.bev.m_per_px
        assert _counted(svc.ctx.health, lambda c: c["renders_without_orientation"] >= 1)

        # Outputs at 20 Hz around the turned frames' stamp, then all six frames.
        for msg in turned.fused:
            inputs.orientation.put(msg)
        received = len(turned.fused)
        assert wait_until(lambda: svc.ctx.health.counters()["orientations_received"] == received, WAIT_S)
        inputs.frames(turned)
        image, metadata = outputs.wait(turned.stamp_ns, len(all_cams))
        assert list(metadata.cameras_used) == all_cams and not metadata.cameras_missing
        assert metadata.plane_mode == "tilted"
        assert metadata.orientation_stamp_ns == turned.stamp_ns  # interpolated to the frames' time
        assert _counted(svc.ctx.health, lambda c: c["renders_orientation_interpolated"] >= 1)

        # The BEV is the one the true poses give (mean difference ~1 with JPEG and the gains' history;
        # the flat one differs by ~17): the poses came from the orientation messages.
        got = decode_image(image.data)
        with BevRenderer(vehicle, settings.bev_settings()) as renderer:
            frames = {cam: decode_image(data) for cam, data in turned.jpegs.items()}
            truth_poses = BodyPoses(turned.pose.T_bev_from("tractor"), turned.pose.T_bev_from("trailer"))
            truth = renderer.render(frames, truth_poses)
        assert _mean_abs_diff(got, truth.image, truth.valid) < 3.0

        # Malformed payloads on every input, each dropped and counted, each taken before the next.
        good = turned.fused[0]
        no_rotation = FusedOrientation()
        no_rotation.CopyFrom(good)
        no_rotation.relative.quaternion.Clear()  # the schema's check passes it, the adapter does not
        short_covariance = FusedOrientation()
        short_covariance.CopyFrom(good)
        del short_covariance.covariance[1:]
        cam_key = keys.camera_image(VEHICLE, "cam1")
        orientation_key = keys.orientation_fused(VEHICLE)
        jpeg = turned.jpegs["cam1"]
        malformed: list[tuple[str, Callable[[], None]]] = [
            ("dropped_malformed", lambda: observer.put(cam_key, b"\xff\x00 no image", encoding=_IMAGE)),
            ("images_malformed", lambda: inputs.cameras["cam1"].put(_image(jpeg[: len(jpeg) // 2], turned))),
            (
                "images_malformed",
                lambda: inputs.cameras["cam1"].put(
                    encode_compressed_image(np.zeros((64, 64, 3), np.uint8), "jpeg", turned.stamp_ns, "cam1")
                ),
            ),
            ("dropped_malformed", lambda: observer.put(orientation_key, b"\x00\xff junk", encoding=_FUSED)),
            ("orientations_malformed", lambda: _put(observer, orientation_key, no_rotation)),
            ("dropped_malformed", lambda: _put(observer, orientation_key, short_covariance)),
        ]
        for counter, put in malformed:
            before = svc.ctx.health.counters()[counter]
            put()
            assert wait_until(lambda c=counter, b=before: svc.ctx.health.counters()[c] > b, WAIT_S), counter
        assert svc.running
        counters = svc.ctx.health.counters()
        assert counters["dropped_malformed"] == 6
        assert (counters["images_malformed"], counters["orientations_malformed"]) == (2, 1)
        assert counters["errors"] == 0 and counters["render_errors"] == 0

        # Renders go on: the straight frames again, 2 s before every output kept, take the nearest.
        inputs.frames(straight)
        _, metadata = outputs.wait(straight.stamp_ns, len(all_cams))
        assert metadata.orientation_stamp_ns == turned.fused[0].stamp_ns
        assert len(metadata.cameras_used) == len(all_cams)
        assert _counted(svc.ctx.health, lambda c: c["renders_orientation_nearest"] >= 1)
        # One per BEV frame (image + metadata), once the last render's counts are in.
        assert _counted(svc.ctx.health, lambda c: c["published"] == c["renders"])
        # Every render's stages took time, and the render more than a microsecond a frame.
        stages = svc.ctx.health.counters()
        assert stages["render_us"] > stages["renders"] and stages["decode_us"] > 0
        assert stages["publish_us"] > 0

        # Health says why this BEV is less than whole, at its next report.
        reports: list[ServiceHealth] = []

        def degraded() -> bool:
            reports.extend(r.msg for r in health.drain())
            return any(h.status == ServiceHealth.STATUS_DEGRADED and "nearest" in h.message for h in reports)

        assert wait_until(degraded, WAIT_S)

    # The reports over Zenoh say the same, the last one STOPPING; the latency is in one.

    def stopped() -> bool:
        reports.extend(r.msg for r in health.drain())
        return any(h.status == ServiceHealth.STATUS_STOPPING for h in reports)

    assert wait_until(stopped, WAIT_S)
    assert reports[-1].counters["dropped_malformed"] == 6
    assert any("latency_p50_ms" in h.metrics for h in reports)


_IMAGE = encoding_for(CompressedImage)
_FUSED = encoding_for(FusedOrientation)


def _put(session: zenoh.Session, key: str, msg: FusedOrientation) -> None:
    session.put(key, encode(msg, validate=False), encoding=_FUSED)


def _image(data: bytes, shot: SimShot) -> CompressedImage:
    return compressed_image(data, "jpeg", shot.stamp_ns, "cam1")


def test_the_fused_outputs_around_the_frames_give_their_true_pose(shots: list[SimShot]) -> None:
    # What the service's history makes of the messages while the trailer swings (frame 0 is the
    # manoeuvre's start, a kink no interpolation follows): within a hair of the truth at the frames'
    # stamp, closer than the nearest output alone.
    shot = shots[-1]
    history = OrientationHistory(2_000 * MS)
    for msg in shot.fused:
        history.add(OrientationSample.of(fusion_output(msg)))
    got = history.at(shot.stamp_ns, 100 * MS)
    assert got is not None and got.kind == "interpolated"
    truth = shot.pose.R_tractor_from_trailer
    error_rad = angle_between(got.R_tractor_from_trailer, truth)
    assert np.degrees(error_rad) < INTERPOLATION_TOLERANCE_DEG
    nearest = fusion_output(shot.fused[len(shot.fused) // 2]).R_tractor_from_trailer
    assert error_rad < angle_between(nearest, truth)
    assert angle_between(got.R_bev_from_tractor, shot.pose.T_bev_from("tractor")[:3, :3]) < 1e-3


def test_the_example_settings_are_the_renderer_s_defaults() -> None:
    settings = load_settings(BevRendererServiceSettings, EXAMPLE, {})
    assert settings.bev_settings() == BevSettings()
    assert (settings.rate_hz, settings.image_format, settings.jpeg_quality) == (15.0, "jpeg", 90)
    assert (settings.orientation_history_s, settings.max_extrapolation_ms) == (2.0, 100.0)


@pytest.mark.parametrize(
    ("variable", "value", "message"),
    [
        ("HITCHVIEW_PLANE_MODE", "curved", r"^HITCHVIEW_PLANE_MODE: plane_mode: "),
        ("HITCHVIEW_JPEG_QUALITY", "101", r"^HITCHVIEW_JPEG_QUALITY: jpeg_quality: "),
        ("HITCHVIEW_RATE_HZ", "0", r"^HITCHVIEW_RATE_HZ: rate_hz: "),
        ("HITCHVIEW_DECODE_SCALE", "3", r"decode_scale"),
    ],
)
def test_a_bad_setting_names_its_variable_and_field(variable: str, value: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_settings(BevRendererServiceSettings, EXAMPLE, {variable: value})
