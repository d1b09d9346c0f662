"""The articulation Kalman filter (seed section 3.4.3, eqs. 3.16-3.30), with filterpy.

State (7,), eq. 3.16: x = [roll_rel, pitch_rel, yaw_rel (deg), their rates (deg/s), yaw_bias (deg)],
the orientation of the trailer in the tractor frame (R_tractor_from_trailer as ZYX Euler angles).

- Predict (eqs. 3.17-3.19, 3.22-3.23): the damped-spring model, stiffness and damping per second
  multiplied by the real time step dt (`transition_matrix`), and a per-step process noise
  (`process_noise`: independent random walks, variance = density**2 * dt).
- IMU update (eq. 3.20): z = Euler angles of R_tractor_from_trailer = R_world_from_tractor.T @
  R_world_from_trailer, composed on SO(3) (not Euler differences, the seed's eq. 3.1); the yaw row sees
  yaw_rel + yaw_bias: the two IMUs' yaw references differ by an unknown start-up offset plus drift.
  The trailer IMU's orientation is brought into the tractor IMU's yaw reference with the current bias
  estimate before composing (`imu_relative_measurement_deg`), so a large bias does not leak into
  relative roll / pitch when the tractor is tilted.
- Visual update (eq. 3.21): the same without the bias. R is the measurement's own covariance
  (`VisualMeasurement.covariance_rad2`, converted to deg^2) when it has one, else isotropic from the
  estimator's confidence (`visual_sigma_deg`); `visual_measurement_noise`. Mahalanobis-gated
  (`FusionConfig.visual_gate_chi2`) on S = H P H' + R with that R, so an axis reported with a large
  variance (roll / pitch of a yaw-only method) adds almost nothing to the distance: such an estimate
  is gated on its yaw alone, and its roll / pitch neither trip the gate nor pull the state.
- Covariance update in Joseph form (eq. 3.28): filterpy's `KalmanFilter.update` computes
  P = (I-KH)P(I-KH)' + KRK' (checked in tests/hitchview/fusion).
- Yaw innovations are wrapped into (-180, 180]: filterpy computes y = z - Hx, so the yaw component of
  z is replaced by (Hx)_yaw + wrap(z_yaw - (Hx)_yaw) before the update; yaw_rel and the bias are kept
  wrapped too.
- Late visual measurements are applied at their own stamp: the filter keeps a bounded history
  (`history_length_s`) of its measurement events with the posterior after each, rolls back to the
  posterior just before the visual stamp, applies it and replays the later events. The result equals
  the in-order one exactly.
- Start-up: straight (relative yaw 0, the first IMU relative yaw is the bias), or from the first
  confident visual estimate (`init_yaw_from_visual`).

Outputs (`FusionOutput`) give the renderer R_bev_from_tractor = Ry(pitch) Rx(roll) of the tractor IMU
(eq. 3.29, yaw 0 by the BEV frame's definition) and R_bev_from_trailer = R_bev_from_tractor @
R_tractor_from_trailer (eq. 3.30 composed on SO(3)).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitchview.core.samples import ImuSample, VisualMeasurement
from hitchview.core.vocabulary import BODIES, NS_PER_S
from hitchview.errors import ConfigError
from hitchview.geometry.rotations import (
    is_rotation,
    matrix_from_rpy,
    matrix_from_rpy_deg,
    relative_rotation,
    rot_z,
    rpy_deg_from_matrix,
    rpy_from_matrix,
    so3_exp,
    so3_log,
    wrap_deg,
)

if TYPE_CHECKING:
    from filterpy.kalman import KalmanFilter

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]
Status = Literal["initialising", "ok", "degraded", "stale"]

DIM_X = 7
DIM_Z = 3
# State indices (eq. 3.16).
ROLL, PITCH, YAW, ROLL_RATE, PITCH_RATE, YAW_RATE, YAW_BIAS = range(DIM_X)

# Observation models, eqs. 3.20 and 3.21.
H_IMU: Matrix = np.array(
    [
        [1, 0, 0, 0, 0, 0, 0],
        [0, 1, 0, 0, 0, 0, 0],
        [0, 0, 1, 0, 0, 0, 1],
    ],
    dtype=np.float64,
)
H_VIS: Matrix = np.array(
    [
        [1, 0, 0, 0, 0, 0, 0],
        [0, 1, 0, 0, 0, 0, 0],
        [0, 0, 1, 0, 0, 0, 0],
    ],
    dtype=np.float64,
)
H_IMU.setflags(write=False)
H_VIS.setflags(write=False)

# Table 3.3: sqrt(2) * the per-IMU noise of Tables 3.1 / 3.2 (the relative angle is a difference).
TABLE_3_3_SIGMA_DEG: tuple[float, float, float] = (0.0081805, 0.0081805, 0.0924528)
# Chi-square quantile, 3 degrees of freedom, 99.9 %: a correct measurement is rejected 1 in 1000.
CHI2_3DOF_999 = 16.266
# A visual covariance (rad^2) in the filter's units (deg^2).
DEG2_PER_RAD2 = math.degrees(1.0) ** 2
# Fixed-point iterations aligning the start-up bias with the assumed articulation (converges fast).
_INIT_BIAS_ITERATIONS = 4


@dataclass(frozen=True)
class FusionConfig:
    """Every parameter of the filter, units in the names.

    Motion model (eq. 3.18/3.19): rate_{k+1} = (1 - damping * dt) rate_k - stiffness * dt * angle_k;
    the seed's "stiffness / damping per second" times dt (stiffness is physically 1/s^2).
    Process noise: white-noise densities, per-step variance density**2 * dt.
    The bias density is tuned for drifts up to ~0.5 deg/min against visual updates at 2-10 Hz with
    sigmas of 0.5-1.7 deg (time constant ~10-20 s); the real CPAC drift (Table 3.2, 0.0054 deg/min)
    is far below that.
    """

    roll_pitch_stiffness_per_s2: float = 0.5
    roll_pitch_damping_per_s: float = 2.0
    yaw_damping_per_s: float = 0.2
    angle_noise_deg_per_sqrt_s: float = 0.02
    rate_noise_deg_s_per_sqrt_s: float = 2.0
    bias_noise_deg_per_sqrt_s: float = 0.036
    # IMU measurement noise of the relative roll / pitch / yaw (Table 3.3).
    imu_sigma_deg: tuple[float, float, float] = TABLE_3_3_SIGMA_DEG
    # Visual measurement noise of a measurement without its own covariance: sigma =
    # visual_sigma_at_full_confidence_deg / sqrt(confidence) on all three axes, confidence in (0, 1]
    # (e.g. the RANSAC inlier ratio of the rotation average). Below visual_min_confidence a
    # measurement is dropped, with or without a covariance.
    # 1.0 deg: with 0.5 (the best-case bench stream's own noise) the gate refused ~58 % of the
    # estimates of a realistic stream (1.5 deg jitter, confidence ~0.8: `hitchview bench fusion`'s
    # "realistic"), almost all of them good; 1.0 refuses ~12 % (about its 10 % outliers) and keeps
    # the best-case stream's yaw error within its 0.3 deg target.
    visual_sigma_at_full_confidence_deg: float = 1.0
    visual_min_confidence: float = 0.05
    # Gate on the squared Mahalanobis distance of the visual innovation (3 dof).
    visual_gate_chi2: float = CHI2_3DOF_999
    # After this many visual rejections in a row the next one is applied anyway (recovers from a
    # filter that drifted away while the gate kept correct measurements out).
    visual_gate_reset_count: int = 10
    # Two IMU samples form one relative measurement when their stamps are at most this far apart.
    imu_pair_max_skew_s: float = 0.04
    # The older sample of a pair is carried forward to the newer one's stamp at its body's rate (from
    # its previous sample, when that is at most this old): free-running IMUs sample up to a period
    # apart, and a turning body yaws 0.3 deg in 25 ms at 12 deg/s, which the bias would absorb.
    imu_rate_max_gap_s: float = 0.15
    # Late visual measurements up to this old (behind the newest event) are applied at their stamp.
    history_length_s: float = 2.0
    # Status: "degraded" without an accepted visual update for visual_timeout_s or an IMU silent for
    # imu_degraded_after_s; "stale" when an IMU is silent for imu_stale_after_s.
    visual_timeout_s: float = 5.0
    imu_degraded_after_s: float = 0.2
    imu_stale_after_s: float = 1.0
    # Start-up. Straight: relative yaw 0 with this sigma, the first IMU relative yaw is the bias.
    straight_start_yaw_sigma_deg: float = 1.0
    initial_rate_sigma_deg_s: float = 2.0
    # Visual start-up: wait (status "initialising") for a visual estimate with at least this
    # confidence, then relative yaw = visual yaw; fall back to straight after visual_init_timeout_s.
    init_yaw_from_visual: bool = False
    visual_init_min_confidence: float = 0.5
    visual_init_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        positive = (
            "angle_noise_deg_per_sqrt_s",
            "rate_noise_deg_s_per_sqrt_s",
            "bias_noise_deg_per_sqrt_s",
            "visual_sigma_at_full_confidence_deg",
            "visual_gate_chi2",
            "history_length_s",
            "straight_start_yaw_sigma_deg",
            "initial_rate_sigma_deg_s",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"FusionConfig.{name}: expected > 0, got {getattr(self, name)}")
        if len(self.imu_sigma_deg) != DIM_Z or min(self.imu_sigma_deg) <= 0.0:
            raise ConfigError(
                f"FusionConfig.imu_sigma_deg: expected 3 positive sigmas, got {self.imu_sigma_deg}"
            )
        if not 0.0 < self.visual_min_confidence <= 1.0:
            raise ConfigError("FusionConfig.visual_min_confidence: expected in (0, 1]")


@dataclass(frozen=True, eq=False)
class FusionOutput:
    """The fused articulation at stamp_ns.

    Angles of R_tractor_from_trailer (ZYX, degrees) and their rates (deg/s); covariance (7, 7) in the
    state order of eq. 3.16 (deg^2, deg^2/s, deg^2/s^2); yaw_bias_deg (IMU relative yaw minus the true
    one); rotations (3, 3) for the renderer.
    """

    stamp_ns: int
    roll_rel_deg: float
    pitch_rel_deg: float
    yaw_rel_deg: float
    roll_rate_deg_s: float
    pitch_rate_deg_s: float
    yaw_rate_deg_s: float
    yaw_bias_deg: float
    covariance: Matrix
    R_tractor_from_trailer: Matrix
    R_bev_from_tractor: Matrix
    R_bev_from_trailer: Matrix
    status: Status


def transition_matrix(dt_s: float, config: FusionConfig) -> Matrix:
    """F_k of eq. 3.19 for a time step dt_s (7, 7)."""
    F = np.eye(DIM_X)
    F[ROLL, ROLL_RATE] = F[PITCH, PITCH_RATE] = F[YAW, YAW_RATE] = dt_s
    F[ROLL_RATE, ROLL] = F[PITCH_RATE, PITCH] = -config.roll_pitch_stiffness_per_s2 * dt_s
    F[ROLL_RATE, ROLL_RATE] = F[PITCH_RATE, PITCH_RATE] = 1.0 - config.roll_pitch_damping_per_s * dt_s
    F[YAW_RATE, YAW_RATE] = 1.0 - config.yaw_damping_per_s * dt_s
    return F


def process_noise(dt_s: float, config: FusionConfig) -> Matrix:
    """Q_k (7, 7): diagonal, density**2 * dt_s per state."""
    angle = config.angle_noise_deg_per_sqrt_s**2 * dt_s
    rate = config.rate_noise_deg_s_per_sqrt_s**2 * dt_s
    bias = config.bias_noise_deg_per_sqrt_s**2 * dt_s
    return np.diag([angle, angle, angle, rate, rate, rate, bias])


def imu_measurement_noise(config: FusionConfig) -> Matrix:
    """R_imu (3, 3), deg^2, from the configured sigmas (Table 3.3)."""
    return np.diag(np.square(np.asarray(config.imu_sigma_deg, dtype=np.float64)))


def visual_sigma_deg(confidence: float, config: FusionConfig) -> float:
    """Visual sigma (deg) of a measurement with confidence in (0, 1]: sigma_full / sqrt(confidence)."""
    return config.visual_sigma_at_full_confidence_deg / math.sqrt(min(1.0, confidence))


def visual_measurement_noise(measurement: VisualMeasurement, config: FusionConfig) -> Matrix | None:
    """R_vis (3, 3) deg^2 of a visual measurement; None when its covariance is unusable.

    Its covariance_rad2 in deg^2 when given (symmetrised; None unless finite and positive definite),
    else visual_sigma_deg(confidence)**2 on all three axes.
    """
    if measurement.covariance_rad2 is None:
        return np.eye(DIM_Z) * visual_sigma_deg(measurement.confidence, config) ** 2
    covariance = np.asarray(measurement.covariance_rad2, dtype=np.float64)
    if not np.all(np.isfinite(covariance)):
        return None
    R = 0.5 * (covariance + covariance.T) * DEG2_PER_RAD2
    if not np.linalg.eigvalsh(R)[0] > 0.0:
        return None
    return R


def relative_rpy_deg(R_world_from_tractor: ArrayLike, R_world_from_trailer: ArrayLike) -> Vector:
    """(roll, pitch, yaw) deg of R_tractor_from_trailer = R_world_from_tractor.T @ R_world_from_trailer."""
    return np.array(rpy_deg_from_matrix(relative_rotation(R_world_from_tractor, R_world_from_trailer)))


def imu_relative_measurement_deg(
    R_world_from_tractor: Matrix, R_trailer_world_from_trailer: Matrix, yaw_bias_deg: float
) -> Vector:
    """z (3,) of the IMU update: roll, pitch, yaw (deg) of the relative rotation, yaw row = yaw_rel + bias.

    The two IMUs have their own yaw references (no magnetometer): R_trailer_world = Rz(bias) @
    R_tractor_world. Composing R_world_from_tractor.T @ R_trailer_world_from_trailer directly turns a
    large bias into a rotation about the tractor's tilted up axis, which leaks into relative roll and
    pitch (degrees when the bias is ~100 deg and the tractor tilted by 2). So the trailer's orientation
    is first brought into the tractor IMU's reference with the current bias estimate, composed on
    SO(3), and the estimate added back to the yaw: z_yaw = yaw_rel + bias to first order in the bias
    error, which is what H_imu (eq. 3.20) models.
    """
    R_world_from_trailer = rot_z(-math.radians(yaw_bias_deg)) @ R_trailer_world_from_trailer
    z = relative_rpy_deg(R_world_from_tractor, R_world_from_trailer)
    z[2] = wrap_deg(z[2] + yaw_bias_deg)
    return z


def yaw_reference_offset_deg(
    R_world_from_tractor: Matrix, R_trailer_world_from_trailer: Matrix, R_tractor_from_trailer: Matrix
) -> float:
    """The trailer IMU's yaw reference relative to the tractor IMU's (deg), given an articulation.

    The yaw b of Rz(b) = R_trailer_world_from_trailer @ R_tractor_from_trailer.T @ R_world_from_tractor.T.
    """
    R_offset = R_trailer_world_from_trailer @ R_tractor_from_trailer.T @ R_world_from_tractor.T
    return math.degrees(math.atan2(R_offset[1, 0], R_offset[0, 0]))


def _wrap_state(kf: KalmanFilter) -> None:
    kf.x[YAW, 0] = wrap_deg(kf.x[YAW, 0])
    kf.x[YAW_BIAS, 0] = wrap_deg(kf.x[YAW_BIAS, 0])


def _unwrapped_measurement(kf: KalmanFilter, z: Vector, H: Matrix) -> Matrix:
    """z as a column with its yaw moved next to (Hx)_yaw, so filterpy's z - Hx is the wrapped innovation."""
    hx = H @ kf.x
    z_col = z.reshape(DIM_Z, 1).copy()
    z_col[2, 0] = hx[2, 0] + wrap_deg(z_col[2, 0] - hx[2, 0])
    return z_col


