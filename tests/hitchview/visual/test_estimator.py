"""The estimator on the simulator's frames: accuracy, confidence, exit conditions, settings."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from hitchview.config.vehicle import load_vehicle
from hitchview.errors import ConfigError, HitchviewError
from hitchview.geometry.rotations import rpy_deg_from_matrix
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.testing import run_command
from hitchview.visual.estimator import VisualEstimator, VisualEstimatorSettings
from hitchview.visual.features import FeatureKind, detect, make_detector, norm_of

FRAME_TIMES_S = (0.0, 1.0, 2.0, 3.0, 9.0)
# SIFT on the same frames: within this of the truth when confident (the default ORB is held to
# 0.7 deg above).
OTHER_FEATURES_TOLERANCE_DEG = 1.0


@pytest.fixture(scope="module")
def sim_frames() -> list[tuple[int, float, dict[str, np.ndarray]]]:
    """(stamp_ns, true articulation yaw, side-camera images) of the sim tractor-trailer articulating."""
    vehicle = load_vehicle("sim-tractor-trailer")
    scenario = Scenario(
        ScenarioConfig(world="parking", vehicle=vehicle, manoeuvre="articulate", duration_s=10.0, seed=3)
    )
    cameras = ("cam2", "cam3", "cam5", "cam6")
    out = []
    try:
        for t_s in FRAME_TIMES_S:
            stamp_ns = scenario.config.start_stamp_ns + round(t_s * 1e9)
            pose = scenario.pose_at_ns(stamp_ns)
            images = scenario.raycaster.render(pose)
            out.append(
                (
                    stamp_ns,
                    rpy_deg_from_matrix(pose.R_tractor_from_trailer)[2],
                    {c: images[c] for c in cameras},
                )
            )
    finally:
        scenario.close()
    return out


def test_estimates_the_articulation_of_simulated_frames(sim_frames) -> None:
    estimator = VisualEstimator(load_vehicle("sim-tractor-trailer"))
    for stamp_ns, truth_deg, images in sim_frames:
        estimate = estimator.estimate(images, stamp_ns)
        assert estimate.confident, estimate.summary()
        assert estimate.stamp_ns == stamp_ns
        assert estimate.rpy_deg[2] == pytest.approx(truth_deg, abs=0.7)
        assert 0.0 < estimate.confidence <= 1.0
        assert estimate.covariance_rad2 is not None
        # Yaw only: the yaw variance is the estimate's, roll / pitch are declared unobserved.
        assert math.degrees(math.sqrt(estimate.covariance_rad2[2, 2])) == pytest.approx(
            estimate.sigma_yaw_deg
        )
        assert estimate.covariance_rad2[0, 0] > 100 * estimate.covariance_rad2[2, 2]
        measurement = estimate.measurement()
        assert measurement is not None and measurement.stamp_ns == stamp_ns
        assert any(report.used for report in estimate.pairs)


def _has_akaze() -> bool:
    return hasattr(cv2, "AKAZE_create") or hasattr(getattr(cv2, "xfeatures2d", None), "AKAZE_create")


@pytest.mark.parametrize("features", ["sift"])
def test_the_other_feature_kinds_estimate_too(sim_frames, features: FeatureKind) -> None:
    estimator = VisualEstimator(
        load_vehicle("sim-tractor-trailer"), VisualEstimatorSettings(features=features)
    )
    confident = 0
    for stamp_ns, truth_deg, images in sim_frames:
        estimate = estimator.estimate(images, stamp_ns)
        if estimate.confident:
            confident += 1
            assert estimate.rpy_deg[2] == pytest.approx(truth_deg, abs=OTHER_FEATURES_TOLERANCE_DEG)
    assert (
        confident >= len(sim_frames) // 2
    )  # fewer confident than ORB on these small frames: measured, not tuned


@pytest.mark.skipif(not _has_akaze(), reason="this OpenCV build has no AKAZE (opencv-contrib has it)")
def test_akaze_is_selectable_in_a_build_that_has_it() -> None:
    detector = make_detector("akaze", max_features=500)
    rng = np.random.default_rng(0)
    textured = cv2.GaussianBlur((rng.random((240, 320)) * 255).astype(np.uint8), (5, 5), 1.5)
    features = detect(detector, textured, None)
    assert len(features.points_px) > 50 and features.descriptors.dtype == np.uint8  # binary: Hamming
    assert norm_of("akaze") == cv2.NORM_HAMMING


@pytest.mark.skipif(_has_akaze(), reason="this OpenCV build has AKAZE")
def test_akaze_without_it_in_this_opencv_names_the_build_that_has_it() -> None:
    with pytest.raises(ConfigError, match="opencv-contrib-python-headless"):
        VisualEstimator(load_vehicle("sim-tractor-trailer"), VisualEstimatorSettings(features="akaze"))


def test_one_side_missing_still_estimates_from_the_other(sim_frames) -> None:
    stamp_ns, truth_deg, images = sim_frames[1]
    estimator = VisualEstimator(load_vehicle("sim-tractor-trailer"))
    right_only = {cam: images[cam] for cam in ("cam2", "cam3")}
    estimate = estimator.estimate(right_only, stamp_ns)
    summary = estimate.summary()
    assert summary["pairs"]["left"]["used"] is False
    assert "no image from" in summary["pairs"]["left"]["reason"]
    assert estimate.confident and estimate.rpy_deg[2] == pytest.approx(truth_deg, abs=0.7)


def test_featureless_images_are_declined_not_guessed() -> None:
    vehicle = load_vehicle("sim-tractor-trailer")
    rng = np.random.default_rng(0)
    # Faint sensor noise on an even grey: nothing to match.
    images = {
        cam: np.clip(128 + rng.normal(0, 2, (480, 480)), 0, 255).astype(np.uint8)
        for cam in ("cam2", "cam3", "cam5", "cam6")
    }
    estimate = VisualEstimator(vehicle).estimate(images, 0)
    assert not estimate.confident
    assert estimate.measurement() is None or estimate.confidence < 0.05


def test_images_of_the_wrong_size_are_reported_per_pair() -> None:
    vehicle = load_vehicle("sim-tractor-trailer")
    images = {cam: np.zeros((100, 130), np.uint8) for cam in ("cam2", "cam3")}
    estimate = VisualEstimator(vehicle).estimate(images, 0)
    assert not estimate.confident
    assert "image size" in estimate.summary()["pairs"]["right"]["reason"]


def test_decode_scale_is_coarser_for_the_finely_sampling_wheel_loader() -> None:
    wheel_loader = VisualEstimator(load_vehicle("wheel-loader"))
    sim = VisualEstimator(load_vehicle("sim-tractor-trailer"))
    assert all(sim.decode_scale(cam) == 1 for cam in sim.camera_ids)
    assert all(wheel_loader.decode_scale(cam) >= 2 for cam in wheel_loader.camera_ids)
    forced = VisualEstimator(load_vehicle("wheel-loader"), VisualEstimatorSettings(decode_scale=1))
    assert forced.decode_scale("cam2") == 1


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("method", "magic", "visual method"),
        ("features", "brief", "visual features"),
        ("decode_scale", 3, "decode_scale"),
    ],
)
def test_bad_settings_name_the_field(field: str, value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        VisualEstimatorSettings(**{field: value})


def test_vehicle_without_pairs_is_a_clear_error() -> None:
    vehicle = load_vehicle("sim-tractor-trailer").model_copy(update={"visual_pairs": ()})
    with pytest.raises(HitchviewError, match="visual_pairs"):
        VisualEstimator(vehicle)


def test_visual_estimate_command_prints_the_documented_json(sim_frames, tmp_path: Path, capsys) -> None:
    _, truth_deg, images = sim_frames[2]
    args = ["visual", "estimate", "sim-tractor-trailer", "--json"]
    for cam, image in images.items():
        path = tmp_path / f"{cam}.png"
        cv2.imwrite(str(path), image)
        args += ["--image", f"{cam}={path}"]
    assert run_command(args) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(out) >= {"yaw_deg", "pitch_deg", "roll_deg", "confident", "confidence", "pairs"}
    assert set(out["pairs"]) == {"right", "left"}
    assert set(out["pairs"]["right"]) >= {"yaw_deg", "inliers", "matches", "used"}
    assert out["confident"] and out["yaw_deg"] == pytest.approx(truth_deg, abs=0.7)


def test_visual_estimate_command_rejects_a_corrupt_image(tmp_path: Path) -> None:
    bad = tmp_path / "cam2.jpg"
    bad.write_bytes(b"\xff\xd8\xff not really a jpeg")
    with pytest.raises(HitchviewError, match=r"--image cam2=.*cam2\.jpg: .*no JPEG"):
        run_command(["visual", "estimate", "sim-tractor-trailer", "--image", f"cam2={bad}"])
