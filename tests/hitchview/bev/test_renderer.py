"""BEV accuracy against ray-cast ground truth, the seed's homography chain, seams, gaps and gains."""

from __future__ import annotations

import functools
import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from hitchview import testing
from hitchview.adapters.images import decode_image, encode_jpeg, encode_png
from hitchview.bev.baseline import SeedBevRenderer, homography_bev_from_image
from hitchview.bev.lut import STRIP_ROWS_PX, Roi, compute_lut
from hitchview.bev.poses import planes_for_mode
from hitchview.bev.renderer import BAND_LABEL, BevRenderer, BevSettings
from hitchview.bev.seams import band_polygon
from hitchview.core.poses import BodyPoses
from hitchview.errors import HitchviewError
from hitchview.geometry.camera import make_camera

# A marker counts as visible when its owning camera shows it on at least this many pixels.
MIN_MARKER_PIXELS = 20
MATCH_RADIUS_M = 0.3
TRAILER_CAMERAS = ("cam3", "cam4", "cam5")
# (vehicle, supersampling, marker radius m, median cm, p90 cm) from the targets.
TARGETS = {"wheel-loader": (1, 0.15, 1.0, 3.0), "sim": (2, 0.2, 3.0, 12.0)}
MIN_FOUND_FRACTION = 0.85
JPEG_QUALITY = 90
# A near field this small lets the decode-scale rule choose 1/2 for most of the wheel loader's cameras.
COARSE_NEAR_FIELD_M = 1.0


@functools.cache
def scene_images(vehicle_name: str, case: str) -> tuple[dict, dict]:
    """Ray-cast images of every camera seeing markers on its own body's plane (cached per case)."""
    vehicle = testing.load_shipped(vehicle_name)
    supersample, radius_m, _, _ = TARGETS[vehicle_name]
    bodies = testing.true_body_transforms(vehicle, *testing.SEED_ORIENTATIONS_DEG[case])
    scene = testing.marker_grid(vehicle, spacing_m=1.5, radius_m=radius_m, margin_m=0.5)
    casts = {
        cam.id: testing.raycast_plane_image(vehicle, cam.id, bodies[cam.body], scene, supersample)
        for cam in vehicle.cameras
    }
    return casts, {"scene": scene, "vehicle": vehicle}


def marker_errors(
    vehicle_name: str, case: str, mode: str, settings: BevSettings | None = None, jpeg: bool = False
) -> dict[str, np.ndarray]:
    """Marker errors of a render; with jpeg, of the ray-cast frames JPEG-encoded (quality
    JPEG_QUALITY) and decoded at the renderer's decode scales."""
    casts, info = scene_images(vehicle_name, case)
    vehicle, scene = info["vehicle"], info["scene"]
    renderer = BevRenderer(vehicle, settings or BevSettings(gain_compensation=False, draw_vehicle=False))
    poses = BodyPoses.from_imu_rpy_deg(vehicle, *testing.SEED_ORIENTATIONS_DEG[case])
    images = {k: v.image for k, v in casts.items()}
    if jpeg:
        scales = renderer.decode_scales
        images = {k: decode_image(encode_jpeg(v, JPEG_QUALITY), scales[k]) for k, v in images.items()}
    frame = renderer.render(images, poses, mode)
    score = testing.score_markers(
        frame,
        scene,
        vehicle.bev.m_per_px,
        MATCH_RADIUS_M,
        {cam_id: cast.marker_pixels for cam_id, cast in casts.items()},
        MIN_MARKER_PIXELS,
    )
    on_trailer = np.isin(score.owner_labels, [frame.camera_ids.index(c) + 1 for c in TRAILER_CAMERAS])
    return {"error_cm": score.error_cm, "matched": score.matched, "on_trailer": on_trailer}


@pytest.mark.parametrize("case", list(testing.SEED_ORIENTATIONS_DEG))
@pytest.mark.parametrize("vehicle_name", list(TARGETS))
def test_tilted_markers_land_where_they_must(vehicle_name: str, case: str) -> None:
    _, _, median_cm, p90_cm = TARGETS[vehicle_name]
    result = marker_errors(vehicle_name, case, "tilted")
    matched = result["matched"]
    assert matched.size >= 20, "too few visible markers for a meaningful test"
    assert matched.mean() >= MIN_FOUND_FRACTION
    errors = result["error_cm"][matched]
    assert np.median(errors) <= median_cm
    assert np.percentile(errors, 90) <= p90_cm


