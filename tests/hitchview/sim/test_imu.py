"""The simulated IMU: noise and drift statistics match the configuration, frames decode back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hitchview.can.j1939 import (
    ANGLE_DEG_PER_BIT,
    DEFAULT_PRIORITY,
    PGN_VDS,
    PGN_VDS2,
    ImuDecoder,
    ImuMount,
    parse_identifier,
)
from hitchview.core.vocabulary import NS_PER_S
from hitchview.errors import ConfigError
from hitchview.geometry.rotations import matrix_from_rpy_deg
from hitchview.sim.imu import (
    TABLE_3_1_ROLL_PITCH_SIGMA_DEG,
    TABLE_3_2_YAW_DRIFT_DEG_PER_MIN,
    TABLE_3_2_YAW_SIGMA_DEG,
    SimImuConfig,
    SimulatedImu,
    frames_for_sample,
    sample_stamps_ns,
    simulate,
)

T0_NS = 1_700_000_000 * NS_PER_S
STATIC_MINUTES = 20.0  # as the seed's desk test


def _static_run(config: SimImuConfig, seed: int = 11) -> tuple[np.ndarray, np.ndarray, SimulatedImu]:
    imu = SimulatedImu(config, np.random.default_rng(seed))
    stamps = sample_stamps_ns(T0_NS, STATIC_MINUTES * 60.0, config.rate_hz)
    R = matrix_from_rpy_deg(1.0, -2.0, 30.0)
    samples = list(simulate(imu, stamps, [R] * len(stamps)))
    t_min = np.array([(s.stamp_ns - T0_NS) / NS_PER_S / 60.0 for s in samples])
    rpy = np.array([(s.roll_deg, s.pitch_deg, s.yaw_deg) for s in samples])
    return t_min, rpy, imu


def test_defaults_are_the_seed_tables() -> None:
    config = SimImuConfig(0x80)
    assert config.rate_hz == 20.0
    assert config.roll_pitch_sigma_deg == TABLE_3_1_ROLL_PITCH_SIGMA_DEG == pytest.approx(0.0058, abs=1e-4)
    assert config.yaw_sigma_deg == TABLE_3_2_YAW_SIGMA_DEG == pytest.approx(0.0654, abs=1e-4)
    assert config.yaw_drift_deg_per_min == TABLE_3_2_YAW_DRIFT_DEG_PER_MIN == 0.0054
    # Their sqrt(2) is Table 3.3, the filter's relative-angle noise.
    assert math.sqrt(2) * config.yaw_sigma_deg == pytest.approx(0.0924528, abs=1e-6)


def test_noise_and_drift_statistics_match_configuration() -> None:
    config = SimImuConfig(0x80, yaw_drift_deg_per_min=0.5, startup_yaw_offset_deg=12.0)
    t_min, rpy, _ = _static_run(config)
    assert len(t_min) == STATIC_MINUTES * 60 * 20 + 1
    # Roll / pitch: constant + noise.
    for axis, true_deg in ((0, 1.0), (1, -2.0)):
        assert np.mean(rpy[:, axis]) == pytest.approx(true_deg, abs=1e-3)
        assert np.std(rpy[:, axis]) == pytest.approx(config.roll_pitch_sigma_deg, rel=0.05)
    # Yaw: the seed's de-trending (eqs. 3.4-3.6): slope = drift, residual std = yaw sigma.
    slope, intercept = np.polyfit(t_min, rpy[:, 2], 1)
    residual = rpy[:, 2] - (slope * t_min + intercept)
    assert slope == pytest.approx(0.5, rel=0.01)
    assert intercept == pytest.approx(30.0 + 12.0, abs=0.01)
    assert np.std(residual) == pytest.approx(config.yaw_sigma_deg, rel=0.05)


def test_default_drift_is_small_and_offset_random_but_seeded() -> None:
    t_min, rpy, imu = _static_run(SimImuConfig(0x80))
    slope = np.polyfit(t_min, np.unwrap(np.radians(rpy[:, 2])), 1)[0]
    assert math.degrees(slope) == pytest.approx(TABLE_3_2_YAW_DRIFT_DEG_PER_MIN, abs=0.002)
    again = SimulatedImu(SimImuConfig(0x80), np.random.default_rng(11))
    other = SimulatedImu(SimImuConfig(0x80), np.random.default_rng(12))
    assert again.startup_yaw_offset_deg == imu.startup_yaw_offset_deg
    assert other.startup_yaw_offset_deg != imu.startup_yaw_offset_deg
    assert -180.0 <= imu.startup_yaw_offset_deg <= 180.0


def test_deterministic_and_dropouts() -> None:
    config = SimImuConfig(0x81, body="trailer", dropout_probability=0.1)
    _, first, _ = _static_run(config, seed=3)
    _, second, _ = _static_run(config, seed=3)
    np.testing.assert_array_equal(first, second)
    n_all = STATIC_MINUTES * 60 * 20 + 1
    assert len(first) / n_all == pytest.approx(0.9, abs=0.01)


def test_frames_are_real_j1939_and_decode_back() -> None:
    config = SimImuConfig(0x81, body="trailer", startup_yaw_offset_deg=170.0)
    imu = SimulatedImu(config, np.random.default_rng(1))
    stamps = sample_stamps_ns(T0_NS, 2.0)
    R = matrix_from_rpy_deg(3.0, -4.0, 15.0)  # yaw + offset crosses +180
    samples = list(simulate(imu, stamps, [R] * len(stamps)))
    frames = [frame for sample in samples for frame in imu.frames(sample)]
    vds, vds2 = frames[0], frames[1]
    for frame, pgn in ((vds, PGN_VDS), (vds2, PGN_VDS2)):
        fields = parse_identifier(frame.arbitration_id)
        assert frame.is_extended_id and len(frame.data) == 8
        assert (fields.priority, fields.pgn, fields.source_address) == (DEFAULT_PRIORITY, pgn, 0x81)
    assert vds.timestamp < vds2.timestamp == samples[0].stamp_ns / NS_PER_S
    decoder = ImuDecoder({0x81: ImuMount("trailer")})
    decoded = list(decoder.samples(frames))
    assert len(decoded) == len(samples)
    for got, sent in zip(decoded, samples, strict=True):
        assert got.stamp_ns == sent.stamp_ns and got.frame_id == "trailer"
        assert got.roll_deg == pytest.approx(sent.roll_deg, abs=ANGLE_DEG_PER_BIT / 2)
        assert got.pitch_deg == pytest.approx(sent.pitch_deg, abs=ANGLE_DEG_PER_BIT / 2)
        yaw_diff = (got.yaw_deg - sent.yaw_deg + 180.0) % 360.0 - 180.0
        assert abs(yaw_diff) <= ANGLE_DEG_PER_BIT / 2 + 1e-9
    assert frames_for_sample(samples[0])[0].timestamp == samples[0].stamp_ns / NS_PER_S


def test_mounting_rotation_in_simulation() -> None:
    R_body_from_imu = matrix_from_rpy_deg(0.0, 0.0, 90.0)
    config = SimImuConfig(
        0x80,
        roll_pitch_sigma_deg=0.0,
        yaw_sigma_deg=0.0,
        startup_yaw_offset_deg=0.0,
        R_body_from_imu=R_body_from_imu,
    )
    imu = SimulatedImu(config, np.random.default_rng(0))
    R_world_from_body = matrix_from_rpy_deg(2.0, 1.0, 10.0)
    sample = imu.measure(T0_NS, R_world_from_body)
    assert sample is not None
    decoder = ImuDecoder({0x80: ImuMount("tractor", R_body_from_imu)})
    (decoded,) = decoder.samples(imu.frames(sample))
    assert (decoded.roll_deg, decoded.pitch_deg, decoded.yaw_deg) == pytest.approx((2.0, 1.0, 10.0), abs=0.02)


def test_config_validation() -> None:
    with pytest.raises(ConfigError):
        SimImuConfig(0xFF)
    with pytest.raises(ConfigError):
        SimImuConfig(0x80, dropout_probability=1.0)
    with pytest.raises(ConfigError):
        SimImuConfig(0x80, R_body_from_imu=np.diag([1.0, 1.0, -1.0]))
