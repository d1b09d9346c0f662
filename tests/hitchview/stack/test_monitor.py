"""The launcher's monitor, fed over a router on 127.0.0.1 what the simulator and the bev-renderer
publish: it finds the world's ground marks in a BEV that has every camera at the stamp of a truth
BEV and pose, at most one BEV per MARKS_PERIOD_S, and says so in its summary."""

from __future__ import annotations

import threading
from collections.abc import Callable

import pytest
import zenoh

from hitchview.adapters.images import compressed_image, encode_jpeg
from hitchview.bev.renderer import BevRenderer, BevSettings
from hitchview.config.vehicle import VehicleConfig, load_vehicle
from hitchview.evaluation.bev_quality import render_frame
from hitchview.msgs import BevFrameMetadata, CompressedImage, FrameTransforms, ServiceHealth
from hitchview.sim.recording import encode_truth_png, truth_transforms_at
from hitchview.sim.scenario import Scenario, ScenarioConfig, SimFrame
from hitchview.stack.monitor import MARKS_FIGURES, MARKS_THREAD, MarksTruth, StackMonitor, renderer_stage_ms
from hitchview.testing import SIM_VEHICLE
from hitchview.transport import keys
from hitchview.transport.testing import loopback_endpoint, lossless_publisher, wait_until

WORLD = "parking"
WAIT_S = 15.0  # the check builds the world (~2 s) and searches (~0.2 s) on a loaded machine
JPEG_QUALITY = 90
# A well rendered BEV (the true poses): most candidate marks found, each within a few cm.
MIN_FOUND_SHARE = 0.5
MAX_MEDIAN_ERROR_CM = 5.0


class Stack:
    """Publishers of what the monitor listens to for the marks."""

    def __init__(self, session: zenoh.Session, vehicle: VehicleConfig) -> None:
        self.grid = vehicle.bev
        vehicle_name = vehicle.name
        # Lossless: the test expects the one complete frame checked, and each frame's large images
        # go in fragments, any of which a drop-mode publisher may lose under congestion.
        self.truth_tf = lossless_publisher(session, keys.truth_tf(vehicle_name), FrameTransforms)
        self.truth_bev = lossless_publisher(session, keys.truth_bev_image(vehicle_name), CompressedImage)
        self.bev = lossless_publisher(session, keys.bev_image(vehicle_name), CompressedImage)
        self.metadata = lossless_publisher(session, keys.bev_metadata(vehicle_name), BevFrameMetadata)

    def wait(self) -> None:
        for publisher in (self.truth_tf, self.truth_bev, self.bev, self.metadata):
            assert publisher.wait_for_subscribers(WAIT_S), publisher.key

    def publish(
        self, frame: SimFrame, bev_jpeg: bytes, cameras: list[str], missing: tuple[str, ...] = ()
    ) -> None:
        stamp_ns = frame.stamp_ns
        self.truth_tf.put(truth_transforms_at(frame.pose, stamp_ns))
        self.truth_bev.put(
            compressed_image(encode_truth_png(frame.truth_bev, frame.truth_mask), "png", stamp_ns, "bev")
        )
        self.bev.put(compressed_image(bev_jpeg, "jpeg", stamp_ns, "bev"))
        used = [cam for cam in cameras if cam not in missing]
        self.metadata.put(
            BevFrameMetadata(
                stamp_ns=stamp_ns,
                frame_id="bev",
                m_per_px=self.grid.m_per_px,
                width=self.grid.width,
                height=self.grid.height,
                T_pix_from_bev=[float(v) for v in self.grid.T_pix_from_bev.ravel()],
                plane_mode="tilted",
                cameras_used=used,
                cameras_missing=list(missing),
                camera_stamps_ns=dict.fromkeys(used, stamp_ns),
                image_format="jpeg",
            )
        )