@pytest.mark.parametrize("near_field_m", [BevSettings().near_field_m, COARSE_NEAR_FIELD_M])
@pytest.mark.parametrize("case", list(testing.SEED_ORIENTATIONS_DEG))
@pytest.mark.parametrize("vehicle_name", list(TARGETS))
def test_tilted_markers_land_where_they_must_from_jpeg_at_the_chosen_decode_scales(
    vehicle_name: str, case: str, near_field_m: float
) -> None:
    """The accuracy targets hold for JPEG frames decoded at the scales the rule chooses: by
    default, and with a near field so small that it chooses coarser ones."""
    _, _, median_cm, p90_cm = TARGETS[vehicle_name]
    settings = BevSettings(gain_compensation=False, draw_vehicle=False, near_field_m=near_field_m)
    result = marker_errors(vehicle_name, case, "tilted", settings, jpeg=True)
    matched = result["matched"]
    assert matched.size >= 20, "too few visible markers for a meaningful test"
    assert matched.mean() >= MIN_FOUND_FRACTION
    errors = result["error_cm"][matched]
    assert np.median(errors) <= median_cm
    assert np.percentile(errors, 90) <= p90_cm


@pytest.mark.parametrize("vehicle_name", list(TARGETS))
def test_flat_plane_is_at_least_twice_as_wrong_on_the_trailer_on_the_hill(vehicle_name: str) -> None:
    tilted = marker_errors(vehicle_name, "table_4_3_hill", "tilted")
    flat = marker_errors(vehicle_name, "table_4_3_hill", "flat")

    def trailer_median(result: dict) -> float:
        # An unmatched marker (pushed beyond the match radius) counts as the match radius.
        errors = np.where(result["matched"], result["error_cm"], MATCH_RADIUS_M * 100.0)
        return float(np.median(errors[result["on_trailer"]]))

    assert trailer_median(flat) >= 2.0 * trailer_median(tilted)


@pytest.mark.parametrize("cam_id", ["cam1", "cam3", "cam4"])
def test_lookup_table_equals_seed_homography_chain_for_pinhole(cam_id: str) -> None:
    vehicle = testing.load_shipped("sim")
    poses = BodyPoses.from_imu_rpy_deg(vehicle, *testing.SEED_ORIENTATIONS_DEG["table_4_3_hill"])
    planes = planes_for_mode(poses, "tilted", 0.0)
    cam = vehicle.camera(cam_id)
    model = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height)
    T_bev_from_camera = poses.T_bev_from(cam.body) @ cam.T_body_from_camera
    grid = vehicle.bev
    lut = compute_lut(
        model,
        T_bev_from_camera,
        planes[cam.body],
        grid.T_pix_from_bev,
        Roi(0, 0, grid.width, grid.height),
        step_px=BevSettings().lut_step_px,
        tolerance_px=0.05,
    )
    H_bev_from_image = homography_bev_from_image(
        cam.K_matrix,
        T_bev_from_camera,
        planes[cam.body],
        grid.T_pix_from_bev,
    )
    rows, cols = np.nonzero(lut.valid())
    assert rows.size > 50_000
    image_h = np.linalg.inv(H_bev_from_image) @ np.stack([cols, rows, np.ones_like(cols)]).astype(np.float64)
    expected = (image_h[:2] / image_h[2]).T
    assert np.max(np.linalg.norm(lut.map_px[rows, cols] - expected, axis=1)) <= 0.05


