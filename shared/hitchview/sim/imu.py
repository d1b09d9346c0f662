"""A simulated CPAC IMU on J1939 (seed 3.2.2.1): noise, yaw drift, a start-up yaw offset, dropouts.

Given the true world orientation R_world_from_body of a body at 20 Hz, `SimulatedImu.measure` returns
what the IMU reports (an `ImuSample`, FLU degrees) and `frames_for_sample` encodes it as the real
J1939 frames (VDS then VDS2 from the IMU's source address, priority 6, J1939 signs): the exact
inverse of `hitchview.can.j1939.ImuDecoder`.

Measurement model, per sample at time t (s since the first sample):
    R_imu_world_from_imu = Rz(yaw_offset + drift_rate * t) @ R_world_from_body @ R_body_from_imu
    (roll, pitch, yaw) = rpy(R_imu_world_from_imu) + N(0, diag(sigma_rp, sigma_rp, sigma_yaw)^2)
The IMU has no magnetometer, so its yaw reference is its own: a start-up offset and a linear drift
(Table 3.2); roll/pitch are gravity-referenced and carry only noise (Table 3.1).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import can
import numpy as np
from numpy.typing import NDArray

from hitchview.can.j1939 import (
    DEFAULT_PRIORITY,
    PGN_VDS,
    PGN_VDS2,
    encode_identifier,
    encode_vds,
    encode_vds2,
    j1939_from_flu,
)
from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import J1939_MAX_SOURCE_ADDRESS, NS_PER_S
from hitchview.errors import ConfigError
from hitchview.geometry.rotations import is_rotation, rot_z, rpy_deg_from_matrix, wrap_deg

# Table 3.1: mean of the roll and pitch std of the two CPAC IMUs at rest (deg).
TABLE_3_1_ROLL_PITCH_SIGMA_DEG = 0.0057845
# Table 3.2: mean residual yaw std after de-trending (deg) and mean drift rate (deg/min).
TABLE_3_2_YAW_SIGMA_DEG = 0.065374
TABLE_3_2_YAW_DRIFT_DEG_PER_MIN = 0.0054
CPAC_RATE_HZ = 20.0  # seed 2.6.1
S_PER_MIN = 60.0


@dataclass(frozen=True, eq=False)
class SimImuConfig:
    """One simulated IMU.

    startup_yaw_offset_deg: the IMU's unknown yaw reference; None draws it uniformly in (-180, 180].
    yaw_drift_deg_per_min: signed linear drift of the reported yaw.
    dropout_probability: chance that a sample is not sent at all (both frames missing).
    vds2_delay_s: VDS2 (roll) follows VDS (yaw, pitch) by this much on the bus.
    """

    source_address: int
    body: str = "tractor"
    rate_hz: float = CPAC_RATE_HZ
    roll_pitch_sigma_deg: float = TABLE_3_1_ROLL_PITCH_SIGMA_DEG
    yaw_sigma_deg: float = TABLE_3_2_YAW_SIGMA_DEG
    yaw_drift_deg_per_min: float = TABLE_3_2_YAW_DRIFT_DEG_PER_MIN
    startup_yaw_offset_deg: float | None = None
    dropout_probability: float = 0.0
    vds2_delay_s: float = 0.002
    priority: int = DEFAULT_PRIORITY
    R_body_from_imu: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        if not 0 <= self.source_address <= J1939_MAX_SOURCE_ADDRESS:
            raise ConfigError(
                f"SimImuConfig.source_address {self.source_address}: expected 0..{J1939_MAX_SOURCE_ADDRESS}"
            )
        if not self.rate_hz > 0.0:
            raise ConfigError(f"SimImuConfig.rate_hz {self.rate_hz}: expected > 0")
        if self.roll_pitch_sigma_deg < 0.0 or self.yaw_sigma_deg < 0.0:
            raise ConfigError("SimImuConfig: noise sigmas must be >= 0")
        if not 0.0 <= self.dropout_probability < 1.0:
            raise ConfigError("SimImuConfig.dropout_probability: expected in [0, 1)")
        if not is_rotation(self.R_body_from_imu):
            raise ConfigError("SimImuConfig.R_body_from_imu: not a rotation matrix")


class SimulatedImu:
    """A seeded simulated IMU (deterministic for a given `numpy.random.Generator` state)."""

    def __init__(self, config: SimImuConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        offset = config.startup_yaw_offset_deg
        self.startup_yaw_offset_deg = float(rng.uniform(-180.0, 180.0)) if offset is None else float(offset)
        self._start_stamp_ns: int | None = None

    def yaw_error_deg(self, stamp_ns: int) -> float:
        """Offset + drift of the reported yaw at stamp_ns (without noise), wrapped to (-180, 180]."""
        start_ns = self._start_stamp_ns if self._start_stamp_ns is not None else stamp_ns
        elapsed_min = (stamp_ns - start_ns) / NS_PER_S / S_PER_MIN
        return wrap_deg(self.startup_yaw_offset_deg + self.config.yaw_drift_deg_per_min * elapsed_min)

    def measure(self, stamp_ns: int, R_world_from_body: NDArray[np.float64]) -> ImuSample | None:
        """The IMU's report of the body's true orientation at stamp_ns; None when it drops out."""
        cfg = self.config
        if self._start_stamp_ns is None:
            self._start_stamp_ns = stamp_ns
        # Draw the noise before the dropout decision so the noise sequence does not depend on it.
        noise = self._rng.normal(0.0, 1.0, 3) * (
            cfg.roll_pitch_sigma_deg,
            cfg.roll_pitch_sigma_deg,
            cfg.yaw_sigma_deg,
        )
        dropped = cfg.dropout_probability > 0.0 and self._rng.random() < cfg.dropout_probability
        if dropped:
            return None
        R_imu_world_from_imu = (
            rot_z(math.radians(self.yaw_error_deg(stamp_ns))) @ R_world_from_body @ cfg.R_body_from_imu
        )
        roll_deg, pitch_deg, yaw_deg = rpy_deg_from_matrix(R_imu_world_from_imu)
        return ImuSample(
            stamp_ns=stamp_ns,
            frame_id=cfg.body,
            source_address=cfg.source_address,
            roll_deg=roll_deg + float(noise[0]),
            pitch_deg=pitch_deg + float(noise[1]),
            yaw_deg=wrap_deg(yaw_deg + float(noise[2])),
        )

    def frames(self, sample: ImuSample) -> list[can.Message]:
        """`frames_for_sample` with this IMU's priority and VDS2 delay."""
        return frames_for_sample(sample, self.config.priority, round(self.config.vds2_delay_s * NS_PER_S))


