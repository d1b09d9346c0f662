"""Cameras that fail: missing, stale or blind cameras' ground filled from the others; decode scales."""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest

from hitchview import testing
from hitchview.bev.renderer import BAND_LABEL, NS_PER_MS, BevRenderer, BevSettings
from hitchview.core.poses import BodyPoses
from hitchview.core.vocabulary import DECODE_SCALES
from hitchview.geometry.transforms import invert, transform_points

CASE = "table_4_3_hill"  # articulated, both bodies tilted, the trailer relative to the tractor
# Ground a camera sees at least this far inside its image counts as seen (the renderer's tables
# stop a few pixels short of an image's edge and a lens's field of view) ...
SEEN_MARGIN_PX = 4.0
# ... and BEV pixels this far (px) from where the seen ground ends are compared, both ways.
EDGE_BAND_PX = 6
MIN_FILLED_FRACTION = 0.998
NEAR_M = 7.0
BODY_CAMERAS = {"tractor": ("cam1", "cam2", "cam6"), "trailer": ("cam3", "cam4", "cam5")}
VEHICLES = ("sim", "wheel-loader")


def level(index: int) -> int:
    """Each camera's uniform grey, so that every BEV pixel tells which camera it came from."""
    return 30 + 30 * index


@functools.cache
def seen_by(vehicle_name: str, camera_id: str, margin_px: float) -> np.ndarray:
    """Where the camera sees its own body's ground in CASE (projected through its lens model)."""
    vehicle = testing.load_shipped(vehicle_name)
    bodies = testing.true_body_transforms(vehicle, *testing.SEED_ORIENTATIONS_DEG[CASE])
    return testing.ground_seen_by(vehicle, [camera_id], bodies, margin_px)


def render_with(vehicle_name: str, camera_ids: tuple[str, ...], **settings: object):
    vehicle = testing.load_shipped(vehicle_name)
    images = {
        cam.id: np.full((cam.height, cam.width, 3), level(k), np.uint8)
        for k, cam in enumerate(vehicle.cameras)
        if cam.id in camera_ids
    }
    renderer = BevRenderer(vehicle, BevSettings(gain_compensation=False, draw_vehicle=False, **settings))
    poses = BodyPoses.from_imu_rpy_deg(vehicle, *testing.SEED_ORIENTATIONS_DEG[CASE])
    return vehicle, renderer.render(images, poses)


def check_filled(vehicle_name: str, camera_ids: tuple[str, ...], within: np.ndarray | None = None):
    """Ground a present camera sees is filled, from a present camera; ground none sees stays black."""
    _, frame = render_with(vehicle_name, camera_ids)
    kernel = np.ones((2 * EDGE_BAND_PX + 1,) * 2, np.uint8)
    seen = np.zeros(frame.valid.shape, bool)
    seen_loose = np.zeros(frame.valid.shape, bool)
    for camera_id in camera_ids:
        seen |= seen_by(vehicle_name, camera_id, SEEN_MARGIN_PX)
        seen_loose |= seen_by(vehicle_name, camera_id, 0.0)
    inner = cv2.erode(seen.astype(np.uint8), kernel) > 0
    if within is not None:
        inner &= within
    unseen = cv2.dilate(seen_loose.astype(np.uint8), kernel) == 0
    valid = frame.valid > 0
    assert inner.sum() > 100_000
    assert valid[inner].mean() >= MIN_FILLED_FRACTION
    assert unseen.any() and not frame.image[unseen].any() and not valid[unseen].any()
    # Every pixel outside the blend zones shows the grey of the present camera it is labelled with.
    ids = frame.camera_ids
    present_labels = [ids.index(c) + 1 for c in camera_ids]
    single = valid & (frame.labels != BAND_LABEL)
    assert np.isin(frame.labels[single], present_labels).all()
    levels = np.zeros(256, np.uint8)
    levels[1 : len(ids) + 1] = [level(k) for k in range(len(ids))]
    expected = levels[frame.labels]
    assert (frame.image[..., 0][single] == expected[single]).mean() > 0.999
    return frame