def test_no_inverted_projection_behind_the_camera() -> None:
    """BEV pixels behind a pinhole camera stay empty (the seed's Fig. 4.3b shows them mirrored)."""
    vehicle = testing.load_shipped("sim")
    poses = BodyPoses.from_imu_rpy_deg(vehicle, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    cam = vehicle.camera("cam1")
    model = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height)
    grid = vehicle.bev
    plane = planes_for_mode(poses, "flat", 0.0)["tractor"]
    lut = compute_lut(
        model, cam.T_body_from_camera, plane, grid.T_pix_from_bev, Roi(0, 0, grid.width, grid.height), 8
    )
    valid = lut.valid() > 0
    T_bev_from_pix = np.linalg.inv(grid.T_pix_from_bev)
    rows, cols = np.mgrid[0 : grid.height, 0 : grid.width]
    x = T_bev_from_pix[0, 0] * cols + T_bev_from_pix[0, 1] * rows + T_bev_from_pix[0, 2]
    y = T_bev_from_pix[1, 0] * cols + T_bev_from_pix[1, 1] * rows + T_bev_from_pix[1, 2]
    points = np.stack([x, y, np.zeros_like(x)], axis=-1)
    R, t = cam.T_body_from_camera[:3, :3], cam.T_body_from_camera[:3, 3]
    z_in_camera = (points - t) @ R[:, 2]
    behind = z_in_camera <= 0.0
    assert behind.sum() > 100_000 and valid.sum() > 100_000
    assert not (valid & behind).any()
    # The seed's chain maps some of those pixels anyway (a homography cannot tell front from back).
    H = homography_bev_from_image(cam.K_matrix, cam.T_body_from_camera, plane, grid.T_pix_from_bev)
    behind_px = grid.T_pix_from_bev @ [cam.position_m[0] - 3.0, 0.0, 1.0]
    image_h = np.linalg.inv(H) @ behind_px
    u, v = image_h[:2] / image_h[2]
    assert 0 <= u < cam.width and 0 <= v < cam.height  # mirrored into the image


@pytest.mark.parametrize("mode", ["flat", "tilted"])
@pytest.mark.parametrize("vehicle_name", ["sim", "wheel-loader"])
def test_pixels_no_camera_sees_stay_black(vehicle_name: str, mode: str) -> None:
    """Beyond a lens's field of view, behind a camera or off its image, the BEV stays empty."""
    vehicle = testing.load_shipped(vehicle_name)
    renderer = BevRenderer(vehicle, BevSettings(draw_vehicle=False, gain_compensation=False))
    images = {cam.id: np.full((cam.height, cam.width, 3), 200, np.uint8) for cam in vehicle.cameras}
    poses = BodyPoses.from_imu_rpy_deg(vehicle, *testing.SEED_ORIENTATIONS_DEG["table_4_3_hill"])
    frame = renderer.render(images, poses, mode)
    unseen = frame.valid == 0
    assert unseen.any() and (~unseen).mean() > 0.5
    assert not frame.image[unseen].any()
    # Seen pixels show the cameras' grey, up to interpolation with the black beyond an image.
    assert np.median(frame.image[~unseen]) == 200


def test_missing_and_wrong_size_cameras_are_reported_and_the_others_fill_their_ground() -> None:
    casts, info = scene_images("sim", "table_4_1_flat")
    vehicle = info["vehicle"]
    renderer = BevRenderer(vehicle)
    images = {k: v.image for k, v in casts.items()}
    poses = BodyPoses.from_imu_rpy_deg(vehicle, *testing.SEED_ORIENTATIONS_DEG["table_4_1_flat"])
    everyone = renderer.render(images, poses)
    images["cam4"] = None
    images["cam2"] = np.zeros((10, 10, 3), np.uint8)
    del images["cam6"]
    frame = renderer.render(images, poses)
    assert set(frame.missing) == {"cam2", "cam4", "cam6"}
    assert {c for c, status in frame.status.items() if status == "missing"} == {"cam2", "cam4", "cam6"}
    # cam4's ground (issue 11: it stayed black): the trailer's side cameras show what they see of it.
    rear_region = everyone.labels == frame.camera_ids.index("cam4") + 1
    assert rear_region.sum() > 1000 and frame.valid[rear_region].mean() > 0.05
    assert not (frame.labels == frame.camera_ids.index("cam4") + 1).any()
    front_region = frame.labels == frame.camera_ids.index("cam1") + 1
    assert frame.valid[front_region].mean() > 0.5
    empty = renderer.render({}, poses)
    assert len(empty.missing) == 6 and not empty.valid.any()


