"""The orientation-fusion in-process over a router on 127.0.0.1: a simulated articulated drive's IMU
orientations and visual estimates in, FusedOrientation (and tf) within 0.5 deg of the truth out;
starting articulated from a visual estimate; malformed payloads on every input counted while it
goes on; stale once the IMUs stop; a replay started again restarts the filter."""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from hitchview.adapters.imu import orientation_from_sample
from hitchview.adapters.transforms import matrix_from_rotation, poses_from_frame_transforms
from hitchview.adapters.visual import articulation_estimate
from hitchview.can.j1939 import imu_mounts
from hitchview.config.vehicle import load_vehicle
from hitchview.core.samples import ImuSample, VisualMeasurement
from hitchview.core.vocabulary import NS_PER_S
from hitchview.errors import ConfigError
from hitchview.fusion.filter import FusionConfig
from hitchview.geometry.rotations import angle_between
from hitchview.msgs import (
    ArticulationEstimate,
    FrameTransforms,
    FusedOrientation,
    ImuOrientation,
    ServiceHealth,
    encode,
)
from hitchview.nodes.orientation_fusion.service import (
    OrientationFusionService,
    OrientationFusionServiceSettings,
)
from hitchview.service import load_settings, running_service
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.testing import SIM_VEHICLE
from hitchview.transport import QueueSubscriber, Received, Subscriber, encoding_for, keys
from hitchview.transport.testing import lossless_publisher, wait_until

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
SERVICE = "orientation-fusion"
EXAMPLE = Path(__file__).resolve().parents[4] / "services" / "orientation-fusion" / "settings.example.yaml"
TOLERANCE_DEG = 0.5
DRIVE_S = 6.0
# The visual estimates: every 0.2 s of the drive, each arriving 0.1 s (of stamps) after its frames.
VISUAL_PERIOD_S = 0.2
VISUAL_DELAY_S = 0.1
VISUAL_CONFIDENCE = 0.9
# A yaw-only estimate, as the topdown method reports it: yaw well seen, roll / pitch barely.
VISUAL_SIGMAS_DEG = (5.0, 5.0, 0.5)
START_ARTICULATION_DEG = 25.0
# The articulate manoeuvre's sweep peaks at 35 deg halfway through the drive.
PEAK_ARTICULATION_DEG = 30.0
WAIT_S = 10.0  # bound on each wait (health comes every second; stale after 1 s of silence)
# Pace of the test's puts, s: well above the service's needs, so nothing queues up in zenoh.
PUT_PAUSE_S = 0.002


@dataclass(frozen=True)
class Drive:
    scenario: Scenario
    samples: list[ImuSample]

    def truth(self, stamp_ns: int) -> np.ndarray:
        return self.scenario.pose_at_ns(stamp_ns).R_tractor_from_trailer

    def visual(self, stamp_ns: int) -> ArticulationEstimate:
        covariance = np.diag(np.square(np.radians(VISUAL_SIGMAS_DEG)))
        measurement = VisualMeasurement(stamp_ns, self.truth(stamp_ns), VISUAL_CONFIDENCE, covariance)
        return articulation_estimate(measurement)


def _drive(manoeuvre: str, start_articulation_deg: float | None = None) -> Drive:
    config = ScenarioConfig(
        world="bare",
        vehicle=load_vehicle(VEHICLE),
        manoeuvre=manoeuvre,
        duration_s=DRIVE_S,
        start_articulation_deg=start_articulation_deg,
    )
    scenario = Scenario(config)
    return Drive(scenario, scenario.imu_samples())


@pytest.fixture(scope="module")
def articulating() -> Drive:
    """The articulate manoeuvre: straight, up to 35 deg at 3 s, straight again at 6 s."""
    return _drive("articulate")


@pytest.fixture(scope="module")
def standing_articulated() -> Drive:
    return _drive("still", START_ARTICULATION_DEG)