@dataclass(frozen=True, slots=True)
class _ImuPair:
    """A tractor and a trailer IMU orientation, each in its own IMU's world, stamped with the later."""

    stamp_ns: int
    R_world_from_tractor: Matrix
    R_trailer_world_from_trailer: Matrix


def straight_articulation(pair: _ImuPair) -> Matrix:
    """R_tractor_from_trailer of a vehicle standing straight, as the IMU pair sees its bodies' tilts.

    Straight means the trailer heads where the tractor heads (equal level-plane headings, the ZYX
    yaws); each body's roll and pitch are gravity-referenced, so the IMUs know them. On ground that
    tilts differently under the two bodies this is not the identity: its yaw angle is not zero.
    """
    roll_rad, pitch_rad, _ = rpy_from_matrix(pair.R_trailer_world_from_trailer)
    tractor_yaw_rad = rpy_from_matrix(pair.R_world_from_tractor)[2]
    return pair.R_world_from_tractor.T @ matrix_from_rpy(roll_rad, pitch_rad, tractor_yaw_rad)


@dataclass(slots=True)
class _Event:
    """One measurement event of the history, with the filter's posterior after it.

    IMU events keep the raw pair: their z depends on the bias estimate at the time they are applied,
    so a replay after a late visual measurement recomputes it exactly as in-order processing would.
    """

    stamp_ns: int
    kind: Literal["imu", "vis"]
    R: Matrix
    pair: _ImuPair | None = None
    z: Vector | None = None
    x: Matrix | None = None
    P: Matrix | None = None
    gate_rejections_in_row: int = 0
    accepted: bool = True