def test_seams_follow_the_articulation() -> None:
    vehicle = testing.load_shipped("sim")
    renderer = BevRenderer(vehicle)
    images: dict = {}

    def right_seam_direction(yaw_deg: float) -> np.ndarray:
        frame = renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, yaw_deg)))
        ids = frame.camera_ids
        seam = next(
            s for s in frame.seams if {s.left_index, s.right_index} == {ids.index("cam2"), ids.index("cam3")}
        )
        return seam.direction_xy

    straight, turned = right_seam_direction(0.0), right_seam_direction(30.0)
    np.testing.assert_allclose(straight, [0.0, -1.0], atol=1e-9)
    # The mean of the two side cameras' axes: half the articulation.
    angle_deg = math.degrees(math.atan2(turned[1], turned[0]) - math.atan2(straight[1], straight[0]))
    assert angle_deg == pytest.approx(15.0, abs=1e-6)


def test_trailer_articulation_does_not_recompute_tractor_tables() -> None:
    """flat: trailer cameras on the tractor's plane recompute on articulation, tractor ones never."""
    casts, info = scene_images("sim", "table_4_1_flat")
    vehicle = info["vehicle"]
    renderer = BevRenderer(vehicle, BevSettings(plane_mode="flat"))
    images = {k: v.image for k, v in casts.items()}
    renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 10.0)))
    before = {s.config.id: s.recomputed for s in renderer._cameras}
    renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 10.5)))
    after = {s.config.id: s.recomputed for s in renderer._cameras}
    assert after["cam1"] == before["cam1"] and after["cam2"] == before["cam2"]
    assert after["cam4"] == before["cam4"] + 1
    # Below the threshold nothing is recomputed.
    small = BevSettings().recompute_threshold_deg / 2
    renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 10.5 + small)))
    assert {s.config.id: s.recomputed for s in renderer._cameras} == after


def test_remap_tables_are_reused_below_the_threshold_and_for_unmoved_cameras() -> None:
    """tilted: a frame rebuilds only the remap tables of cameras whose pose or strips changed."""
    casts, info = scene_images("sim", "table_4_1_flat")
    vehicle = info["vehicle"]
    renderer = BevRenderer(vehicle, BevSettings(plane_mode="tilted"))
    images = {k: v.image for k, v in casts.items()}

    def built() -> dict[str, int]:
        return {s.config.id: s.maps_built for s in renderer._cameras}

    first = renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (1, 2, 0), (0, 0, 10.0)))
    start = built()
    assert all(n == 1 for n in start.values())
    # Below the threshold (IMU noise on a standing vehicle) every table is reused; the seams move by
    # a hundredth of a pixel, so the picture stays all but the same.
    small = BevSettings().recompute_threshold_deg / 4
    again = renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (1, 2, 0), (0, 0, 10.0 + small)))
    assert built() == start
    changed = np.abs(again.image.astype(int) - first.image.astype(int)).max(axis=2) > 2
    assert changed.mean() < 1e-3
    # An articulation moves the trailer's cameras and the seams beside them, not the front camera.
    renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (1, 2, 0), (0, 0, 14.0)))
    after = built()
    assert after["cam1"] == start["cam1"]
    assert all(after[c] == start[c] + 1 for c in ("cam3", "cam4", "cam5"))
    # A tractor tilt moves the tractor's cameras (the bev frame is level: not the trailer's).
    renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (2, 2, 0), (0, 0, 14.0)))
    assert all(built()[c] == after[c] + 1 for c in ("cam1", "cam2", "cam6"))


def test_worker_threads_do_not_change_the_picture() -> None:
    """The same frames, byte for byte, from one worker or several (jobs own disjoint output rows)."""
    casts, info = scene_images("sim", "table_4_3_hill")
    vehicle = info["vehicle"]
    images = {k: v.image for k, v in casts.items()}
    images["cam2"] = cv2.convertScaleAbs(images["cam2"], alpha=1.3)
    frames = {}
    for workers in (1, 2, 3):
        with BevRenderer(vehicle, BevSettings(worker_threads=workers)) as renderer:
            for rpy in ((1, 2, 0), (2, 1, 0), (0, 3, 0)):
                frame = renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, rpy, (0, 0, 20.0)))
            frames[workers] = frame
    for workers in (2, 3):
        assert np.array_equal(frames[workers].image, frames[1].image)
        assert np.array_equal(frames[workers].valid, frames[1].valid)
    assert frames[1].valid.mean() > 0.5