def frames_for_sample(
    sample: ImuSample, priority: int = DEFAULT_PRIORITY, vds2_delay_ns: int = 0
) -> list[can.Message]:
    """The J1939 frames of one sample: VDS (bearing, pitch) at its stamp, VDS2 (roll) vds2_delay_ns later.

    The decoder stamps a pair with its later frame, so the VDS is sent vds2_delay_ns before the
    sample's stamp and the decoded sample carries `sample.stamp_ns`.
    """
    bearing_deg, pitch_j1939_deg, roll_j1939_deg = j1939_from_flu(
        sample.roll_deg, sample.pitch_deg, sample.yaw_deg
    )
    vds_stamp_s = (sample.stamp_ns - vds2_delay_ns) / NS_PER_S
    return [
        can.Message(
            timestamp=vds_stamp_s,
            arbitration_id=encode_identifier(PGN_VDS, sample.source_address, priority),
            is_extended_id=True,
            data=encode_vds(bearing_deg, pitch_j1939_deg),
        ),
        can.Message(
            timestamp=sample.stamp_ns / NS_PER_S,
            arbitration_id=encode_identifier(PGN_VDS2, sample.source_address, priority),
            is_extended_id=True,
            data=encode_vds2(roll_j1939_deg),
        ),
    ]


def sample_stamps_ns(start_ns: int, duration_s: float, rate_hz: float = CPAC_RATE_HZ) -> NDArray[np.int64]:
    """Sample stamps at rate_hz from start_ns for duration_s (integer ns, no accumulated rounding)."""
    n = math.floor(duration_s * rate_hz) + 1
    return start_ns + np.round(np.arange(n) * (NS_PER_S / rate_hz)).astype(np.int64)


def simulate(
    imu: SimulatedImu, stamps_ns: Iterable[int], R_world_from_body: Iterable[NDArray[np.float64]]
) -> Iterator[ImuSample]:
    """The IMU's samples for a trajectory (dropped samples are skipped)."""
    for stamp_ns, R in zip(stamps_ns, R_world_from_body, strict=True):
        sample = imu.measure(int(stamp_ns), R)
        if sample is not None:
            yield sample
