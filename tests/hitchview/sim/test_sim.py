"""The simulator: determinism, ground truth vs the BEV renderer on flat ground, motion, MCAP output, IMUs."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from mcap.reader import make_reader

from hitchview.adapters.calibration import camera_frame_id
from hitchview.adapters.images import DEFAULT_JPEG_QUALITY, encode_jpeg
from hitchview.bev.renderer import BevRenderer, BevSettings
from hitchview.can.j1939 import ImuDecoder, ImuMount
from hitchview.cli import main
from hitchview.config.vehicle import CameraConfig, VehicleConfig
from hitchview.evaluation import bev_quality
from hitchview.geometry.camera import make_camera
from hitchview.geometry.rotations import rpy_deg_from_matrix, wrap_deg
from hitchview.msgs import codec
from hitchview.seed import SEED_ORIENTATIONS_DEG
from hitchview.sim.imu import TABLE_3_1_ROLL_PITCH_SIGMA_DEG
from hitchview.sim.motion import PlanarState, pose_on_terrain, start_state, trajectory
from hitchview.sim.raycast import VehicleRaycaster, ground_truth_bev, scaled_camera
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.sim.worlds import SKY_BGR, make_world
from hitchview.testing import WHEEL_LOADER as WHEEL_LOADER_YAML
from hitchview.testing import load_shipped
from hitchview.transport import keys

SIM = load_shipped("sim")
WHEEL_LOADER = load_shipped("wheel-loader")
# The wheel loader's 1920x1080 fisheyes at a sixth of their size: the tests stay fast.
SMALL_SIZE = (320, 180)
# The wheel loader's BEV check: ground within this distance (m, level) of a camera, both BEVs
# blurred to about the small cameras' resolution there, median grey difference below this.
NEAR_CAMERA_M = 4.0
COMPARE_BLUR_PX = 3.0
# (measured 0.3; a BEV shifted by 1 m: 4.6, so the check can fail.)
MEDIAN_GREY_DIFF_MAX = 2.0
WRONG_PLACE_RATIO_MIN = 5.0


def _calibrations(messages: list) -> dict[str, list[tuple[int, codec.CameraCalibration]]]:
    """Decoded calibration messages by camera id, as (log time, message), in log-time order."""
    out: dict[str, list[tuple[int, codec.CameraCalibration]]] = {}
    for schema, channel, message in messages:
        if schema.name == "foxglove.CameraCalibration":
            msg = codec.decode(schema.name, message.data)
            assert isinstance(msg, codec.CameraCalibration)
            assert codec.ns_from_timestamp(msg.timestamp) == message.log_time
            out.setdefault(channel.topic.split("/")[-2], []).append((message.log_time, msg))
    return {cam_id: sorted(items, key=lambda item: item[0]) for cam_id, items in out.items()}


def _assert_calibration_is(msg: codec.CameraCalibration, cam: CameraConfig) -> None:
    assert msg.frame_id == camera_frame_id(cam)
    assert (msg.width, msg.height) == (cam.width, cam.height)
    np.testing.assert_array_equal(np.reshape(msg.K, (3, 3)), cam.K_matrix)
    D = list(cam.D) + [0.0] * (len(msg.D) - len(cam.D))  # plumb_bob pads to five coefficients
    assert list(msg.D) == D


def test_rendering_is_deterministic() -> None:
    def render() -> list[bytes]:
        scenario = Scenario(
            ScenarioConfig("hill", SIM, "straight", duration_s=0.2, fps=10, size=(96, 96), seed=3)
        )
        out = [
            encode_jpeg(img, DEFAULT_JPEG_QUALITY)
            for frame in scenario.frames()
            for img in frame.images.values()
        ]
        out += [bytes(frame.truth_bev) for frame in scenario.frames()]
        scenario.close()
        return out

    assert render() == render()


def _flat_parking_truth_and_render(vehicle: VehicleConfig) -> tuple:
    """The vehicle level at the parking world's start: world, pose, ground-truth BEV and mask, and
    the renderer's tilted BEV and validity from the ray-cast cameras."""
    world = make_world("parking", 0)
    pose = pose_on_terrain(world, vehicle, start_state(vehicle, world.sites["start"]))
    assert np.allclose(pose.T_world_from_tractor[:3, :3], np.eye(3))
    images = VehicleRaycaster(world, vehicle, threads=1).render(pose)
    truth, mask = ground_truth_bev(world, vehicle, pose)
    renderer = BevRenderer(vehicle, BevSettings(gain_compensation=False, draw_vehicle=False))
    image, valid = bev_quality.render_bev(renderer, images, pose, "tilted")
    return world, pose, truth, mask, image, valid