def test_row_blocks_do_not_change_the_picture() -> None:
    """Blocks of any height give the same frames, up to the fixed-point rounding of each block's
    own table warp: tables sit on the grid's lattice whatever the block."""
    casts, info = scene_images("sim", "table_4_3_hill")
    vehicle = info["vehicle"]
    images = {k: v.image for k, v in casts.items()}
    poses = BodyPoses.from_imu_rpy_deg(vehicle, (1, 2, 0), (0, 0, 20.0))
    frames = {}
    for block_rows_px in (STRIP_ROWS_PX, 256, 1024):
        settings = BevSettings(block_rows_px=block_rows_px, gain_compensation=False)
        with BevRenderer(vehicle, settings) as renderer:
            frames[block_rows_px] = renderer.render(images, poses)
    for block_rows_px in (STRIP_ROWS_PX, 1024):
        assert np.array_equal(frames[block_rows_px].valid, frames[256].valid)
        assert np.array_equal(frames[block_rows_px].labels, frames[256].labels)
        difference = np.abs(frames[block_rows_px].image.astype(int) - frames[256].image).max(axis=2)
        assert (difference > 0).mean() < 1e-3 and np.percentile(difference[difference > 0], 50) <= 4
    assert (frames[256].labels == BAND_LABEL).sum() > 10_000


def test_own_plane_tables_are_computed_once() -> None:
    """tilted: every camera on its own body's plane keeps one fixed table, whatever the motion."""
    casts, info = scene_images("sim", "table_4_1_flat")
    vehicle = info["vehicle"]
    renderer = BevRenderer(vehicle, BevSettings(plane_mode="tilted"))
    images = {k: v.image for k, v in casts.items()}
    renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (1, 2, 0), (0, 0, 10.0)))
    tables = {s.config.id: s.plane_table for s in renderer._cameras}
    assert all(table is not None for table in tables.values())
    for rpy in ((3, -1, 0), (0, 4, 0)):
        renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, rpy, (2, 1, -25.0)))
    assert all(s.plane_table is tables[s.config.id] for s in renderer._cameras)
    assert all(s.recomputed == 0 for s in renderer._cameras)


def test_plane_table_path_equals_exact_tables() -> None:
    """The plane table warped affinely per frame gives what one remap through the exact table gives."""
    vehicle = testing.load_shipped("wheel-loader")
    renderer = BevRenderer(vehicle)
    poses = BodyPoses.from_imu_rpy_deg(vehicle, *testing.SEED_ORIENTATIONS_DEG["table_4_3_hill"])
    planes = planes_for_mode(poses, "tilted", 0.0)
    grid = vehicle.bev
    full = Roi(0, 0, grid.width, grid.height)
    strips = [(slice(r, min(r + 32, grid.height)), slice(0, grid.width)) for r in range(0, grid.height, 32)]
    for index in (1, 3):  # a tractor and a trailer camera
        cam = vehicle.cameras[index]
        # Smooth content, so that what differs is geometry, not the second interpolation's blur.
        v, u = np.mgrid[0 : cam.height, 0 : cam.width]
        pattern = 128 + 60 * np.sin(u / 40.0) + 60 * np.cos(v / 55.0)
        image = cv2.cvtColor(np.clip(pattern, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        T_bev_from_camera = poses.T_bev_from(cam.body) @ cam.T_body_from_camera
        model = renderer._cameras[index].model
        exact = compute_lut(model, T_bev_from_camera, planes[cam.body], grid.T_pix_from_bev, full, 1)
        expected = cv2.remap(image, exact.map_px, None, cv2.INTER_LINEAR)
        table = renderer._plane_table(index)
        A = table.affine_from_bev_pixels(
            poses.T_bev_from(cam.body), planes[cam.body], renderer.T_bev_from_pix
        )
        maps = table.strip_maps(A, full, strips, renderer.settings.map_step_px)
        out = np.empty((grid.height, grid.width, 3), np.uint8)
        maps.remap(image, out)
        valid = maps.valid
        # Compare away from the edge of the view: there unseen table cells reach up to a map step
        # (plus a pixel of the plane table's own mask) into it.
        rim_px = renderer.settings.map_step_px + 1
        inner = cv2.erode(exact.valid(), np.ones((2 * rim_px + 1, 2 * rim_px + 1), np.uint8)) > 0
        assert inner.sum() > 100_000
        assert (valid[inner] > 0).mean() > 0.999
        difference = np.abs(out[inner].astype(int) - expected[inner].astype(int))
        assert difference.mean() < 1.0 and np.percentile(difference, 99) <= 3


def test_gain_compensation_evens_out_brightness_between_cameras() -> None:
    casts, info = scene_images("sim", "table_4_1_flat")
    vehicle = info["vehicle"]
    images = {k: v.image for k, v in casts.items()}
    images["cam1"] = cv2.convertScaleAbs(images["cam1"], alpha=1.4)
    poses = BodyPoses.from_imu_rpy_deg(vehicle, *testing.SEED_ORIENTATIONS_DEG["table_4_1_flat"])
    on = BevRenderer(vehicle, BevSettings(gain_compensation=True))
    for _ in range(10):
        frame = on.render(images, poses)
    off = BevRenderer(vehicle, BevSettings(gain_compensation=False)).render(images, poses)
    assert frame.gains["cam1"].mean() < 0.9
    assert 0.9 < frame.gains["cam4"].mean() < 1.1

    def step_at_seams(f) -> float:
        ids = f.camera_ids
        cam1 = (f.labels == ids.index("cam1") + 1) & (f.valid > 0)
        cam2 = (f.labels == ids.index("cam2") + 1) & (f.valid > 0)
        grey = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY).astype(float)
        return abs(np.median(grey[cam1]) - np.median(grey[cam2]))

    assert step_at_seams(frame) < 0.5 * step_at_seams(off)


def test_feather_blending_only_inside_blend_zones() -> None:
    vehicle = testing.load_shipped("sim")
    renderer = BevRenderer(vehicle, BevSettings(gain_compensation=False, draw_vehicle=False))
    images = {
        cam.id: np.full((cam.height, cam.width, 3), 40 * (k + 1), np.uint8)
        for k, cam in enumerate(vehicle.cameras)
    }
    frame = renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 0)))
    levels = {40 * (k + 1) for k in range(6)}
    outside = (frame.labels != BAND_LABEL) & (frame.valid > 0)
    # Outside the zones every pixel is one camera's (up to the image edges' interpolation).
    assert np.isin(frame.image[outside][:, 0], list(levels)).mean() > 0.99
    inside = (frame.labels == BAND_LABEL) & (frame.valid > 0)
    assert len(set(np.unique(frame.image[inside][:, 0])) - levels) > 10  # mixtures


