"""The articulation filter: hand-computed Kalman steps, SO(3) composition, late measurements, start-up
and status."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from hitchview.core.samples import ImuSample, VisualMeasurement
from hitchview.core.vocabulary import NS_PER_S
from hitchview.fusion.filter import (
    DIM_X,
    H_IMU,
    H_VIS,
    TABLE_3_3_SIGMA_DEG,
    ArticulationFilter,
    FusionConfig,
    imu_measurement_noise,
    imu_relative_measurement_deg,
    process_noise,
    relative_rpy_deg,
    transition_matrix,
    visual_measurement_noise,
    visual_sigma_deg,
)
from hitchview.geometry.rotations import angle_between, matrix_from_rpy_deg, rot_z, rpy_deg_from_matrix

T0_NS = 1_700_000_000 * NS_PER_S
DT_NS = 50_000_000  # 20 Hz


def _sample(stamp_ns: int, body: str, R_world_from_body: np.ndarray) -> ImuSample:
    roll, pitch, yaw = rpy_deg_from_matrix(R_world_from_body)
    return ImuSample(stamp_ns, body, 0x80 if body == "tractor" else 0x81, roll, pitch, yaw)


def _feed_pair(
    fusion: ArticulationFilter,
    stamp_ns: int,
    R_world_from_tractor: np.ndarray,
    R_tractor_from_trailer: np.ndarray,
    trailer_reference_yaw_deg: float = 0.0,
):
    """Both IMUs at stamp_ns; the trailer IMU's yaw reference is rotated by trailer_reference_yaw_deg."""
    R_trailer_world = (
        rot_z(math.radians(trailer_reference_yaw_deg)) @ R_world_from_tractor @ R_tractor_from_trailer
    )
    fusion.process_imu(_sample(stamp_ns, "tractor", R_world_from_tractor))
    return fusion.process_imu(_sample(stamp_ns, "trailer", R_trailer_world))


# ---- equations -----------------------------------------------------------------------------------------
def test_transition_matrix_and_one_predict_by_hand() -> None:
    cfg = FusionConfig(roll_pitch_stiffness_per_s2=0.5, roll_pitch_damping_per_s=2.0, yaw_damping_per_s=0.2)
    dt = 0.05
    F = transition_matrix(dt, cfg)
    x0 = np.array([1.0, 2.0, 3.0, 0.5, -0.5, 1.0, 0.2])
    # Eq. 3.17-3.19 with stiffness / damping per second times dt:
    expected = [
        1.0 + dt * 0.5,  # roll
        2.0 + dt * -0.5,  # pitch
        3.0 + dt * 1.0,  # yaw
        (1 - 2.0 * dt) * 0.5 - 0.5 * dt * 1.0,  # roll rate = 0.425
        (1 - 2.0 * dt) * -0.5 - 0.5 * dt * 2.0,  # pitch rate = -0.5
        (1 - 0.2 * dt) * 1.0,  # yaw rate = 0.99
        0.2,  # bias
    ]
    kf = KalmanFilter(dim_x=DIM_X, dim_z=3)
    kf.x = x0.reshape(DIM_X, 1).copy()
    kf.P = np.eye(DIM_X)
    Q = process_noise(dt, cfg)
    kf.predict(F=F, Q=Q)
    np.testing.assert_allclose(kf.x[:, 0], expected, atol=1e-12)
    np.testing.assert_allclose(expected[3:6], [0.425, -0.5, 0.99], atol=1e-12)
    # P = F I F' + Q: roll variance 1 + dt^2 + q_angle; roll / roll-rate covariance -s dt + dt (1 - d dt).
    q_angle = cfg.angle_noise_deg_per_sqrt_s**2 * dt
    assert kf.P[0, 0] == pytest.approx(1.0 + dt**2 + q_angle)
    assert kf.P[0, 3] == pytest.approx(-0.5 * dt + dt * (1 - 2.0 * dt))
    assert kf.P[6, 6] == pytest.approx(1.0 + cfg.bias_noise_deg_per_sqrt_s**2 * dt)
    assert F[5, 2] == 0.0 and F[5, 5] == pytest.approx(0.99)  # no yaw spring (eq. 3.18, yaw)