def test_ground_truth_bev_matches_renderer_on_flat_world() -> None:
    world, pose, truth, mask, image, valid = _flat_parking_truth_and_render(SIM)
    assert abs(pose.T_world_from_tractor[2, 3]) < 1e-9
    # Near the vehicle the cameras resolve the ground well: compare there, on ground both cover.
    grid = SIM.bev
    rows, cols = np.mgrid[0 : grid.height, 0 : grid.width]
    centre_c, centre_r = grid.T_pix_from_bev[:2, 2]
    near = (np.abs(cols - centre_c) * grid.m_per_px < 3.5) & (
        np.abs(rows - centre_r - 110) * grid.m_per_px < 6.0
    )
    both = near & (mask > 0) & (valid > 0)
    diff = np.abs(bev_quality._grey(image) - bev_quality._grey(truth))[both]
    # Texture contrast (std of grey) is ~15-30; interpolation of the coarse cameras leaves a few levels.
    assert diff.size > 10_000
    assert float(np.median(diff)) < 6.0, float(np.median(diff))
    errors = bev_quality.mark_errors_cm(
        image, valid, truth, mask, bev_quality.mark_pixels(world, SIM, pose), grid.m_per_px
    )
    found = errors[np.isfinite(errors)]
    assert found.size >= 20
    assert float(np.median(found)) < 5.0  # cm: two BEV pixels


def test_articulation_sign_and_trailer_kinematics() -> None:
    world = make_world("parking", 0)
    start = start_state(SIM, world.sites["start"])
    pose = pose_on_terrain(world, SIM, PlanarState(0.0, start.x_m, start.y_m, 0.0, math.radians(20.0)))
    yaw = rpy_deg_from_matrix(pose.R_tractor_from_trailer)[2]
    assert yaw == pytest.approx(20.0, abs=1e-6)
    # Trailer turned left about the hitch: its origin (behind the hitch) swings to the right.
    trailer_in_tractor = np.linalg.inv(pose.T_world_from_tractor) @ pose.T_world_from_trailer
    assert trailer_in_tractor[1, 3] < -0.5
    # Driving forward in a left turn, the trailer lags: its articulation becomes negative.
    traj = trajectory(SIM, "figure8", start, 10.0)
    assert traj.articulation_rad[-1] < math.radians(-3.0)
    # Articulate in place reaches +-35 degrees with a fixed hitch.
    traj = trajectory(SIM, "articulate", start, 12.0)
    assert math.degrees(traj.articulation_rad.max()) == pytest.approx(35.0, abs=0.1)
    assert math.degrees(traj.articulation_rad.min()) == pytest.approx(-35.0, abs=0.1)
    # Reversing, the controller holds the trailer on its target.
    traj = trajectory(SIM, "reverse_park", start, 12.0)
    assert math.degrees(traj.articulation_rad[-1]) == pytest.approx(25.0, abs=1.0)


def test_figure8_articulate_alternates_driving_and_sweeps_continuously() -> None:
    world = make_world("parking", 0)
    site = start_state(SIM, world.sites["start"])
    start = PlanarState(0.0, site.x_m, site.y_m, site.heading_rad, math.radians(20.0))
    traj = trajectory(SIM, "figure8_articulate", start, 150.0)
    dt = np.diff(traj.t_s)
    assert np.allclose(dt, dt[0]) and traj.t_s[-1] == pytest.approx(150.0, abs=0.02)
    assert traj.articulation_rad[0] == pytest.approx(math.radians(20.0))
    # Continuous: no jump between the segments.
    step = np.hypot(np.diff(traj.x_m), np.diff(traj.y_m))
    assert step.max() < 0.02 and np.abs(np.diff(traj.articulation_rad)).max() < math.radians(0.5)
    # Standing still during the sweeps: somewhere the hitch holds while the articulation swings 30+ deg.
    loop_s = 2.0 * math.pi * 7.0 / 1.5
    sweep = (traj.t_s > 2 * loop_s + 0.1) & (traj.t_s < 2 * loop_s + 11.9)
    assert np.ptp(np.degrees(traj.articulation_rad[sweep])) > 30.0
    assert np.max(np.abs(np.degrees(traj.articulation_rad))) <= 40.0
    # Still on the world's textured ground.
    assert np.max(np.abs(traj.x_m)) < 34.0 and np.max(np.abs(traj.y_m)) < 34.0