@pytest.mark.parametrize("missing", ["cam1", "cam2", "cam3", "cam4", "cam5", "cam6"])
@pytest.mark.parametrize("vehicle_name", VEHICLES)
def test_a_missing_cameras_ground_is_filled_from_the_others(vehicle_name: str, missing: str) -> None:
    vehicle = testing.load_shipped(vehicle_name)
    present = tuple(cam.id for cam in vehicle.cameras if cam.id != missing)
    frame = check_filled(vehicle_name, present)
    assert frame.missing == (missing,) and frame.status[missing] == "missing"
    assert all(frame.status[c] == "present" for c in present)
    # Blend zones adapt: no seam has the missing camera on either side.
    index = frame.camera_ids.index(missing)
    assert len(frame.seams) == 5 and all(index not in (s.left_index, s.right_index) for s in frame.seams)


def near_outline(vehicle_name: str, distance_m: float) -> np.ndarray:
    """BEV pixels within distance_m of either body's outline in CASE."""
    vehicle = testing.load_shipped(vehicle_name)
    bodies = testing.true_body_transforms(vehicle, *testing.SEED_ORIENTATIONS_DEG[CASE])
    outline = np.zeros((vehicle.bev.height, vehicle.bev.width), np.uint8)
    for body, T_bev_from_body in bodies.items():
        fp = getattr(vehicle.bodies, body).footprint
        corners = np.array(
            [
                [fp.x_max_m, fp.y_max_m, 0],
                [fp.x_max_m, fp.y_min_m, 0],
                [fp.x_min_m, fp.y_min_m, 0],
                [fp.x_min_m, fp.y_max_m, 0],
            ],
            float,
        )
        xy1 = np.c_[transform_points(T_bev_from_body, corners)[:, :2], np.ones(4)]
        px = (vehicle.bev.T_pix_from_bev @ xy1.T).T[:, :2]
        cv2.fillConvexPoly(outline, np.round(px).astype(np.int32), 255)
    distance_px = cv2.distanceTransform(cv2.bitwise_not(outline), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return distance_px <= distance_m / vehicle.bev.m_per_px


@pytest.mark.parametrize("body", ["tractor", "trailer"])
@pytest.mark.parametrize("vehicle_name", VEHICLES)
def test_one_bodys_cameras_alone_show_all_the_ground_they_see_within_7_m(
    vehicle_name: str, body: str
) -> None:
    frame = check_filled(vehicle_name, BODY_CAMERAS[body], within=near_outline(vehicle_name, NEAR_M))
    assert len(frame.missing) == 3 and len(frame.seams) == 3


def test_two_cameras_and_one_camera_alone_fill_what_they_see() -> None:
    check_filled("wheel-loader", ("cam1", "cam4"))
    frame = check_filled("wheel-loader", ("cam2",))
    assert frame.seams == []


def test_stale_frames_count_as_missing() -> None:
    vehicle = testing.load_shipped("sim")
    images = {cam.id: np.full((cam.height, cam.width, 3), 100, np.uint8) for cam in vehicle.cameras}
    poses = BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 10.0))
    newest_ns = 1_700_000_000_000_000_000
    stamps = {cam.id: newest_ns for cam in vehicle.cameras}
    stamps["cam4"] = newest_ns - 150 * NS_PER_MS
    stamps["cam2"] = newest_ns - 250 * NS_PER_MS
    renderer = BevRenderer(vehicle, BevSettings(gain_compensation=False))
    frame = renderer.render(images, poses, stamps_ns=stamps)
    assert frame.status["cam2"] == "stale" and frame.status["cam4"] == "present"
    assert frame.missing == ("cam2",)
    index = frame.camera_ids.index("cam2")
    assert not (frame.labels == index + 1).any()
    assert all(index not in (s.left_index, s.right_index) for s in frame.seams)
    # The age is a setting; a camera without a stamp is not judged by it.
    strict = BevRenderer(vehicle, BevSettings(max_age_ms=100.0)).render(
        images, poses, stamps_ns={k: v for k, v in stamps.items() if k != "cam2"}
    )
    assert strict.status["cam4"] == "stale" and strict.status["cam2"] == "present"
    absent = BevRenderer(vehicle).render({k: v for k, v in images.items() if k != "cam1"}, poses)
    assert absent.status["cam1"] == "missing" and absent.missing == ("cam1",)


