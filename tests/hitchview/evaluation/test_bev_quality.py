"""The bench's mark search: predicted by its own geometry, measuring where the rendered BEV shows a mark.

Synthetic "rendered" BEVs are the ground truth moved by a known amount (a shift, or an affine about a
point as a wrong plane gives to first order): the search must report exactly that displacement,
not the prediction's, and call a mark it cannot see unfound. The geometry (ray-plane landing,
region choice) is checked against hand-computed cases and, end to end, against the renderer.
"""

from __future__ import annotations

import math
from functools import cache

import cv2
import numpy as np
import pytest

from hitchview.bev.poses import GroundPlane, planes_for_mode
from hitchview.bev.renderer import BAND_LABEL, BevRenderer, BevSettings
from hitchview.bev.seams import Seam
from hitchview.core.poses import BodyPoses
from hitchview.evaluation import bev_quality
from hitchview.evaluation.bev_quality import MarkPrediction, ViewCamera
from hitchview.geometry.camera import make_camera
from hitchview.geometry.transforms import make_transform
from hitchview.sim.motion import pose_on_terrain, start_state
from hitchview.sim.raycast import VehicleRaycaster, ground_truth_bev
from hitchview.sim.worlds import make_world
from hitchview.testing import load_shipped

SIM = load_shipped("sim")
M_PER_PX = SIM.bev.m_per_px
CM_PER_PX = 100.0 * M_PER_PX
# A shift inside the predicted search window (0.3 m = 12 px) that is no multiple of anything.
SHIFT_PX = (7, -5)
# A wrong plane's distortion to first order: stretch and shear about a point near the vehicle.
A_RENDERED_FROM_TRUE = np.array([[1.25, 0.2], [-0.1, 0.85]])
ABOUT_M = (-4.0, 0.5)


@cache
def _parking_truth() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground truth BEV, mask and candidate marks (px) at the parking world's start."""
    world = make_world("parking", 0)
    pose = pose_on_terrain(world, SIM, start_state(SIM, world.sites["start"]))
    truth, mask = ground_truth_bev(world, SIM, pose)
    marks = bev_quality.mark_pixels(world, SIM, pose)
    return truth, mask, marks[bev_quality.candidate_marks(mask, marks)]


def _predictions(landing_px: np.ndarray, jacobian_px: np.ndarray) -> list[list[MarkPrediction]]:
    return [[MarkPrediction(0, landing, jacobian_px)] for landing in landing_px]


def test_a_shifted_bev_is_measured_as_its_shift_even_where_the_prediction_says_otherwise() -> None:
    truth, mask, marks = _parking_truth()
    shifted = np.roll(truth, SHIFT_PX[::-1], axis=(0, 1))
    valid = np.full(mask.shape, 255, np.uint8)
    expected_cm = math.hypot(*SHIFT_PX) * CM_PER_PX
    # Predicted right and predicted "no displacement": both measure the shift the image has.
    for landing in (marks + np.array(SHIFT_PX), marks):
        errors = bev_quality.mark_errors_cm(
            shifted, valid, truth, mask, marks, M_PER_PX, _predictions(landing, np.eye(2))
        )
        found = np.isfinite(errors)
        assert errors.size == len(marks) > 50 and found.mean() > 0.95
        np.testing.assert_allclose(errors[found], expected_cm, atol=0.3 * CM_PER_PX)