class Inputs:
    """The test's publishers of the service's inputs (congestion blocks: none of them is lost)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.imus = {
            body: lossless_publisher(session, keys.imu_orientation(VEHICLE, body), ImuOrientation)
            for body in ("tractor", "trailer")
        }
        self.visual = lossless_publisher(session, keys.articulation_visual(VEHICLE), ArticulationEstimate)
        self.mounts = imu_mounts(load_vehicle(VEHICLE))

    def wait_for_service(self) -> None:
        for publisher in (*self.imus.values(), self.visual):
            assert publisher.wait_for_subscribers(WAIT_S)

    def imu(self, sample: ImuSample) -> None:
        self.imus[sample.frame_id].put(orientation_from_sample(sample, self.mounts[sample.source_address]))
        threading.Event().wait(PUT_PAUSE_S)

    def drive(self, drive: Drive, samples: list[ImuSample], *, visual: bool = True) -> None:
        """The samples in stamp order, with a visual estimate of every VISUAL_PERIOD_S, late."""
        period_ns = round(VISUAL_PERIOD_S * NS_PER_S)
        delay_ns = round(VISUAL_DELAY_S * NS_PER_S)
        start_ns = drive.scenario.config.start_stamp_ns
        # The first estimate not sent yet: the first after the start due with these samples.
        periods = max(1, math.ceil((samples[0].stamp_ns - delay_ns - start_ns) / period_ns))
        next_visual_ns = start_ns + periods * period_ns
        for sample in samples:
            while visual and sample.stamp_ns >= next_visual_ns + delay_ns:
                self.visual.put(drive.visual(next_visual_ns))
                next_visual_ns += period_ns
            self.imu(sample)

    def close(self) -> None:
        for publisher in (*self.imus.values(), self.visual):
            publisher.close()


class Outputs:
    """Everything the service publishes on orientation/fused and tf, and its health."""

    def __init__(self, session: zenoh.Session) -> None:
        self._lock = threading.Lock()
        self.fused: list[FusedOrientation] = []
        self.tf: list[FrameTransforms] = []
        self._subs = [
            Subscriber(session, keys.orientation_fused(VEHICLE), FusedOrientation, self._on_fused),
            Subscriber(session, keys.tf(VEHICLE), FrameTransforms, self._on_tf),
        ]
        self.health = QueueSubscriber(session, keys.health(VEHICLE, SERVICE), ServiceHealth, depth=100)

    def _on_fused(self, received: Received[FusedOrientation]) -> None:
        with self._lock:
            self.fused.append(received.msg)

    def _on_tf(self, received: Received[FrameTransforms]) -> None:
        with self._lock:
            self.tf.append(received.msg)

    def wait_fused(self, done: Callable[[FusedOrientation], bool]) -> FusedOrientation:
        found: list[FusedOrientation] = []

        def look() -> bool:
            with self._lock:
                found[:] = [msg for msg in self.fused if done(msg)]
            return bool(found)

        assert wait_until(look, WAIT_S), "no such FusedOrientation"
        return found[0]

    def wait_tf(self, stamp_ns: int) -> FrameTransforms:
        """The first tf of that stamp: it is put after the FusedOrientation of its tick, on another key,
        so it may arrive after it."""
        found: list[FrameTransforms] = []

        def look() -> bool:
            with self._lock:
                found[:] = [msg for msg in self.tf if poses_from_frame_transforms(msg)[0] == stamp_ns]
            return bool(found)

        assert wait_until(look, WAIT_S), f"no tf stamped {stamp_ns}"
        return found[0]

    def wait_health(self, done: Callable[[ServiceHealth], bool]) -> ServiceHealth:
        last: list[ServiceHealth] = []

        def look() -> bool:
            received = self.health.get(timeout_s=0.05)
            if received is not None:
                last[:] = [received.msg]
                return done(received.msg)
            return False

        assert wait_until(look, WAIT_S), f"no such health report; last: {last}"
        return last[0]

    def close(self) -> None:
        for sub in (*self._subs, self.health):
            sub.close()


@pytest.fixture
def inputs(connect: Callable[[], zenoh.Session]) -> Iterator[Inputs]:
    publishers = Inputs(connect())
    yield publishers
    publishers.close()


@pytest.fixture
def outputs(connect: Callable[[], zenoh.Session]) -> Iterator[Outputs]:
    collector = Outputs(connect())
    yield collector
    collector.close()


def _settings(router: str, **fields: Any) -> OrientationFusionServiceSettings:
    return OrientationFusionServiceSettings(vehicle=str(SIM_VEHICLE), router=router, **fields)


def _error_deg(msg: FusedOrientation, drive: Drive) -> float:
    return math.degrees(angle_between(matrix_from_rotation(msg.relative), drive.truth(msg.stamp_ns)))


def test_fuses_a_simulated_articulated_drive_then_goes_stale(
    router_endpoint: str, articulating: Drive, inputs: Inputs, outputs: Outputs
) -> None:
    with running_service(OrientationFusionService, _settings(router_endpoint, init_yaw_from_visual=False)):
        inputs.wait_for_service()
        inputs.drive(articulating, articulating.samples)
        last_ns = articulating.samples[-1].stamp_ns
        final = outputs.wait_fused(lambda m: m.stamp_ns == last_ns)
        assert final.status == FusedOrientation.STATUS_OK
        assert _error_deg(final, articulating) < TOLERANCE_DEG
        assert final.last_visual_stamp_ns > last_ns - round(2 * VISUAL_PERIOD_S * NS_PER_S)
        assert (final.frame_id, final.child_frame_id) == ("tractor", "trailer")
        assert len(final.covariance) == 49
        # Every estimate from 1 s on (the filter started straight, as the drive does) is within it.
        settled_ns = articulating.scenario.config.start_stamp_ns + NS_PER_S
        with outputs._lock:
            fused = [m for m in outputs.fused if m.stamp_ns >= settled_ns]
        assert fused and max(_error_deg(m, articulating) for m in fused) < TOLERANCE_DEG
        assert max(abs(m.relative.yaw_deg) for m in fused) > PEAK_ARTICULATION_DEG  # it did articulate
        # tf carries the same articulation: bev -> tractor -> hitch -> trailer.
        _, poses = poses_from_frame_transforms(outputs.wait_tf(last_ns))
        assert angle_between(poses.R_tractor_from_trailer, matrix_from_rotation(final.relative)) < 1e-6

        report = outputs.wait_health(lambda h: h.counters["imu_samples"] == len(articulating.samples))
        assert report.counters["visual_accepted"] >= 20 and report.counters["visual_rejected"] == 0
        assert report.counters["dropped_malformed"] == 0 and report.counters["inbox_overflow"] == 0
        assert report.counters["fused_published"] > 0 and report.counters["tf_published"] > 0
        assert "latency_p50_ms" in report.metrics or report.metrics["input_rate_hz"] == 0.0

        # The IMUs stop: stale within imu_stale_after_s (1 s), still publishing the last state.
        stale = outputs.wait_fused(lambda m: m.status == FusedOrientation.STATUS_STALE)
        assert stale.stamp_ns == last_ns
        health = outputs.wait_health(lambda h: h.message.startswith("stale"))
        assert health.status == ServiceHealth.STATUS_DEGRADED


def test_starts_articulated_from_a_visual_estimate(
    router_endpoint: str, standing_articulated: Drive, inputs: Inputs, outputs: Outputs
) -> None:
    drive = standing_articulated
    start_ns = drive.scenario.config.start_stamp_ns
    first = [s for s in drive.samples if s.stamp_ns < start_ns + NS_PER_S]
    # Then to 4 s: within visual_timeout_s (5 s) of the one visual estimate, so still OK.
    rest = [s for s in drive.samples[len(first) :] if s.stamp_ns < start_ns + 4 * NS_PER_S]
    with running_service(OrientationFusionService, _settings(router_endpoint)):
        inputs.wait_for_service()
        for sample in first:
            inputs.imu(sample)
        waiting = outputs.wait_fused(lambda m: m.stamp_ns == first[-1].stamp_ns)
        assert waiting.status == FusedOrientation.STATUS_INITIALISING
        assert not outputs.tf  # no tf before the filter has a state
        outputs.wait_health(lambda h: h.message.startswith("initialising"))

        visual_ns = start_ns + NS_PER_S // 2
        inputs.visual.put(drive.visual(visual_ns))
        for sample in rest:
            inputs.imu(sample)
        final = outputs.wait_fused(lambda m: m.stamp_ns == rest[-1].stamp_ns)
        assert final.status == FusedOrientation.STATUS_OK
        assert final.last_visual_stamp_ns == visual_ns
        assert abs(final.relative.yaw_deg - START_ARTICULATION_DEG) < TOLERANCE_DEG
        assert _error_deg(final, drive) < TOLERANCE_DEG
        report = outputs.wait_health(lambda h: h.counters["imu_samples"] == len(first) + len(rest))
        assert report.counters["visual_accepted"] == 1 and report.counters["initialising_published"] > 0


def test_malformed_payloads_on_every_input_are_counted_and_it_goes_on(
    router_endpoint: str, articulating: Drive, inputs: Inputs, outputs: Outputs
) -> None:
    samples = articulating.samples
    half = len(samples) // 2
    session = inputs.session
    good = encode(orientation_from_sample(samples[0], inputs.mounts[samples[0].source_address]))
    imu_encoding = encoding_for(ImuOrientation)
    visual_encoding = encoding_for(ArticulationEstimate)
    with running_service(OrientationFusionService, _settings(router_endpoint, init_yaw_from_visual=False)):
        inputs.wait_for_service()
        inputs.drive(articulating, samples[:half])
        outputs.wait_fused(lambda m: m.stamp_ns == samples[half - 1].stamp_ns)
        tractor_key, trailer_key = (keys.imu_orientation(VEHICLE, b) for b in ("tractor", "trailer"))
        visual_key = keys.articulation_visual(VEHICLE)
        session.put(tractor_key, b"\xff\x00 not an ImuOrientation", encoding=imu_encoding)  # random bytes
        session.put(trailer_key, good[:30], encoding=imu_encoding)  # truncated inside a field
        session.put(visual_key, b"\xff\x00 not an estimate", encoding=visual_encoding)
        session.put(visual_key, good, encoding=imu_encoding)  # another schema on the key
        # Decodes, but says it is the trailer on the tractor's key.
        wrong_body = orientation_from_sample(samples[0], inputs.mounts[samples[0].source_address])
        wrong_body.frame_id = "trailer"
        session.put(tractor_key, encode(wrong_body), encoding=imu_encoding)
        # Decodes, but its rotation has Euler angles only (a zero quaternion).
        unset = ArticulationEstimate(
            stamp_ns=samples[half].stamp_ns, frame_id="tractor", child_frame_id="trailer", confidence=1.0
        )
        unset.rotation.yaw_deg = 10.0
        session.put(visual_key, encode(unset), encoding=visual_encoding)
        report = outputs.wait_health(lambda h: h.counters["dropped_malformed"] >= 5)
        assert report.counters["dropped_malformed"] == 5 and report.counters["dropped_wrong_schema"] == 1
        assert report.counters["imu_malformed"] == 1 and report.counters["visual_malformed"] == 1

        inputs.drive(articulating, samples[half:])
        final = outputs.wait_fused(lambda m: m.stamp_ns == samples[-1].stamp_ns)
        assert final.status == FusedOrientation.STATUS_OK
        assert _error_deg(final, articulating) < TOLERANCE_DEG


def test_the_example_settings_are_the_filter_s_defaults_but_the_start() -> None:
    settings = load_settings(OrientationFusionServiceSettings, EXAMPLE, {})
    assert settings.rate_hz == 50.0 and settings.init_yaw_from_visual
    config = settings.fusion_config()
    assert config.init_yaw_from_visual
    assert dataclasses.replace(config, init_yaw_from_visual=False) == FusionConfig()


def test_a_bad_filter_setting_names_the_field() -> None:
    with pytest.raises(ConfigError, match=r"^HITCHVIEW_VISUAL_GATE_CHI2: visual_gate_chi2: "):
        load_settings(OrientationFusionServiceSettings, EXAMPLE, {"HITCHVIEW_VISUAL_GATE_CHI2": "0"})


def test_a_replay_started_again_restarts_the_filter(
    router_endpoint: str, articulating: Drive, inputs: Inputs, outputs: Outputs
) -> None:
    samples = articulating.samples
    start_ns = articulating.scenario.config.start_stamp_ns
    early = [s for s in samples if s.stamp_ns < start_ns + 3 * NS_PER_S]
    with running_service(OrientationFusionService, _settings(router_endpoint, init_yaw_from_visual=False)):
        inputs.wait_for_service()
        inputs.drive(articulating, early)
        outputs.wait_fused(lambda m: m.stamp_ns == early[-1].stamp_ns)
        # The same drive from its start: the stamps jump back 3 s (> restart_gap_s).
        inputs.drive(articulating, samples)
        final = outputs.wait_fused(lambda m: m.stamp_ns == samples[-1].stamp_ns)
        assert final.status == FusedOrientation.STATUS_OK
        assert _error_deg(final, articulating) < TOLERANCE_DEG
        report = outputs.wait_health(lambda h: h.counters["imu_samples"] == len(early) + len(samples))
        assert report.counters["filter_restarts"] == 1