def test_body_tilts_follow_the_terrain() -> None:
    world = make_world("tilted_road", 0)
    pose = pose_on_terrain(world, SIM, start_state(SIM, world.sites["table_4_2"]))
    tractor, trailer = SEED_ORIENTATIONS_DEG["table_4_2_tilted_road"]
    # Within 0.15 deg: at 34 deg articulation a footprint corner of each body reaches the fold.
    assert pose.tractor_rpy_deg[:2] == pytest.approx(tractor[:2], abs=0.15)
    assert pose.trailer_rpy_deg[:2] == pytest.approx(trailer[:2], abs=0.15)
    # On the crest world's 12 degree ramp, heading uphill: nose up (negative pitch), no roll; the
    # trailer behind on the same slope; the body origins on the ground.
    crest = make_world("crest", 0)
    pose = pose_on_terrain(crest, SIM, PlanarState(0.0, 9.0, 0.0, 0.0, 0.0))
    assert pose.tractor_rpy_deg[:2] == pytest.approx((0.0, -12.0), abs=0.05)
    assert pose.trailer_rpy_deg[:2] == pytest.approx((0.0, -12.0), abs=0.05)
    assert pose.T_world_from_tractor[2, 3] == pytest.approx(
        float(crest.height_m(np.array(9.0), np.array(0.0))), abs=0.01
    )