def test_blend_zones_adapt_to_a_missing_camera() -> None:
    """Without the front camera the seams pair the cameras present: its neighbours blend (the
    wheel loader's: their fisheyes see ahead)."""
    vehicle = testing.load_shipped("wheel-loader")
    settings = BevSettings(gain_compensation=False, draw_vehicle=False)
    renderer = BevRenderer(vehicle, settings)
    images = {
        cam.id: np.full((cam.height, cam.width, 3), 40 * (k + 1), np.uint8)
        for k, cam in enumerate(vehicle.cameras)
    }
    del images[vehicle.cameras[0].id]
    frame = renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 0)))
    assert all(0 not in (seam.left_index, seam.right_index) for seam in frame.seams)
    left, right = frame.camera_ids.index("cam6"), frame.camera_ids.index("cam2")
    seam = next(s for s in frame.seams if (s.left_index, s.right_index) == (left, right))
    poly = band_polygon(seam, settings.blend_width_m)
    poly_px = poly @ frame.T_pix_from_bev[:2, :2].T + frame.T_pix_from_bev[:2, 2]
    zone = np.zeros(frame.valid.shape, np.uint8)
    cv2.fillConvexPoly(zone, np.round(poly_px).astype(np.int32), 255)
    inside = (cv2.erode(zone, np.ones((5, 5), np.uint8)) > 0) & (frame.valid > 0)
    assert inside.sum() > 500
    # Pixels of the zone mix the two neighbours' levels (or show one where only it sees).
    levels = frame.image[inside][:, 0].astype(int)
    low, high = sorted((40 * (left + 1), 40 * (right + 1)))
    assert levels.min() >= low - 1 and levels.max() <= high + 1
    assert len(np.unique(levels)) > 10


def test_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="plane_mode"):
        BevSettings(plane_mode="curved")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="lut_step_px"):
        BevSettings(lut_step_px=0)
    for rows_px in (0, 100):
        expected = f"block_rows_px: expected a positive multiple of {STRIP_ROWS_PX}"
        with pytest.raises(ValueError, match=expected):
            BevSettings(block_rows_px=rows_px)