def test_ground_marks_are_found_in_complete_bevs_at_most_once_a_period(
    router_endpoint: str, connect: Callable[[], zenoh.Session]
) -> None:
    vehicle = load_vehicle(SIM_VEHICLE)
    cameras = [camera.id for camera in vehicle.cameras]
    scenario = Scenario(
        ScenarioConfig(world=WORLD, vehicle=vehicle, manoeuvre="figure8", duration_s=1.5, fps=2.0)
    )
    try:
        frames = list(scenario.frames())[:3]
    finally:
        scenario.close()
    with BevRenderer(vehicle, BevSettings(plane_mode="tilted")) as renderer:
        jpegs = [
            encode_jpeg(render_frame(renderer, f.images, f.pose, "tilted").image, JPEG_QUALITY)
            for f in frames
        ]
    monitor = StackMonitor(router_endpoint, vehicle.name, marks=MarksTruth(WORLD, vehicle))
    try:
        stack = Stack(connect(), vehicle)
        stack.wait()
        incomplete, complete, too_soon = frames
        stack.publish(incomplete, jpegs[0], cameras, missing=("cam4",))  # not every camera: not checked
        stack.publish(complete, jpegs[1], cameras)
        stack.publish(too_soon, jpegs[2], cameras)  # within MARKS_PERIOD_S of it: skipped
        assert wait_until(lambda: len(monitor.marks_checked_ns()) >= 1, WAIT_S)
        summary = monitor.summary({})
    finally:
        monitor.close()
    print(summary)  # the figures, for the record (pytest -s)
    assert monitor.marks_checked_ns() == [complete.stamp_ns]
    assert summary["marks_frames"] == 1 and summary["marks_check_failures"] == 0
    assert summary["marks_found_share"] >= MIN_FOUND_SHARE
    assert 0.0 < summary["marks_error_cm_median"] <= MAX_MEDIAN_ERROR_CM


def test_off_the_simulator_the_marks_figures_are_none(router_endpoint: str) -> None:
    monitor = StackMonitor(router_endpoint, "sim-tractor-trailer")
    try:
        summary = monitor.summary({})
    finally:
        monitor.close()
    assert all(summary[name] is None for name in MARKS_FIGURES)
    assert monitor.marks_checked_ns() == []


def test_the_newest_health_report_s_status_and_counters_are_kept_per_service(
    router_endpoint: str, connect: Callable[[], zenoh.Session]
) -> None:
    vehicle_name = "sim-tractor-trailer"
    monitor = StackMonitor(router_endpoint, vehicle_name)
    session = connect()
    try:
        assert monitor.health_counters("bev-renderer") is None
        health = lossless_publisher(session, keys.health(vehicle_name, "bev-renderer"), ServiceHealth)
        assert health.wait_for_subscribers(WAIT_S)
        for renders, status in ((1, ServiceHealth.STATUS_STARTING), (4, ServiceHealth.STATUS_OK)):
            health.put(
                ServiceHealth(
                    stamp_ns=renders,
                    frame_id="bev-renderer",
                    status=status,
                    counters={"renders": renders, "render_us": 1000 * renders},
                )
            )
        assert wait_until(lambda: (monitor.health_counters("bev-renderer") or {}).get("renders") == 4, WAIT_S)
        assert monitor.health_counters("bev-renderer") == {"renders": 4, "render_us": 4000}
        assert monitor.summary({})["health"] == {"bev-renderer": "ok"}
        assert monitor.health_counters("recorder") is None
    finally:
        monitor.close()


def test_the_renderer_s_stages_per_bev_come_from_two_health_reports() -> None:
    before = {"renders": 10, "decode_us": 100_000, "render_us": 300_000, "publish_us": 20_000}
    after = {"renders": 30, "decode_us": 500_000, "render_us": 1_100_000, "publish_us": 60_000}
    assert renderer_stage_ms(before, after) == {"decode": 20.0, "render": 40.0, "publish": 2.0}
    # Since the renderer's start: 30 renders.
    assert renderer_stage_ms({}, after) == {"decode": 16.7, "render": 36.7, "publish": 2.0}
    # No report yet, no render between them, or a renderer without the counters: nothing to say.
    assert renderer_stage_ms(None, after) == dict.fromkeys(("decode", "render", "publish"))
    assert renderer_stage_ms({}, None) == dict.fromkeys(("decode", "render", "publish"))
    assert set(renderer_stage_ms(after, after).values()) == {None}
    assert renderer_stage_ms({"renders": 1}, {"renders": 2})["render"] is None


def test_a_monitor_that_cannot_connect_leaves_no_check_running() -> None:
    # The launcher tries again every half second while its router starts: each failed try must not
    # leave a marks thread behind building the world (they starved the machine).
    vehicle = load_vehicle(SIM_VEHICLE)
    with pytest.raises(zenoh.ZError):
        StackMonitor(loopback_endpoint(), vehicle.name, marks=MarksTruth(WORLD, vehicle))
    assert not [thread for thread in threading.enumerate() if thread.name == MARKS_THREAD]