def _matrix_from_quaternion(q: Quaternion) -> np.ndarray:
    """3x3 rotation of a unit quaternion (x, y, z, w), written out independently of the writer's."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_sim_render_writes_replayable_mcap(tmp_path: Path) -> None:
    out = tmp_path / "sim.mcap"
    rc = main(["sim", "render", "parking", "--manoeuvre", "straight", "--duration", "1", "--fps", "4",
               "--size", "120x120", "--out", str(out)])  # fmt: skip
    assert rc == 0
    vehicle = SIM.name
    with out.open("rb") as stream:
        reader = make_reader(stream)
        messages = list(reader.iter_messages())
        attachments = list(reader.iter_attachments())
    topics = {channel.topic for _, channel, _ in messages}
    expected = {keys.camera_image(vehicle, cam.id) for cam in SIM.cameras}
    expected |= {keys.camera_calibration(vehicle, cam.id) for cam in SIM.cameras}
    expected |= {keys.can_frames(vehicle, "can0"), keys.truth_tf(vehicle), keys.truth_bev_image(vehicle)}
    expected |= {keys.tf(vehicle)}
    assert topics == expected
    # Each camera's mounting on tf, body -> optical frame, with each calibration.
    mounts = [
        (message.log_time, codec.decode(schema.name, message.data))
        for schema, channel, message in messages
        if channel.topic == keys.tf(vehicle)
    ]
    assert [stamp - mounts[0][0] for stamp, _ in mounts] == [0, 1_000_000_000]
    for transform in mounts[0][1].transforms:
        cam = next(c for c in SIM.cameras if camera_frame_id(c) == transform.child_frame_id)
        assert transform.parent_frame_id == cam.body
        R = _matrix_from_quaternion(transform.rotation)
        t = transform.translation
        np.testing.assert_allclose(R, cam.T_body_from_camera[:3, :3], atol=1e-9)
        np.testing.assert_allclose([t.x, t.y, t.z], cam.T_body_from_camera[:3, 3], atol=1e-9)
    assert len(mounts[0][1].transforms) == len(SIM.cameras)
    # Calibration at the first frame and 1 s later (1 Hz), of the cameras as rendered (120x120).
    calibrations = _calibrations(messages)
    for cam in SIM.cameras:
        stamps = [stamp for stamp, _ in calibrations[cam.id]]
        assert [s - stamps[0] for s in stamps] == [0, 1_000_000_000]
        _assert_calibration_is(calibrations[cam.id][0][1], scaled_camera(cam, 120, 120))
    decoder = ImuDecoder({imu.source_address: ImuMount.from_rpy_deg(imu.body) for imu in SIM.imus})
    samples = []
    for schema, channel, message in messages:
        assert schema.name == keys.schema_name_for_key(channel.topic)
        msg = codec.decode(schema.name, message.data)
        if isinstance(msg, codec.CompressedImage):
            assert codec.ns_from_timestamp(msg.timestamp) == message.log_time
        elif isinstance(msg, codec.CanFrameBatch):
            assert msg.stamp_ns == message.log_time
            for frame in msg.frames:
                sample = decoder.feed_raw(frame.stamp_ns / 1e9, frame.arbitration_id, frame.data)
                if sample is not None:
                    samples.append(sample)
    assert attachments[0].name == "vehicle.yaml" and b"sim-tractor-trailer" in attachments[0].data
    # The J1939 frames decode back to the true (level, straight) poses within noise; yaw = the offset.
    assert len(samples) >= 2 * 20
    assert max(abs(s.roll_deg) for s in samples) < 0.05
    assert max(abs(s.pitch_deg) for s in samples) < 0.05
    for address in (0x80, 0x81):
        yaws = [s.yaw_deg for s in samples if s.source_address == address]
        assert max(abs(wrap_deg(y - yaws[0])) for y in yaws) < 0.5


def test_scenario_imu_noise_matches_configuration() -> None:
    scenario = Scenario(
        ScenarioConfig("hill", SIM, "still", duration_s=60.0, fps=1.0, site="table_4_3", seed=5)
    )
    samples = scenario.imu_samples()
    truth = {
        "tractor": scenario.pose_at_ns(scenario.stamp_ns(0)).tractor_rpy_deg,
        "trailer": scenario.pose_at_ns(scenario.stamp_ns(0)).trailer_rpy_deg,
    }
    for body in ("tractor", "trailer"):
        rolls = np.array([s.roll_deg for s in samples if s.frame_id == body]) - truth[body][0]
        pitches = np.array([s.pitch_deg for s in samples if s.frame_id == body]) - truth[body][1]
        assert len(rolls) >= 1190  # 20 Hz for 60 s
        for residual in (rolls, pitches):
            assert abs(residual.mean()) < 0.002
            assert residual.std() == pytest.approx(TABLE_3_1_ROLL_PITCH_SIGMA_DEG, rel=0.15)


def _small_wheel_loader() -> VehicleConfig:
    """The wheel loader with its cameras as rendered at SMALL_SIZE (what the BEV renderer must know)."""
    cameras = tuple(scaled_camera(cam, *SMALL_SIZE) for cam in WHEEL_LOADER.cameras)
    return WHEEL_LOADER.model_copy(update={"cameras": cameras})


def test_wheel_loader_scenario_is_deterministic_and_its_cameras_see_ground_below_the_horizon() -> None:
    def render() -> list[dict[str, np.ndarray]]:
        scenario = Scenario(
            ScenarioConfig(
                "parking", WHEEL_LOADER, "straight", duration_s=0.2, fps=5, size=SMALL_SIZE, seed=1
            )
        )
        frames = [(frame.pose, frame.images) for frame in scenario.frames()]
        scenario.close()
        return frames

    first, second = render(), render()
    assert len(first) == 2
    for (pose, images), (_, again) in zip(first, second, strict=True):
        assert set(images) == {cam.id for cam in WHEEL_LOADER.cameras}
        for cam in _small_wheel_loader().cameras:
            image = images[cam.id]
            assert image.shape == (SMALL_SIZE[1], SMALL_SIZE[0], 3)
            assert np.array_equal(image, again[cam.id])
            # Each pixel's ray in the world: well below the horizon the camera must see ground.
            model = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height, cam.fov_deg)
            cols, rows = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
            rays_in_camera, valid = model.unproject(np.stack([cols, rows], -1).astype(np.float64))
            T_world_from_body = (
                pose.T_world_from_tractor if cam.body == "tractor" else pose.T_world_from_trailer
            )
            T_world_from_camera = T_world_from_body @ cam.T_body_from_camera
            rays_in_world = rays_in_camera @ T_world_from_camera[:3, :3].T
            down = valid & (rays_in_world[..., 2] < -math.sin(math.radians(30.0)))
            up = valid & (rays_in_world[..., 2] > math.sin(math.radians(20.0)))
            sky = np.all(image == np.array(SKY_BGR, np.uint8), axis=-1)
            assert down.mean() > 0.1, cam.id
            assert sky[down].mean() < 0.01, (cam.id, sky[down].mean())
            # The test tells sky from ground: what looks well above the horizon is mostly sky.
            if up.sum() > 100:
                assert sky[up].mean() > 0.5, (cam.id, sky[up].mean())


def test_wheel_loader_ground_truth_bev_matches_renderer_on_flat_world() -> None:
    vehicle = _small_wheel_loader()
    _, pose, truth, mask, image, valid = _flat_parking_truth_and_render(vehicle)
    # Within a few metres of a camera the small fisheyes still resolve the ground's colour patches;
    # compare there, blurred to the cameras' resolution, on ground both cover.
    grid = vehicle.bev
    rows, cols = np.mgrid[0 : grid.height, 0 : grid.width]
    T_bev_from_pix = np.linalg.inv(grid.T_pix_from_bev)
    bev_xy = np.stack([cols, rows, np.ones_like(cols)], -1) @ T_bev_from_pix[:2].T
    cameras_xy = [(pose.T_bev_from(cam.body) @ cam.T_body_from_camera)[:2, 3] for cam in vehicle.cameras]
    near = np.min([np.hypot(*(bev_xy - xy).transpose(2, 0, 1)) for xy in cameras_xy], axis=0) < NEAR_CAMERA_M
    both = near & (mask > 0) & (valid > 0)
    blur = lambda im: cv2.GaussianBlur(bev_quality._grey(im), (0, 0), COMPARE_BLUR_PX)  # noqa: E731
    diff = np.abs(blur(image) - blur(truth))[both]
    assert diff.size > 10_000
    assert float(np.median(diff)) < MEDIAN_GREY_DIFF_MAX, float(np.median(diff))
    # Against a BEV of the wrong place (the truth shifted by 1 m) the same comparison fails.
    shift_px = round(1.0 / grid.m_per_px)
    shifted = np.abs(blur(image)[:, shift_px:] - blur(truth)[:, :-shift_px])[both[:, shift_px:]]
    assert float(np.median(shifted)) > WRONG_PLACE_RATIO_MIN * float(np.median(diff)), float(
        np.median(shifted)
    )


def test_wheel_loader_mcap_carries_fisheye_calibration(tmp_path: Path) -> None:
    out = tmp_path / "wl.mcap"
    rc = main(["sim", "render", "parking", "--vehicle", str(WHEEL_LOADER_YAML), "--duration", "0",
               "--size", f"{SMALL_SIZE[0]}x{SMALL_SIZE[1]}", "--out", str(out)])  # fmt: skip
    assert rc == 0
    with out.open("rb") as stream:
        messages = list(make_reader(stream).iter_messages())
    calibrations = _calibrations(messages)
    assert set(calibrations) == {cam.id for cam in WHEEL_LOADER.cameras}
    images = {
        msg.frame_id
        for schema, _, message in messages
        if schema.name == "foxglove.CompressedImage"
        and (msg := codec.decode(schema.name, message.data)).format == "jpeg"
    }
    rng = np.random.default_rng(3)
    for cam in _small_wheel_loader().cameras:
        [(_, msg)] = calibrations[cam.id]
        assert msg.distortion_model == "kannala_brandt"
        _assert_calibration_is(msg, cam)
        assert msg.frame_id in images  # the images name the same optical frame
        # OpenCV with the message's K and D projects as hitchview.geometry does with the config's.
        points = rng.uniform((-3.0, -2.0, 0.5), (3.0, 2.0, 4.0), (50, 3))
        K, D = np.reshape(msg.K, (3, 3)), np.array(msg.D)
        opencv_px, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        ours_px, ok = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height).project(
            points
        )
        assert ok.all()
        np.testing.assert_allclose(opencv_px.reshape(-1, 2), ours_px, atol=1e-6)