def test_seed_baseline_renders_the_same_scene() -> None:
    casts, info = scene_images("sim", "table_4_1_flat")
    vehicle = info["vehicle"]
    poses = BodyPoses.from_imu_rpy_deg(vehicle, *testing.SEED_ORIENTATIONS_DEG["table_4_1_flat"])
    image = SeedBevRenderer(vehicle).render({k: v.image for k, v in casts.items()}, poses)
    assert image.shape == (vehicle.bev.height, vehicle.bev.width, 3)
    # Its markers land on the same grid, dimmed by the mirrored projections its blending mixes in.
    scene = info["scene"]
    distance = np.linalg.norm(scene.markers_xy - [-2.5, 0.0], axis=1)
    near = scene.markers_xy[(distance > 3.0) & (distance < 6.0)]
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(int)

    def sample(xy: np.ndarray) -> np.ndarray:
        px = (vehicle.bev.T_pix_from_bev @ np.c_[xy, np.ones(len(xy))].T)[:2]
        return grey[np.rint(px[1]).astype(int), np.rint(px[0]).astype(int)]

    between = sample(near + 0.5 * scene.spacing_m)
    assert (sample(near) > between).mean() > 0.7


def test_render_cli_writes_png_and_grid_json(tmp_path: Path) -> None:
    casts, info = scene_images("sim", "table_4_1_flat")
    args = [sys.executable, "-m", "hitchview.cli", "render", str(testing.SIM_VEHICLE)]
    for cam_id in ("cam1", "cam2"):
        path = tmp_path / f"{cam_id}.png"
        cv2.imwrite(str(path), casts[cam_id].image)
        args += ["--image", f"{cam_id}={path}"]
    out = tmp_path / "bev.png"
    args += [
        "--tractor-rpy",
        "0",
        "0",
        "0",
        "--trailer-rpy",
        "0",
        "0",
        "20",
        "--plane",
        "auto",
        "--out",
        str(out),
    ]
    subprocess.run(args, check=True, capture_output=True)
    meta = json.loads(out.with_suffix(".json").read_text())
    grid = info["vehicle"].bev
    assert meta["frame"] == "bev" and meta["width"] == grid.width and meta["m_per_px"] == grid.m_per_px
    np.testing.assert_allclose(meta["T_pix_from_bev"], grid.T_pix_from_bev)
    assert cv2.imread(str(out)).shape == (grid.height, grid.width, 3)
    bad = subprocess.run(
        [*args[:5], "--image", "cam9=x.png", *args[-12:]], capture_output=True, text=True, check=False
    )
    assert bad.returncode != 0 and "cam9" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_render_cli_takes_jpeg_and_png_at_any_decode_scale(tmp_path: Path) -> None:
    casts, _ = scene_images("sim", "table_4_1_flat")
    args = ["render", str(testing.SIM_VEHICLE)]
    (tmp_path / "cam1.jpg").write_bytes(encode_jpeg(casts["cam1"].image, JPEG_QUALITY))
    half = cv2.resize(casts["cam2"].image, (240, 240), interpolation=cv2.INTER_AREA)
    (tmp_path / "cam2.png").write_bytes(encode_png(half))
    args += ["--image", f"cam1={tmp_path / 'cam1.jpg'}", "--image", f"cam2={tmp_path / 'cam2.png'}"]
    out = tmp_path / "bev.png"
    poses = ["--tractor-rpy", "0", "0", "0", "--trailer-rpy", "0", "0", "0"]
    assert testing.run_command([*args, *poses, "--out", str(out)]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["scales"] == {"cam1": 1, "cam2": 2}
    assert meta["status"]["cam1"] == "present" and meta["status"]["cam4"] == "missing"
    (tmp_path / "odd.png").write_bytes(encode_png(np.zeros((100, 100, 3), np.uint8)))
    (tmp_path / "junk.jpg").write_bytes(b"not an image")
    for bad, expected in (("odd.png", "expected 480x480"), ("junk.jpg", "not an image file")):
        with pytest.raises(HitchviewError, match=expected):
            testing.run_command([*args[:2], "--image", f"cam1={tmp_path / bad}", *poses, "--out", str(out)])