def test_one_imu_update_by_hand_joseph_form() -> None:
    r = np.array(TABLE_3_3_SIGMA_DEG) ** 2
    R = imu_measurement_noise(FusionConfig())
    np.testing.assert_allclose(np.diag(R), r)
    kf = KalmanFilter(dim_x=DIM_X, dim_z=3)
    kf.x = np.zeros((DIM_X, 1))
    kf.P = np.eye(DIM_X)
    z = np.array([[0.1], [0.2], [0.3]])
    kf.update(z, R=R, H=H_IMU)
    # P0 = I: S = diag(1 + r0, 1 + r1, 2 + r2) (the yaw row sees yaw + bias); K = P H' S^-1.
    s_yaw = 2.0 + r[2]
    K = np.zeros((DIM_X, 3))
    K[0, 0], K[1, 1] = 1 / (1 + r[0]), 1 / (1 + r[1])
    K[2, 2] = K[6, 2] = 1 / s_yaw
    np.testing.assert_allclose(kf.K, K, atol=1e-12)
    np.testing.assert_allclose(
        kf.x[:, 0], [0.1 / (1 + r[0]), 0.2 / (1 + r[1]), 0.3 / s_yaw, 0, 0, 0, 0.3 / s_yaw]
    )
    I_KH = np.eye(DIM_X) - K @ H_IMU
    P_joseph = I_KH @ np.eye(DIM_X) @ I_KH.T + K @ R @ K.T
    np.testing.assert_allclose(kf.P, P_joseph, atol=1e-12)
    # By hand: yaw variance 1 - 1/s, yaw/bias covariance -1/s, roll variance r0 / (1 + r0).
    assert kf.P[2, 2] == pytest.approx(1 - 1 / s_yaw)
    assert kf.P[2, 6] == pytest.approx(-1 / s_yaw)
    assert kf.P[0, 0] == pytest.approx(r[0] / (1 + r[0]))
    # filterpy's update is the Joseph form (eq. 3.28), not P = (I - KH) P.
    source = inspect.getsource(KalmanFilter.update)
    assert "dot(dot(I_KH, self.P), I_KH.T) + dot(dot(self.K, R), self.K.T)" in source


def test_visual_update_has_no_bias_column() -> None:
    assert H_VIS[2, 6] == 0.0 and H_IMU[2, 6] == 1.0
    cfg = FusionConfig(visual_sigma_at_full_confidence_deg=0.5)
    assert visual_sigma_deg(1.0, cfg) == pytest.approx(0.5)
    assert visual_sigma_deg(0.25, cfg) == pytest.approx(1.0)


def test_visual_noise_from_covariance_or_confidence() -> None:
    cfg = FusionConfig()
    covariance_rad2 = np.diag([1e-2, 4e-2, math.radians(0.3) ** 2])
    R = visual_measurement_noise(VisualMeasurement(T0_NS, np.eye(3), 0.5, covariance_rad2), cfg)
    assert R is not None
    np.testing.assert_allclose(np.diag(R), [1e-2 * (180 / math.pi) ** 2, 4e-2 * (180 / math.pi) ** 2, 0.09])
    # Without a covariance: isotropic from the confidence.
    R = visual_measurement_noise(VisualMeasurement(T0_NS, np.eye(3), 0.25), cfg)
    np.testing.assert_allclose(R, np.eye(3) * visual_sigma_deg(0.25, cfg) ** 2)
    # Unusable covariances are refused, not repaired.
    for bad in (np.diag([1e-2, -1e-2, 1e-4]), np.diag([np.inf, 1e-2, 1e-4]), np.zeros((3, 3))):
        assert visual_measurement_noise(VisualMeasurement(T0_NS, np.eye(3), 1.0, bad), cfg) is None
    with pytest.raises(ValueError, match="covariance_rad2"):
        VisualMeasurement(T0_NS, np.eye(3), 1.0, np.eye(2))


# A yaw-only visual method (top-down planar match): roll / pitch reported as 0 with this variance
# (rad^2, ~57 deg sigma), yaw with YAW_ONLY_SIGMA_DEG.
YAW_ONLY_ROLL_PITCH_VAR_RAD2 = 1.0
YAW_ONLY_SIGMA_DEG = 0.3
VISUAL_EVERY_STEPS = 10  # 2 Hz against 20 Hz IMU pairs