def test_the_fallback_plan_is_made_when_the_set_of_cameras_changes() -> None:
    vehicle = testing.load_shipped("sim")
    images = {cam.id: np.full((cam.height, cam.width, 3), 100, np.uint8) for cam in vehicle.cameras}
    without = {k: v for k, v in images.items() if k != "cam3"}
    renderer = BevRenderer(vehicle)
    built = []
    for k, frame_images in enumerate([images, images, without, without, without, images]):
        renderer.render(frame_images, BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 5.0 * k)))
        built.append(renderer.camera_sets_built)
    assert built == [1, 1, 2, 2, 2, 3]
    # Each camera's view of its own plane, from which the fallback cells come, is made once.
    coverage = [s.coverage for s in renderer._cameras]
    renderer.render(without, BodyPoses.from_imu_rpy_deg(vehicle, (1, 0, 0), (0, 0, -20.0)))
    assert all(s.coverage is c for s, c in zip(renderer._cameras, coverage, strict=True))


def test_unseen_ground_is_outlined() -> None:
    vehicle = testing.load_shipped("sim")
    images = {cam.id: np.full((cam.height, cam.width, 3), 100, np.uint8) for cam in vehicle.cameras}
    poses = BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 0))
    plain = BevRenderer(vehicle, BevSettings(draw_vehicle=False, gain_compensation=False)).render(
        images, poses
    )
    drawn = BevRenderer(vehicle, BevSettings(gain_compensation=False)).render(images, poses)
    unseen = plain.valid == 0
    # The outline lies on the border of the unseen ground, drawn in its own colour.
    from hitchview.bev.renderer import UNSEEN_BGR

    marked = np.all(drawn.image == UNSEEN_BGR, axis=-1)
    assert marked.sum() > 500
    border = cv2.dilate(unseen.astype(np.uint8), np.ones((17, 17), np.uint8)) > 0
    border &= cv2.dilate((~unseen).astype(np.uint8), np.ones((17, 17), np.uint8)) > 0
    assert border[marked].mean() > 0.95


# --- decode scales -----------------------------------------------------------------------------------


def finest_px_per_cell(vehicle_name: str, camera_id: str, scale: int, near_field_m: float) -> float:
    """Over the camera's near-field region (its seam-bounded region with the vehicle straight and
    level), the smallest image px per BEV cell in any direction at 1/scale, by central
    differences through the scaled camera model."""
    vehicle = testing.load_shipped(vehicle_name)
    renderer = BevRenderer(vehicle)
    cam = vehicle.camera(camera_id)
    index = renderer.camera_ids.index(camera_id)
    straight = testing.true_body_transforms(vehicle, (0, 0, 0), (0, 0, 0))
    poses = BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 0))
    _, regions_xy = renderer._regions(tuple(renderer._ring), renderer.camera_poses(poses))
    region = np.zeros((vehicle.bev.height, vehicle.bev.width), np.uint8)
    region_px = (vehicle.bev.T_pix_from_bev @ np.c_[regions_xy[index], np.ones(4)].T).T[:, :2]
    cv2.fillConvexPoly(region, np.round(region_px).astype(np.int32), 255)
    mask = (region > 0) & near_outline_straight(vehicle_name, near_field_m)
    rows, cols = np.nonzero(mask[::3, ::3])
    T_bev_from_pix = np.linalg.inv(vehicle.bev.T_pix_from_bev)
    px = np.stack([cols * 3.0, rows * 3.0, np.ones(len(rows))])
    model = renderer._cameras[index].model.scaled(1.0 / scale)
    T_camera_from_bev = invert(straight[cam.body] @ cam.T_body_from_camera)

    def project(dc: float, dr: float) -> tuple[np.ndarray, np.ndarray]:
        xy = (T_bev_from_pix @ (px + np.array([[dc], [dr], [0.0]])))[:2].T
        points = np.c_[xy, np.zeros(len(xy))]
        return model.project(transform_points(T_camera_from_bev, points), inside_image_only=True)

    (uc0, ok0), (uc1, ok1), (ur0, ok2), (ur1, ok3) = (
        project(-0.5, 0),
        project(0.5, 0),
        project(0, -0.5),
        project(0, 0.5),
    )
    ok = ok0 & ok1 & ok2 & ok3
    J = np.stack([uc1 - uc0, ur1 - ur0], axis=-1)[ok]
    return float(np.linalg.svd(J, compute_uv=False)[:, -1].min())