def test_find_marks_searches_a_published_bev_blind_and_reads_its_coverage_from_the_image() -> None:
    world = make_world("parking", 0)
    pose = pose_on_terrain(world, SIM, start_state(SIM, world.sites["start"]))
    truth, mask, marks = _parking_truth()
    # As the stack publishes it: shifted, and black where "no camera" covered the ground (left half).
    shifted = np.roll(truth, SHIFT_PX[::-1], axis=(0, 1))
    shifted[:, : shifted.shape[1] // 2] = 0
    covered = bev_quality.covered_pixels(shifted)
    assert covered[:, : shifted.shape[1] // 2].max() == 0 and covered[mask > 0].mean() > 0.4
    result = bev_quality.find_marks(world, SIM, pose, shifted, truth, mask)
    assert result.candidates == len(marks)
    right = marks[:, 0] > shifted.shape[1] // 2 + bev_quality.BLIND_SEARCH_HALF_M / M_PER_PX
    assert right.sum() <= result.found < len(marks)  # the uncovered half's marks are not found
    np.testing.assert_allclose(np.median(result.errors_cm), math.hypot(*SHIFT_PX) * CM_PER_PX, atol=CM_PER_PX)


def test_a_bev_on_a_wrong_plane_is_measured_with_the_displacement_it_has() -> None:
    truth, mask, marks = _parking_truth()
    about_px = bev_quality.bev_px(SIM.bev.T_pix_from_bev, np.array(ABOUT_M))
    A = A_RENDERED_FROM_TRUE
    # rendered(q) = truth(about + A^-1 (q - about)): the mark at X is shown at about + A (X - about).
    A_inv = np.linalg.inv(A)
    M = np.hstack([A_inv, (about_px - A_inv @ about_px)[:, None]])
    size = mask.shape[::-1]
    warped = cv2.warpAffine(truth, M, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    valid = cv2.warpAffine(np.full(mask.shape, 255, np.uint8), M, size, flags=cv2.WARP_INVERSE_MAP)
    landing = about_px + (marks - about_px) @ A.T
    expected_cm = np.linalg.norm(landing - marks, axis=1) * CM_PER_PX
    errors = bev_quality.mark_errors_cm(warped, valid, truth, mask, marks, M_PER_PX, _predictions(landing, A))
    h, w = mask.shape
    inside = (landing[:, 0] > 30) & (landing[:, 0] < w - 30) & (landing[:, 1] > 30) & (landing[:, 1] < h - 30)
    found = np.isfinite(errors)
    assert inside.sum() > 50 and found[inside].mean() > 0.95
    # Displacements of metres, measured to a third of a pixel.
    assert expected_cm[inside].max() > 100.0
    np.testing.assert_allclose(errors[found], expected_cm[found], atol=0.35 * CM_PER_PX)


def test_unseen_or_mispredicted_marks_are_unfound_not_small_errors() -> None:
    truth, mask, marks = _parking_truth()
    valid = np.full(mask.shape, 255, np.uint8)
    # Nothing shown: every candidate unfound.
    blank = bev_quality.mark_errors_cm(
        truth, np.zeros_like(valid), truth, mask, marks, M_PER_PX, _predictions(marks, np.eye(2))
    )
    assert blank.size == len(marks) and not np.isfinite(blank).any()
    # No camera shows it in this mode: unfound.
    none = bev_quality.mark_errors_cm(truth, valid, truth, mask, marks, M_PER_PX, [[] for _ in marks])
    assert not np.isfinite(none).any()
    # Shown 0.75 m away (between the 1.5 m grid of marks), predicted in place: beyond the window.
    far = np.roll(truth, 30, axis=1)
    errors = bev_quality.mark_errors_cm(
        far, valid, truth, mask, marks, M_PER_PX, _predictions(marks, np.eye(2))
    )
    assert np.isfinite(errors).mean() < 0.05


def _level_camera(height_m: float) -> ViewCamera:
    """A 90 degree pinhole at (0, 0, height) looking straight down, image x along bev -y."""
    cam = SIM.cameras[0]
    model = make_camera("pinhole", [[100.0, 0, 200], [0, 100.0, 200], [0, 0, 1]], [], 400, 400, None)
    # Optical z down (-z bev), x right = -y bev, y down = -x bev.
    R_bev_from_optical = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    return ViewCamera(make_transform(R_bev_from_optical, np.array([0.0, 0.0, height_m])), cam.body, model)


def test_landing_on_a_plane_below_a_raised_mark_pushes_it_away_from_the_camera() -> None:
    height_m, mark_above_m = 2.0, 0.5
    level = GroundPlane(np.zeros(3), np.array([0.0, 0.0, 1.0]), "tractor")
    camera = _level_camera(height_m)
    mark = np.array([[1.0, 0.6, mark_above_m]])
    landed = bev_quality.land_on_plane(camera.T_bev_from_camera[:3, 3], mark, level)
    # Similar triangles: the ray reaches the plane at height / (height - h) of the mark's distance.
    np.testing.assert_allclose(landed[0], [*(mark[0, :2] * height_m / (height_m - mark_above_m)), 0.0])
    # A plane above the camera is never met looking down.
    high = GroundPlane(np.array([0.0, 0.0, 3.0]), np.array([0.0, 0.0, 1.0]), "tractor")
    assert np.isnan(bev_quality.land_on_plane(camera.T_bev_from_camera[:3, 3], mark, high)).all()

    # The same through predict_marks, on a terrain at that height: landing and Jacobian.
    T_pix_from_bev = SIM.bev.T_pix_from_bev
    labels = np.full((SIM.bev.height, SIM.bev.width), 1, np.uint8)
    sees = np.ones((1, 1), bool)

    def raised(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.full(np.shape(x), mark_above_m)

    (prediction,) = bev_quality.predict_marks(
        mark, [camera], sees, {"tractor": level}, labels, [], T_pix_from_bev, raised
    )[0]
    scale = height_m / (height_m - mark_above_m)
    np.testing.assert_allclose(prediction.landing_px, bev_quality.bev_px(T_pix_from_bev, landed[:, :2])[0])
    np.testing.assert_allclose(prediction.jacobian_px, scale * np.eye(2), atol=1e-9)
    # Another camera's region at the landing point: not shown by this one; a blend zone with its
    # seam's cameras: shown; a blend zone of two others: not.
    assert bev_quality.predict_marks(
        mark, [camera], sees, {"tractor": level}, labels * 2, [], T_pix_from_bev, raised
    ) == [[]]
    band = np.full_like(labels, BAND_LABEL)
    ours = Seam(0, 1, np.zeros(2), np.array([1.0, 0.0]))
    theirs = Seam(2, 3, np.zeros(2), np.array([1.0, 0.0]))
    for seams, shown in (([ours], 1), ([theirs], 0)):
        result = bev_quality.predict_marks(
            mark, [camera], sees, {"tractor": level}, band, seams, T_pix_from_bev, raised
        )
        assert len(result[0]) == shown


@pytest.fixture(scope="module")
def hill_table() -> dict[str, object]:
    """The hill world's table site (planar terrain under each body, bodies tilted 4-6 deg apart)."""
    world = make_world("hill", 0)
    pose = pose_on_terrain(world, SIM, start_state(SIM, world.sites["table_4_3"]))
    raycaster = VehicleRaycaster(world, SIM)
    images = raycaster.render(pose)
    raycaster.close()
    return {"world": world, "pose": pose, "images": images}


def test_end_to_end_flat_misplaces_trailer_marks_as_the_geometry_says_and_tilted_does_not(
    hill_table: dict[str, object],
) -> None:
    world, pose, images = hill_table["world"], hill_table["pose"], hill_table["images"]
    truth, mask = ground_truth_bev(world, SIM, pose)  # type: ignore[arg-type]
    points = bev_quality.mark_points_in_bev(world, SIM, pose)  # type: ignore[arg-type]
    marks = bev_quality.bev_px(SIM.bev.T_pix_from_bev, points[:, :2])
    keep = bev_quality.candidate_marks(mask, marks)
    points, marks = points[keep], marks[keep]
    cameras = bev_quality.view_cameras(SIM, pose)  # type: ignore[arg-type]
    sees = np.array([bev_quality.in_view(c, points) for c in cameras])
    height = bev_quality.terrain_height_in_bev(world, pose)  # type: ignore[arg-type]
    poses = BodyPoses.from_imu_rpy_deg(SIM, pose.tractor_rpy_deg, pose.trailer_rpy_deg)  # type: ignore[attr-defined]
    renderer = BevRenderer(SIM, BevSettings(gain_compensation=False, draw_vehicle=False))
    trailer_cameras = {k for k, c in enumerate(cameras) if c.body == "trailer"}
    medians = {}
    for mode in ("flat", "tilted"):
        frame = renderer.render(images, poses, mode)  # type: ignore[arg-type]
        planes = planes_for_mode(poses, mode, math.radians(renderer.settings.auto_tilt_threshold_deg))
        predictions = bev_quality.predict_marks(
            points, cameras, sees, planes, frame.labels, frame.seams, SIM.bev.T_pix_from_bev, height
        )
        errors = bev_quality.mark_errors_cm(
            frame.image, frame.valid, truth, mask, marks, M_PER_PX, predictions
        )
        on_trailer = np.array([any(p.camera_index in trailer_cameras for p in ps) for ps in predictions])
        found = np.isfinite(errors)
        assert on_trailer.sum() > 20 and found[on_trailer].mean() > 0.9
        predicted_cm = (
            np.array(
                [
                    min(np.linalg.norm(p.landing_px - x) for p in ps) if ps else np.nan
                    for ps, x in zip(predictions, marks, strict=True)
                ]
            )
            * CM_PER_PX
        )
        # The renderer puts the marks where the bench's own geometry says (to a few cm)...
        both = found & on_trailer
        assert np.median(np.abs(errors[both] - predicted_cm[both])) < 3.0
        medians[mode] = float(np.median(errors[both]))
    # ... which for flat is the wrong plane: decimetres off; tilted: within two pixels.
    assert medians["flat"] > 10.0 and medians["tilted"] < 5.0, medians