class ArticulationFilter:
    """The 7-state articulation filter. Feed `ImuSample`s and `VisualMeasurement`s; read `FusionOutput`s.

    IMU samples of the two bodies are paired (stamps within imu_pair_max_skew_s, each used once); each
    pair is one predict + IMU update at the later stamp. Visual measurements are applied at their own
    stamp (rolled back and replayed when late) and gated.
    """

    def __init__(self, config: FusionConfig | None = None) -> None:
        self.config = config or FusionConfig()
        # Imported here: filterpy imports scipy.stats (1-2 s), which the services that only read the
        # filter's outputs (FusionOutput, via the adapters) should not pay at every (re)start.
        from filterpy.kalman import KalmanFilter

        self.kf = KalmanFilter(dim_x=DIM_X, dim_z=DIM_Z)
        self._R_imu = imu_measurement_noise(self.config)
        self._history: deque[_Event] = deque()
        self._latest: dict[str, ImuSample] = {}
        self._previous: dict[str, ImuSample] = {}
        self._used: dict[str, bool] = {}
        self._initialised = False
        # Start-up buffers: the first IMU pair, and recent pairs while waiting for a visual estimate.
        self._first_pair: _ImuPair | None = None
        self._pending_pairs: deque[_ImuPair] = deque()
        self._start_stamp_ns: int | None = None
        self._last_visual_accepted_ns: int | None = None
        self._tractor_for_output: ImuSample | None = None
        # Counters (diagnostics, the bench prints them).
        self.imu_steps = 0
        self.visual_accepted = 0
        self.visual_rejected = 0
        self.visual_too_old = 0
        self.visual_low_confidence = 0
        self.visual_invalid_covariance = 0

    # ---- public --------------------------------------------------------------------------------------
    @property
    def initialised(self) -> bool:
        return self._initialised

    def process_imu(self, sample: ImuSample) -> FusionOutput | None:
        """Take one IMU sample; when it completes a tractor/trailer pair, step and return the output."""
        body = sample.frame_id
        if body not in BODIES:
            return None
        if body in self._latest:
            self._previous[body] = self._latest[body]
        self._latest[body] = sample
        self._used[body] = False
        other = "trailer" if body == "tractor" else "tractor"
        partner = self._latest.get(other)
        if partner is None or self._used.get(other, True):
            return None
        max_skew_ns = round(self.config.imu_pair_max_skew_s * NS_PER_S)
        if abs(sample.stamp_ns - partner.stamp_ns) > max_skew_ns:
            self._used[other] = True  # too old to pair with anything newer
            return None
        self._used[body] = self._used[other] = True
        tractor, trailer = (sample, partner) if body == "tractor" else (partner, sample)
        stamp_ns = max(tractor.stamp_ns, trailer.stamp_ns)
        R_tractor, tractor_exact = self._orientation_at(tractor, stamp_ns)
        R_trailer, trailer_exact = self._orientation_at(trailer, stamp_ns)
        if not self._initialised and not (tractor_exact and trailer_exact):
            return None  # the start-up's bias would keep the skew: wait for a pair that is carried over
        pair = _ImuPair(stamp_ns, R_tractor, R_trailer)
        self._tractor_for_output = tractor
        if not self._initialised:
            return self._initialising_pair(pair)
        self._apply_event(_Event(pair.stamp_ns, "imu", self._R_imu, pair=pair))
        self.imu_steps += 1
        return self.output(pair.stamp_ns)

    def _orientation_at(self, sample: ImuSample, stamp_ns: int) -> tuple[Matrix, bool]:
        """R_world_from_body of a sample carried forward to stamp_ns at the body's last rate, and
        whether that is exact (same stamp, or carried); False: the sample as it is, no rate known."""
        R = sample.R_world_from_body
        if stamp_ns == sample.stamp_ns:
            return R, True
        previous = self._previous.get(sample.frame_id)
        gap_s = math.inf if previous is None else (sample.stamp_ns - previous.stamp_ns) / NS_PER_S
        if previous is None or not 0.0 < gap_s <= self.config.imu_rate_max_gap_s:
            return R, False
        # Body-frame rate from the last two samples, applied over the skew (constant rate).
        rotvec_per_s = so3_log(previous.R_world_from_body.T @ R) / gap_s
        return np.asarray(R @ so3_exp(rotvec_per_s * (stamp_ns - sample.stamp_ns) / NS_PER_S)), True

    def process_visual(self, measurement: VisualMeasurement) -> FusionOutput | None:
        """Take one visual estimate (applied at its own stamp, also when late); the refreshed output."""
        if not is_rotation(measurement.R_tractor_from_trailer):
            self.visual_rejected += 1
            return None
        if not measurement.confidence >= self.config.visual_min_confidence:
            self.visual_low_confidence += 1
            return None
        R_vis = visual_measurement_noise(measurement, self.config)
        if R_vis is None:
            self.visual_invalid_covariance += 1
            return None
        z = np.array(rpy_deg_from_matrix(measurement.R_tractor_from_trailer))
        if not self._initialised:
            if (
                self.config.init_yaw_from_visual
                and self._pending_pairs
                and measurement.confidence >= self.config.visual_init_min_confidence
            ):
                return self._initialise_from_visual(measurement, math.sqrt(R_vis[YAW, YAW]))
            return None
        if measurement.stamp_ns < self._history[0].stamp_ns:
            self.visual_too_old += 1
            return None
        event = _Event(measurement.stamp_ns, "vis", R_vis, z=z)
        newest_ns = self._history[-1].stamp_ns
        if measurement.stamp_ns >= newest_ns:
            self._apply_event(event)
        else:
            self._insert_late(event)
        return self.output(max(newest_ns, measurement.stamp_ns))

    def output(self, now_ns: int | None = None) -> FusionOutput | None:
        """The current estimate (the posterior of the newest event) with the status at now_ns."""
        if not self._initialised or self._tractor_for_output is None:
            return None
        newest_ns = self._history[-1].stamp_ns
        x = self.kf.x[:, 0]
        R_tractor_from_trailer = matrix_from_rpy_deg(x[ROLL], x[PITCH], x[YAW])
        tractor = self._tractor_for_output
        # Eq. 3.29: the BEV frame has the tractor's heading, so its yaw is 0.
        R_bev_from_tractor = matrix_from_rpy_deg(tractor.roll_deg, tractor.pitch_deg, 0.0)
        return FusionOutput(
            stamp_ns=newest_ns,
            roll_rel_deg=float(x[ROLL]),
            pitch_rel_deg=float(x[PITCH]),
            yaw_rel_deg=float(x[YAW]),
            roll_rate_deg_s=float(x[ROLL_RATE]),
            pitch_rate_deg_s=float(x[PITCH_RATE]),
            yaw_rate_deg_s=float(x[YAW_RATE]),
            yaw_bias_deg=float(x[YAW_BIAS]),
            covariance=self.kf.P.copy(),
            R_tractor_from_trailer=R_tractor_from_trailer,
            R_bev_from_tractor=R_bev_from_tractor,
            R_bev_from_trailer=R_bev_from_tractor @ R_tractor_from_trailer,
            status=self.status(newest_ns if now_ns is None else now_ns),
        )

    def status(self, now_ns: int) -> Status:
        """initialising | stale (an IMU silent > imu_stale_after_s) | degraded | ok, at now_ns."""
        if not self._initialised:
            return "initialising"
        cfg = self.config
        ages_s = [
            (now_ns - self._latest[body].stamp_ns) / NS_PER_S if body in self._latest else math.inf
            for body in BODIES
        ]
        if max(ages_s) > cfg.imu_stale_after_s:
            return "stale"
        if max(ages_s) > cfg.imu_degraded_after_s:
            return "degraded"
        reference_ns = self._last_visual_accepted_ns
        if reference_ns is None:
            reference_ns = self._start_stamp_ns if self._start_stamp_ns is not None else now_ns
        if (now_ns - reference_ns) / NS_PER_S > cfg.visual_timeout_s:
            return "degraded"
        return "ok"

    # ---- start-up ------------------------------------------------------------------------------------
    def _initialising_pair(self, pair: _ImuPair) -> FusionOutput | None:
        """Start-up: straight at once, or wait for a visual estimate (pairs buffered meanwhile)."""
        cfg = self.config
        if self._first_pair is None:
            self._first_pair = pair
        if not cfg.init_yaw_from_visual:
            self._initialise(pair, straight_articulation(pair), cfg.straight_start_yaw_sigma_deg)
            return self.output(pair.stamp_ns)
        self._pending_pairs.append(pair)
        horizon_ns = pair.stamp_ns - round(cfg.history_length_s * NS_PER_S)
        while self._pending_pairs[0].stamp_ns < horizon_ns:
            self._pending_pairs.popleft()
        if pair.stamp_ns - self._first_pair.stamp_ns < round(cfg.visual_init_timeout_s * NS_PER_S):
            return None
        # No confident visual estimate in time: assume the vehicle started straight.
        first = self._first_pair
        self._initialise(first, straight_articulation(first), cfg.straight_start_yaw_sigma_deg)
        self._replay_pending(after_ns=first.stamp_ns)
        return self.output(pair.stamp_ns)

    def _initialise_from_visual(
        self, measurement: VisualMeasurement, sigma_deg: float
    ) -> FusionOutput | None:
        """Initialise at the buffered IMU pair nearest the visual stamp, then replay the later pairs."""
        nearest = min(self._pending_pairs, key=lambda pair: abs(pair.stamp_ns - measurement.stamp_ns))
        self._initialise(nearest, np.asarray(measurement.R_tractor_from_trailer, dtype=np.float64), sigma_deg)
        self._last_visual_accepted_ns = nearest.stamp_ns
        self.visual_accepted += 1
        self._replay_pending(after_ns=nearest.stamp_ns)
        return self.output()

    def _replay_pending(self, after_ns: int) -> None:
        for pair in self._pending_pairs:
            if pair.stamp_ns > after_ns:
                self._apply_event(_Event(pair.stamp_ns, "imu", self._R_imu, pair=pair))
                self.imu_steps += 1
        self._pending_pairs.clear()

    def _initialise(
        self, pair: _ImuPair, R_tractor_from_trailer_assumed: Matrix, yaw_sigma_deg: float
    ) -> None:
        """Prior from one IMU pair and an assumed articulation (identity = straight, or visual).

        bias = the yaw reference offset that makes the pair agree with the assumed articulation;
        roll / pitch from the IMU pair; yaw_rel = the assumed yaw with sigma yaw_sigma_deg. yaw + bias
        is known to the IMU noise, so their covariance is set anti-correlated.
        """
        cfg = self.config
        yaw_assumed_deg = rpy_deg_from_matrix(R_tractor_from_trailer_assumed)[2]
        bias_deg = yaw_reference_offset_deg(
            pair.R_world_from_tractor, pair.R_trailer_world_from_trailer, R_tractor_from_trailer_assumed
        )
        # z depends weakly on the bias (through the tractor's tilt): a few fixed-point steps make the
        # first measurement agree exactly with yaw_rel = the assumed yaw.
        for _ in range(_INIT_BIAS_ITERATIONS):
            z = imu_relative_measurement_deg(
                pair.R_world_from_tractor, pair.R_trailer_world_from_trailer, bias_deg
            )
            bias_deg = wrap_deg(bias_deg + wrap_deg(float(z[2]) - bias_deg - yaw_assumed_deg))
        z = imu_relative_measurement_deg(
            pair.R_world_from_tractor, pair.R_trailer_world_from_trailer, bias_deg
        )
        r_roll, r_pitch, r_yaw = (s * s for s in cfg.imu_sigma_deg)
        x = np.zeros(DIM_X)
        x[ROLL], x[PITCH] = z[0], z[1]
        x[YAW] = wrap_deg(yaw_assumed_deg)
        x[YAW_BIAS] = wrap_deg(bias_deg)
        P = np.zeros((DIM_X, DIM_X))
        P[ROLL, ROLL], P[PITCH, PITCH] = r_roll, r_pitch
        rate_var = cfg.initial_rate_sigma_deg_s**2
        P[ROLL_RATE, ROLL_RATE] = P[PITCH_RATE, PITCH_RATE] = P[YAW_RATE, YAW_RATE] = rate_var
        yaw_var = yaw_sigma_deg**2
        P[YAW, YAW] = yaw_var
        P[YAW_BIAS, YAW_BIAS] = yaw_var + r_yaw
        P[YAW, YAW_BIAS] = P[YAW_BIAS, YAW] = -yaw_var
        self.kf.x = x.reshape(DIM_X, 1)
        self.kf.P = P
        self._initialised = True
        self._start_stamp_ns = pair.stamp_ns
        self._history.clear()
        self._history.append(
            _Event(pair.stamp_ns, "imu", self._R_imu, pair=pair, z=z, x=self.kf.x.copy(), P=P.copy())
        )

    # ---- steps and history ---------------------------------------------------------------------------
    def _step(self, event: _Event, previous: _Event) -> None:
        """Predict from previous.stamp to event.stamp, then update with event (gated when visual)."""
        cfg = self.config
        dt_s = (event.stamp_ns - previous.stamp_ns) / NS_PER_S
        if dt_s > 0.0:
            self.kf.predict(F=transition_matrix(dt_s, cfg), Q=process_noise(dt_s, cfg))
        rejections = previous.gate_rejections_in_row
        if event.kind == "imu":
            assert event.pair is not None
            H = H_IMU
            event.z = imu_relative_measurement_deg(
                event.pair.R_world_from_tractor,
                event.pair.R_trailer_world_from_trailer,
                float(self.kf.x[YAW_BIAS, 0]),
            )
            z_col = _unwrapped_measurement(self.kf, event.z, H)
            event.gate_rejections_in_row = rejections
        else:
            assert event.z is not None
            H = H_VIS
            z_col = _unwrapped_measurement(self.kf, event.z, H)
            y = z_col - H @ self.kf.x
            S = H @ self.kf.P @ H.T + event.R
            d2 = float((y.T @ np.linalg.solve(S, y))[0, 0])
            if d2 > cfg.visual_gate_chi2 and rejections < cfg.visual_gate_reset_count:
                event.accepted = False
                event.gate_rejections_in_row = rejections + 1
                return
            event.accepted = True
            event.gate_rejections_in_row = 0
        self.kf.update(z_col, R=event.R, H=H)
        _wrap_state(self.kf)

    def _record(self, event: _Event) -> None:
        event.x = self.kf.x.copy()
        event.P = self.kf.P.copy()

    def _apply_event(self, event: _Event) -> None:
        self._step(event, self._history[-1])
        self._record(event)
        self._history.append(event)
        self._count_visual(event)
        self._trim_history()

    def _count_visual(self, event: _Event) -> None:
        if event.kind != "vis":
            return
        if event.accepted:
            self.visual_accepted += 1
            if self._last_visual_accepted_ns is None or event.stamp_ns > self._last_visual_accepted_ns:
                self._last_visual_accepted_ns = event.stamp_ns
        else:
            self.visual_rejected += 1

    def _insert_late(self, event: _Event) -> None:
        """Roll back to the posterior just before event.stamp, apply it, replay the later events."""
        history = list(self._history)
        index = bisect.bisect_right([e.stamp_ns for e in history], event.stamp_ns)  # after equal stamps
        anchor = history[index - 1]
        assert anchor.x is not None and anchor.P is not None
        self.kf.x = anchor.x.copy()
        self.kf.P = anchor.P.copy()
        replay = [event, *history[index:]]
        previous = anchor
        for e in replay:
            self._step(e, previous)
            self._record(e)
            previous = e
        self._count_visual(event)
        self._history = deque([*history[:index], *replay])
        self._trim_history()

    def _trim_history(self) -> None:
        horizon_ns = self._history[-1].stamp_ns - round(self.config.history_length_s * NS_PER_S)
        while len(self._history) > 1 and self._history[1].stamp_ns <= horizon_ns:
            self._history.popleft()