def near_outline_straight(vehicle_name: str, distance_m: float) -> np.ndarray:
    vehicle = testing.load_shipped(vehicle_name)
    bodies = testing.true_body_transforms(vehicle, (0, 0, 0), (0, 0, 0))
    outline = np.zeros((vehicle.bev.height, vehicle.bev.width), np.uint8)
    for body, T_bev_from_body in bodies.items():
        fp = getattr(vehicle.bodies, body).footprint
        x = [fp.x_max_m, fp.x_max_m, fp.x_min_m, fp.x_min_m]
        y = [fp.y_max_m, fp.y_min_m, fp.y_min_m, fp.y_max_m]
        xy = transform_points(T_bev_from_body, np.c_[x, y, np.zeros(4)])[:, :2]
        px = (vehicle.bev.T_pix_from_bev @ np.c_[xy, np.ones(4)].T).T[:, :2]
        cv2.fillConvexPoly(outline, np.round(px).astype(np.int32), 255)
    distance_px = cv2.distanceTransform(cv2.bitwise_not(outline), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return distance_px <= distance_m / vehicle.bev.m_per_px


# Tolerance of the independent check: central vs forward differences, sampling every 3 vs 4 px.
PX_PER_CELL_TOLERANCE = 0.1


@pytest.mark.parametrize(("vehicle_name", "near_field_m"), [("wheel-loader", 3.0), ("wheel-loader", 1.0)])
def test_the_decode_scale_is_the_coarsest_that_samples_the_near_field_finely_enough(
    vehicle_name: str, near_field_m: float
) -> None:
    renderer = BevRenderer(testing.load_shipped(vehicle_name), BevSettings(near_field_m=near_field_m))
    scales = renderer.decode_scales
    for camera_id, scale in scales.items():
        assert scale in DECODE_SCALES
        # At the chosen scale the near field gets at least one image pixel per cell ...
        if scale > 1:
            assert (
                finest_px_per_cell(vehicle_name, camera_id, scale, near_field_m)
                >= 1.0 - PX_PER_CELL_TOLERANCE
            )
        # ... and at the next coarser one it would not.
        if scale < DECODE_SCALES[-1]:
            assert (
                finest_px_per_cell(vehicle_name, camera_id, 2 * scale, near_field_m)
                < 1.0 + PX_PER_CELL_TOLERANCE
            )
    if near_field_m == 3.0:
        assert set(scales.values()) == {1}
    else:
        assert set(scales.values()) == {1, 2}
    # Worked out once, whatever is rendered.
    renderer.render({}, BodyPoses.from_imu_rpy_deg(renderer.vehicle, (0, 0, 0), (0, 0, 10.0)))
    assert renderer.decode_scales == scales and renderer.decode_scale_computations == 1


def test_a_setting_forces_the_decode_scale_and_frames_come_at_any_scale() -> None:
    vehicle = testing.load_shipped("wheel-loader")
    forced = BevRenderer(vehicle, BevSettings(decode_scale=1, near_field_m=0.5))
    assert set(forced.decode_scales.values()) == {1}
    renderer = BevRenderer(vehicle, BevSettings(gain_compensation=False, draw_vehicle=False))
    poses = BodyPoses.from_imu_rpy_deg(vehicle, (0, 0, 0), (0, 0, 10.0))
    images = {}
    for k, cam in enumerate(vehicle.cameras):
        scale = DECODE_SCALES[k % len(DECODE_SCALES)]
        images[cam.id] = np.full((cam.height // scale, cam.width // scale, 3), 100, np.uint8)
    frame = renderer.render(images, poses)
    assert frame.missing == () and frame.scales == {
        cam.id: DECODE_SCALES[k % len(DECODE_SCALES)] for k, cam in enumerate(vehicle.cameras)
    }
    assert (frame.valid > 0).mean() > 0.9 and np.median(frame.image[frame.valid > 0]) == 100
    odd = dict(images, cam1=np.zeros((1080 // 3, 1920 // 3, 3), np.uint8))
    assert renderer.render(odd, poses).status["cam1"] == "missing"


def test_new_settings_are_validated() -> None:
    with pytest.raises(ValueError, match="max_age_ms"):
        BevSettings(max_age_ms=0.0)
    with pytest.raises(ValueError, match="near_field_m"):
        BevSettings(near_field_m=-1.0)
    with pytest.raises(ValueError, match="decode_scale"):
        BevSettings(decode_scale=3)