def _yaw_only(stamp_ns: int, yaw_deg: float, with_covariance: bool = True) -> VisualMeasurement:
    covariance_rad2 = np.diag(
        [YAW_ONLY_ROLL_PITCH_VAR_RAD2, YAW_ONLY_ROLL_PITCH_VAR_RAD2, math.radians(YAW_ONLY_SIGMA_DEG) ** 2]
    )
    return VisualMeasurement(
        stamp_ns,
        matrix_from_rpy_deg(0.0, 0.0, yaw_deg),
        confidence=1.0,
        covariance_rad2=covariance_rad2 if with_covariance else None,
    )


def _run_yaw_only(with_covariance: bool, steps: int = 400) -> ArticulationFilter:
    """Start assumed straight while the trailer stands 3 deg yawed and rolled 2 deg; yaw-only visual
    measurements (roll / pitch 0, yaw right up to noise) at 2 Hz for 20 s. Without the covariance,
    the filter gives them the yaw's sigma on every axis (full confidence)."""
    fusion = ArticulationFilter(FusionConfig(visual_sigma_at_full_confidence_deg=YAW_ONLY_SIGMA_DEG))
    rng = np.random.default_rng(3)
    R_world_from_tractor = matrix_from_rpy_deg(1.0, -0.5, 30.0)
    R_rel = matrix_from_rpy_deg(2.0, 0.0, 3.0)
    for k in range(steps):
        stamp_ns = T0_NS + k * DT_NS
        _feed_pair(fusion, stamp_ns, R_world_from_tractor, R_rel, trailer_reference_yaw_deg=-40.0)
        if k % VISUAL_EVERY_STEPS == VISUAL_EVERY_STEPS - 1:
            yaw_deg = 3.0 + float(rng.normal(0.0, YAW_ONLY_SIGMA_DEG))
            fusion.process_visual(_yaw_only(stamp_ns, yaw_deg, with_covariance))
    return fusion


def test_yaw_only_visual_corrects_the_bias_and_leaves_roll_pitch_to_the_imus() -> None:
    fusion = _run_yaw_only(with_covariance=True)
    out = fusion.output()
    assert out is not None
    # The straight start put the 3 deg into the bias; the yaw-only estimates took it back out ...
    assert out.yaw_rel_deg == pytest.approx(3.0, abs=0.15)
    assert out.yaw_bias_deg == pytest.approx(-40.0, abs=0.15)
    # ... without pulling roll / pitch towards their reported 0.
    assert out.roll_rel_deg == pytest.approx(2.0, abs=0.01)
    assert out.pitch_rel_deg == pytest.approx(0.0, abs=0.01)
    assert fusion.visual_rejected == 0 and fusion.visual_accepted == 40
    # The same values with the yaw's sigma on all axes: the 2 deg roll disagreement alone is ~6.7
    # sigma (d2 ~44 against the gate's 16.3), so the gate refuses them but for its periodic resets.
    isotropic = _run_yaw_only(with_covariance=False)
    assert isotropic.visual_rejected > 5 * isotropic.visual_accepted
    # And the gate still works on the yaw of a yaw-only estimate: a 15 deg error is refused.
    stamp_ns = T0_NS + 400 * DT_NS
    _feed_pair(
        fusion, stamp_ns, matrix_from_rpy_deg(1.0, -0.5, 30.0), matrix_from_rpy_deg(2.0, 0.0, 3.0), -40.0
    )
    x_before = fusion.kf.x.copy()
    fusion.process_visual(_yaw_only(stamp_ns, 18.0))
    assert fusion.visual_rejected == 1
    np.testing.assert_array_equal(fusion.kf.x, x_before)


def test_invalid_visual_covariance_is_counted_and_dropped() -> None:
    fusion = ArticulationFilter()
    _feed_pair(fusion, T0_NS, np.eye(3), np.eye(3))
    x_before = fusion.kf.x.copy()
    bad = VisualMeasurement(T0_NS, np.eye(3), 1.0, np.diag([1e-4, 1e-4, -1e-4]))
    assert fusion.process_visual(bad) is None
    assert fusion.visual_invalid_covariance == 1 and fusion.visual_accepted == 0
    np.testing.assert_array_equal(fusion.kf.x, x_before)


# ---- SO(3) composition ---------------------------------------------------------------------------------
def test_so3_composition_differs_from_euler_subtraction() -> None:
    R_world_from_tractor = matrix_from_rpy_deg(10.0, 0.0, 0.0)
    R_world_from_trailer = matrix_from_rpy_deg(0.0, 0.0, 30.0)
    so3 = relative_rpy_deg(R_world_from_tractor, R_world_from_trailer)
    euler = np.subtract((0.0, 0.0, 30.0), (10.0, 0.0, 0.0))  # the seed's eq. 3.1
    assert np.max(np.abs(so3 - euler)) > 4.0  # pitch ~5 deg, roll ~1.3 deg apart
    assert abs(so3[2] - euler[2]) > 0.3
    back_so3 = R_world_from_tractor @ matrix_from_rpy_deg(*so3)
    back_euler = R_world_from_tractor @ matrix_from_rpy_deg(*euler)
    assert math.degrees(angle_between(back_so3, R_world_from_trailer)) < 1e-9
    assert math.degrees(angle_between(back_euler, R_world_from_trailer)) > 4.0


def test_filter_reproduces_trailer_orientation_on_so3() -> None:
    cfg = FusionConfig(init_yaw_from_visual=True)
    fusion = ArticulationFilter(cfg)
    R_world_from_tractor = matrix_from_rpy_deg(10.0, 0.0, 0.0)
    R_world_from_trailer = matrix_from_rpy_deg(0.0, 0.0, 30.0)
    R_tractor_from_trailer = R_world_from_tractor.T @ R_world_from_trailer
    out = None
    for k in range(40):
        stamp_ns = T0_NS + k * DT_NS
        out = _feed_pair(fusion, stamp_ns, R_world_from_tractor, R_tractor_from_trailer)
        if k == 0:
            fusion.process_visual(VisualMeasurement(stamp_ns, R_tractor_from_trailer))
    assert out is not None
    assert math.degrees(angle_between(out.R_tractor_from_trailer, R_tractor_from_trailer)) < 0.01
    # Tractor heading is the BEV frame's, so R_bev_from_trailer is the trailer's world orientation here.
    assert math.degrees(angle_between(out.R_bev_from_tractor, R_world_from_tractor)) < 1e-6
    assert math.degrees(angle_between(out.R_bev_from_trailer, R_world_from_trailer)) < 0.01


def test_bias_alignment_keeps_roll_pitch_with_large_reference_offset() -> None:
    # Tilted tractor, trailer IMU yaw reference 100 deg away: plain composition leaks into roll/pitch.
    R_world_from_tractor = matrix_from_rpy_deg(2.0, 3.0, 40.0)
    R_rel = matrix_from_rpy_deg(1.0, -0.5, 15.0)
    R_trailer_world = rot_z(math.radians(100.0)) @ R_world_from_tractor @ R_rel
    z = imu_relative_measurement_deg(R_world_from_tractor, R_trailer_world, 100.0)
    np.testing.assert_allclose(z, [1.0, -0.5, 115.0], atol=1e-9)
    plain = relative_rpy_deg(R_world_from_tractor, R_trailer_world)
    assert np.max(np.abs(plain[:2] - (1.0, -0.5))) > 2.0


def test_yaw_wrap_around_in_innovations() -> None:
    # Trailer IMU reference ~180 deg away: measured relative yaw flips between +179.9x and -179.9x.
    fusion = ArticulationFilter()
    R_level = np.eye(3)
    rng = np.random.default_rng(0)
    for k in range(100):
        jitter = float(rng.normal(0.0, 0.05))
        out = _feed_pair(fusion, T0_NS + k * DT_NS, R_level, np.eye(3), 180.0 + jitter)
        assert out is not None
        assert abs(out.yaw_rel_deg) < 0.3
    assert abs(abs(out.yaw_bias_deg) - 180.0) < 0.2


# ---- late measurements -----------------------------------------------------------------------------------
def _articulation(k: int) -> np.ndarray:
    return matrix_from_rpy_deg(0.5 * math.sin(k / 7), 0.3 * math.cos(k / 5), 20.0 * math.sin(k / 30))


def _tractor(k: int) -> np.ndarray:
    return matrix_from_rpy_deg(1.0 * math.sin(k / 11), 0.8, 5.0 * k / 40)


def _run_sequence(late_by_steps: int) -> ArticulationFilter:
    """60 IMU pairs; visual measurements at steps 20 and 30 (stamped between IMU steps), delivered
    right away (late_by_steps = 0) or that many IMU steps later."""
    fusion = ArticulationFilter()
    rng = np.random.default_rng(5)
    visual_steps = {20: None, 30: None}
    pending: list[tuple[int, VisualMeasurement]] = []
    for k in range(60):
        stamp_ns = T0_NS + k * DT_NS
        _feed_pair(fusion, stamp_ns, _tractor(k), _articulation(k), trailer_reference_yaw_deg=0.01 * k)
        for _, measurement in [p for p in pending if p[0] == k]:
            fusion.process_visual(measurement)
        if k in visual_steps:
            noise = rng.normal(0.0, 0.5, 3)
            R_vis = _articulation(k) @ matrix_from_rpy_deg(*noise)
            measurement = VisualMeasurement(stamp_ns + DT_NS // 3, R_vis, confidence=0.9)
            if late_by_steps == 0:
                fusion.process_visual(measurement)
            else:
                pending.append((k + late_by_steps, measurement))
    return fusion


def test_late_visual_equals_in_order() -> None:
    in_order = _run_sequence(0)
    late = _run_sequence(6)  # 0.3 s late, both measurements
    assert in_order.visual_accepted == late.visual_accepted == 2
    np.testing.assert_allclose(late.kf.x, in_order.kf.x, atol=1e-9)
    np.testing.assert_allclose(late.kf.P, in_order.kf.P, atol=1e-12)
    no_visual = ArticulationFilter()
    for k in range(60):
        _feed_pair(no_visual, T0_NS + k * DT_NS, _tractor(k), _articulation(k), 0.01 * k)
    assert np.max(np.abs(no_visual.kf.x - in_order.kf.x)) > 1e-3  # the visual updates did something


def test_too_old_visual_is_dropped() -> None:
    fusion = ArticulationFilter(FusionConfig(history_length_s=1.0))
    for k in range(60):
        _feed_pair(fusion, T0_NS + k * DT_NS, np.eye(3), np.eye(3))
    x_before = fusion.kf.x.copy()
    assert fusion.process_visual(VisualMeasurement(T0_NS, np.eye(3))) is None
    assert fusion.visual_too_old == 1
    np.testing.assert_array_equal(fusion.kf.x, x_before)


# ---- gating --------------------------------------------------------------------------------------
def test_outlier_is_gated_and_gate_resets() -> None:
    cfg = FusionConfig(visual_gate_reset_count=3)
    fusion = ArticulationFilter(cfg)
    k = 0
    for k in range(20):
        _feed_pair(fusion, T0_NS + k * DT_NS, np.eye(3), np.eye(3))
    outlier = matrix_from_rpy_deg(0.0, 0.0, 15.0)
    for i in range(3):
        x_before = fusion.kf.x.copy()
        fusion.process_visual(VisualMeasurement(T0_NS + k * DT_NS, outlier))
        np.testing.assert_array_equal(fusion.kf.x, x_before)
        assert fusion.visual_rejected == i + 1
    fusion.process_visual(VisualMeasurement(T0_NS + k * DT_NS, outlier))  # 4th in a row: applied
    assert fusion.visual_accepted == 1 and fusion.kf.x[2, 0] > 1.0


# ---- start-up ------------------------------------------------------------------------------------
def test_startup_straight_vs_visual_initialisation() -> None:
    R_world_from_tractor = matrix_from_rpy_deg(1.0, -2.0, 70.0)
    R_rel = matrix_from_rpy_deg(0.5, 0.2, 25.0)  # the vehicle starts articulated by 25 deg
    reference_yaw_deg = -130.0  # unknown offset between the IMUs' yaw references

    straight = ArticulationFilter()
    out = _feed_pair(straight, T0_NS, R_world_from_tractor, R_rel, reference_yaw_deg)
    assert out is not None and out.status in ("ok", "degraded")
    # Assumed straight: the trailer heads where the tractor heads; the articulation went into the bias.
    expected = _straight(R_world_from_tractor, R_world_from_tractor @ R_rel)
    assert out.yaw_rel_deg == pytest.approx(rpy_deg_from_matrix(expected)[2], abs=1e-6)
    assert out.yaw_bias_deg == pytest.approx(reference_yaw_deg + 25.0, abs=0.1)

    visual = ArticulationFilter(FusionConfig(init_yaw_from_visual=True))
    assert _feed_pair(visual, T0_NS, R_world_from_tractor, R_rel, reference_yaw_deg) is None
    assert visual.status(T0_NS) == "initialising"
    _feed_pair(visual, T0_NS + DT_NS, R_world_from_tractor, R_rel, reference_yaw_deg)
    out = visual.process_visual(VisualMeasurement(T0_NS, R_rel, confidence=0.9))
    assert out is not None and visual.initialised
    assert out.yaw_rel_deg == pytest.approx(25.0, abs=0.05)
    assert out.yaw_bias_deg == pytest.approx(reference_yaw_deg, abs=0.05)
    assert out.roll_rel_deg == pytest.approx(0.5, abs=0.01) and out.pitch_rel_deg == pytest.approx(
        0.2, abs=0.01
    )
    assert out.stamp_ns == T0_NS + DT_NS  # the buffered later pair was replayed


def _straight(R_world_from_tractor: np.ndarray, R_world_from_trailer: np.ndarray) -> np.ndarray:
    """R_tractor_from_trailer with the trailer turned to the tractor's heading, its tilts kept."""
    roll, pitch, _ = rpy_deg_from_matrix(R_world_from_trailer)
    tractor_yaw = rpy_deg_from_matrix(R_world_from_tractor)[2]
    return R_world_from_tractor.T @ matrix_from_rpy_deg(roll, pitch, tractor_yaw)


def test_straight_start_on_differently_tilted_ground_is_exact() -> None:
    """A straight vehicle whose bodies stand on different slopes: the relative rotation is not the
    identity (its yaw angle is not zero), and a straight start must reproduce it, not zero it."""
    R_world_from_tractor = matrix_from_rpy_deg(13.0, -6.0, 40.0)
    R_world_from_trailer = matrix_from_rpy_deg(-2.0, 12.0, 40.0)  # same heading: straight
    R_rel = R_world_from_tractor.T @ R_world_from_trailer
    assert abs(rpy_deg_from_matrix(R_rel)[2]) > 2.0  # the Euler yaw of a straight vehicle
    fusion = ArticulationFilter()
    out = _feed_pair(fusion, T0_NS, R_world_from_tractor, R_rel, trailer_reference_yaw_deg=75.0)
    assert out is not None
    error_deg = math.degrees(angle_between(out.R_tractor_from_trailer, R_rel))
    assert error_deg < 0.01


def test_visual_initialisation_falls_back_to_straight() -> None:
    cfg = FusionConfig(init_yaw_from_visual=True, visual_init_timeout_s=1.0)
    fusion = ArticulationFilter(cfg)
    out = None
    for k in range(25):
        out = _feed_pair(fusion, T0_NS + k * DT_NS, np.eye(3), matrix_from_rpy_deg(0, 0, 10.0))
        if k < 20:
            assert out is None
    assert fusion.initialised and out is not None
    assert abs(out.yaw_rel_deg) < 0.01  # straight assumption at the first pair
    assert fusion.visual_low_confidence == 0


def test_low_confidence_visual_is_ignored() -> None:
    fusion = ArticulationFilter(FusionConfig(visual_min_confidence=0.2))
    _feed_pair(fusion, T0_NS, np.eye(3), np.eye(3))
    assert fusion.process_visual(VisualMeasurement(T0_NS, np.eye(3), confidence=0.1)) is None
    assert fusion.visual_low_confidence == 1


# ---- status ------------------------------------------------------------------------------------------------
def test_status_transitions() -> None:
    cfg = FusionConfig(visual_timeout_s=2.0, imu_degraded_after_s=0.2, imu_stale_after_s=1.0)
    fusion = ArticulationFilter(cfg)
    assert fusion.status(T0_NS) == "initialising"
    assert fusion.output() is None
    k = 0
    for k in range(20):  # 0.95 s with visual updates
        stamp_ns = T0_NS + k * DT_NS
        out = _feed_pair(fusion, stamp_ns, np.eye(3), np.eye(3))
        fusion.process_visual(VisualMeasurement(stamp_ns, np.eye(3)))
        assert out is not None and out.status == "ok"
    last_visual_ns = T0_NS + k * DT_NS
    # IMUs keep coming, no visual: degraded after visual_timeout_s.
    for k in range(20, 80):
        out = _feed_pair(fusion, T0_NS + k * DT_NS, np.eye(3), np.eye(3))
        assert out is not None
        expected = "degraded" if (T0_NS + k * DT_NS - last_visual_ns) / NS_PER_S > 2.0 else "ok"
        assert out.status == expected
    # Visual back: ok. Then the trailer IMU goes silent: degraded after 0.2 s, stale after 1 s.
    stamp_ns = T0_NS + 80 * DT_NS
    _feed_pair(fusion, stamp_ns, np.eye(3), np.eye(3))
    fusion.process_visual(VisualMeasurement(stamp_ns, np.eye(3)))
    assert fusion.status(stamp_ns) == "ok"
    for k in range(81, 110):
        t_ns = T0_NS + k * DT_NS
        assert fusion.process_imu(_sample(t_ns, "tractor", np.eye(3))) is None  # no pair: no step
        silent_s = (t_ns - stamp_ns) / NS_PER_S
        expected = "stale" if silent_s > 1.0 else "degraded" if silent_s > 0.2 else "ok"
        assert fusion.status(t_ns) == expected
        current = fusion.output(t_ns)
        assert current is not None and current.status == expected


@pytest.mark.parametrize("skew_ms", [25, 40])
def test_free_running_imus_sampled_apart_do_not_bias_a_turning_vehicle(skew_ms: int) -> None:
    # Straight articulation, both bodies yawing at 12 deg/s (a figure-8 loop); the trailer IMU samples
    # skew_ms after the tractor's. Uncompensated, the pair would read 0.3-0.5 deg of articulation.
    rate_deg_s = 12.0
    fusion = ArticulationFilter(FusionConfig())
    out = None
    for k in range(60):
        t_tractor_ns = T0_NS + k * DT_NS
        t_trailer_ns = t_tractor_ns + skew_ms * 1_000_000
        for body, stamp_ns in (("tractor", t_tractor_ns), ("trailer", t_trailer_ns)):
            yaw_deg = rate_deg_s * (stamp_ns - T0_NS) / NS_PER_S
            result = fusion.process_imu(_sample(stamp_ns, body, matrix_from_rpy_deg(0.0, 0.0, yaw_deg)))
            out = result or out
    assert out is not None
    assert abs(out.yaw_rel_deg) < 0.02
    assert abs(out.yaw_bias_deg) < 0.02


def test_visual_updates_remove_a_drifting_imu_yaw() -> None:
    # The seed's 4.1.1: the trailer IMU's yaw drifts (0.5 deg/min, the drift the filter is tuned
    # for); the vehicle starts articulated at 30 deg and swings +-10 deg while turning.
    drift_deg_per_s = 0.5 / 60.0
    rng = np.random.default_rng(7)
    fused = ArticulationFilter(FusionConfig(init_yaw_from_visual=True))
    imu_only = ArticulationFilter(FusionConfig())
    steps = 180 * 20  # three minutes at 20 Hz
    out = out_imu = None
    for k in range(steps):
        stamp_ns = T0_NS + k * DT_NS
        t_s = k * DT_NS / NS_PER_S
        yaw_rel = 30.0 + 10.0 * math.sin(2.0 * math.pi * t_s / 20.0)
        R_world_from_tractor = matrix_from_rpy_deg(0.0, 0.0, 5.0 * t_s)
        R_rel = matrix_from_rpy_deg(0.0, 0.0, yaw_rel)
        drift_deg = drift_deg_per_s * t_s
        out = _feed_pair(fused, stamp_ns, R_world_from_tractor, R_rel, drift_deg) or out
        out_imu = _feed_pair(imu_only, stamp_ns, R_world_from_tractor, R_rel, drift_deg) or out_imu
        if k % 10 == 0:  # 2 Hz visual estimates, 0.3 deg noise
            measured = matrix_from_rpy_deg(0.0, 0.0, yaw_rel + float(rng.normal(0.0, 0.3)))
            fused.process_visual(VisualMeasurement(stamp_ns, measured, confidence=1.0))
    assert out is not None and out_imu is not None
    truth = 30.0 + 10.0 * math.sin(2.0 * math.pi * (steps - 1) * DT_NS / NS_PER_S / 20.0)
    assert abs(out.yaw_rel_deg - truth) < 0.3
    # Without the images the start was taken as straight and the drift stays in: far off.
    assert abs(out_imu.yaw_rel_deg - truth) > 25.0
    # The bias follows the drifted reference (1.5 deg after three minutes).
    assert out.yaw_bias_deg == pytest.approx(drift_deg_per_s * (steps - 1) * DT_NS / NS_PER_S, abs=0.3)
