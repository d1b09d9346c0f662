"""The visual articulation estimator: camera pairs -> per-pair rotations -> one robust estimate.

Per frame set: each pair of the vehicle file's `visual_pairs` gives R_tractor_from_trailer and a yaw
sigma by the configured method (`hitchview.visual.pairs`); the pairs and a temporal prior (the last
confident estimate, its sigma grown by the articulation rate the vehicle can reach) are combined by
the Huber-weighted chordal mean (eqs. 3.14-3.15). The result carries a covariance and a confidence
in (0, 1], the filter's measurement noise: confidence = (full_confidence_sigma_deg / sigma)^2, 1 at or
below that sigma (the filter's `visual_sigma_at_full_confidence_deg`, so the two agree).

An estimate is confident when some pair was used, its yaw sigma is at most confident_max_sigma_deg,
and two used pairs agree (or the prior settles which one is right).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import VehicleConfig
from hitchview.core.samples import VisualMeasurement
from hitchview.core.vocabulary import DECODE_SCALES, NS_PER_S
from hitchview.errors import ConfigError
from hitchview.geometry.rotations import rpy_deg_from_matrix, wrap_deg
from hitchview.visual.features import FEATURE_KINDS, FeatureKind, make_detector, norm_of
from hitchview.visual.pairs import (
    METHODS,
    Method,
    PairGeometry,
    PairResult,
    PairThresholds,
    estimate_pair,
    pair_features,
)
from hitchview.visual.rotation_average import huber_rotation_average

__all__ = ["PairReport", "VisualEstimate", "VisualEstimator", "VisualEstimatorSettings"]

Matrix3 = NDArray[np.float64]
# A decode scale is used where the source still has this many pixels per top-down cell (median over
# the cells the camera sees): coarser decoding would lose detail the grid keeps.
MIN_SOURCE_PX_PER_CELL = 1.0


@dataclass(frozen=True)
class VisualEstimatorSettings:
    """Every parameter of the estimator, units in the names (the service's settings carry them)."""

    method: Method = "topdown"
    features: FeatureKind = "orb"
    max_features: int = 1500
    # Lowe's ratio test and the mutual-best check of descriptor matches.
    ratio_test: float = 0.8
    cross_check: bool = True
    # Exit conditions (seed 3.4.2): a pair with fewer matches or inliers, or a lower inlier ratio, declines.
    min_matches: int = 12
    min_inliers: int = 10
    min_inlier_ratio: float = 0.25
    # RANSAC threshold of the image-space methods, pixels of the decoded image.
    ransac_threshold_px: float = 1.5
    # The top-down grid: cell size, RANSAC threshold in cells, extent around the hitch.
    topdown_m_per_px: float = 0.04
    topdown_threshold_cells: float = 3.0
    topdown_half_length_m: float = 6.0
    topdown_lateral_m: tuple[float, float] = (0.5, 6.0)
    # Decode scale of the input images (1, 2, 4, 8); None: the coarsest that keeps the grid's detail.
    decode_scale: int | None = None
    # Combination: Huber threshold in sigmas, a per-pair sigma floor (model error the residuals do
    # not show), the temporal prior's reach and the fastest articulation it allows for.
    huber_threshold_sigmas: float = 2.0
    pair_sigma_floor_deg: float = 0.05
    prior_max_age_s: float = 1.0
    articulation_rate_max_deg_s: float = 30.0
    # A pair further than this many sigmas (the prior's and its own) from the prior is not used.
    prior_gate_sigmas: float = 3.0
    # Two pairs disagreeing by more than this many combined sigmas (and at least min_disagreement_deg,
    # the false-confident bound of the bench) are a conflict; within it they are averaged.
    max_disagreement_sigmas: float = 4.0
    min_disagreement_deg: float = 2.0
    # Confidence and the confident flag.
    full_confidence_sigma_deg: float = 0.5
    confident_max_sigma_deg: float = 1.0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"visual method: expected one of {', '.join(METHODS)}, got {self.method!r}")
        if self.features not in FEATURE_KINDS:
            raise ConfigError(
                f"visual features: expected one of {', '.join(FEATURE_KINDS)}, got {self.features!r}"
            )
        if self.decode_scale is not None and self.decode_scale not in DECODE_SCALES:
            raise ConfigError(
                f"visual decode_scale: expected one of {DECODE_SCALES} or None, got {self.decode_scale}"
            )
        positive = (
            "ransac_threshold_px",
            "topdown_m_per_px",
            "topdown_threshold_cells",
            "full_confidence_sigma_deg",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"visual {name}: expected > 0, got {getattr(self, name)}")
        near_m, far_m = self.topdown_lateral_m
        if not 0.0 <= near_m < far_m:
            raise ConfigError(
                "visual topdown_lateral_m: expected [near, far] with 0 <= near < far, "
                f"got {self.topdown_lateral_m}"
            )

    def thresholds(self) -> PairThresholds:
        return PairThresholds(
            min_matches=self.min_matches,
            min_inliers=self.min_inliers,
            min_inlier_ratio=self.min_inlier_ratio,
            ransac_threshold_px=self.ransac_threshold_px,
            topdown_ransac_threshold_m=self.topdown_threshold_cells * self.topdown_m_per_px,
            ratio_test=self.ratio_test,
            cross_check=self.cross_check,
        )


@dataclass(frozen=True)
class PairReport:
    """One pair in an estimate: its result, and whether (with what weight) the combination used it."""

    result: PairResult
    used: bool
    weight: float = 0.0


@dataclass(frozen=True)
class VisualEstimate:
    """One estimate. R_tractor_from_trailer is None when no pair gave a measurement.

    covariance_rad2: (3, 3) over (roll, pitch, yaw); roll / pitch unobserved by the yaw-only methods.
    """

    stamp_ns: int
    method: Method
    R_tractor_from_trailer: Matrix3 | None
    confidence: float
    confident: bool
    sigma_yaw_deg: float
    covariance_rad2: Matrix3 | None
    pairs: tuple[PairReport, ...]
    reason: str = ""

    @property
    def rpy_deg(self) -> tuple[float, float, float]:
        if self.R_tractor_from_trailer is None:
            return (math.nan, math.nan, math.nan)
        return rpy_deg_from_matrix(self.R_tractor_from_trailer)

    def measurement(self) -> VisualMeasurement | None:
        """The filter's input (yaw from the images, roll / pitch left to the IMUs by the covariance),
        or None when there is no estimate."""
        if self.R_tractor_from_trailer is None:
            return None
        return VisualMeasurement(
            self.stamp_ns, self.R_tractor_from_trailer, self.confidence, covariance_rad2=self.covariance_rad2
        )

    def summary(self) -> dict[str, object]:
        """The `hitchview visual estimate --json` document."""
        roll, pitch, yaw = self.rpy_deg
        return {
            "yaw_deg": _rounded(yaw),
            "pitch_deg": _rounded(pitch),
            "roll_deg": _rounded(roll),
            "confident": self.confident,
            "confidence": round(self.confidence, 4),
            "sigma_yaw_deg": _rounded(self.sigma_yaw_deg),
            "method": self.method,
            "pairs": {
                report.result.name: {
                    "yaw_deg": _rounded(report.result.yaw_deg),
                    "inliers": report.result.inliers,
                    "matches": report.result.matches,
                    "used": report.used,
                    "sigma_yaw_deg": _rounded(report.result.sigma_yaw_deg),
                    **({"reason": report.result.reason} if report.result.reason else {}),
                }
                for report in self.pairs
            },
            **({"reason": self.reason} if self.reason else {}),
        }


def _rounded(value: float, digits: int = 4) -> float | None:
    return round(value, digits) if math.isfinite(value) else None


@dataclass
class _Prior:
    stamp_ns: int
    R_tractor_from_trailer: Matrix3
    sigma_yaw_deg: float


@dataclass
class VisualEstimator:
    """Estimates from sets of images (by camera id), keeping the temporal prior between calls."""

    vehicle: VehicleConfig
    settings: VisualEstimatorSettings = field(default_factory=VisualEstimatorSettings)
    _geometries: dict[float, list[PairGeometry]] = field(default_factory=dict, init=False)
    _prior: _Prior | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        if not self.vehicle.visual_pairs:
            raise ConfigError(
                f"vehicle {self.vehicle.name!r}: visual_pairs: expected at least one camera pair"
            )
        self._detector = make_detector(self.settings.features, self.settings.max_features)
        self._norm = norm_of(self.settings.features)
        self._thresholds = self.settings.thresholds()

    @property
    def camera_ids(self) -> tuple[str, ...]:
        """The cameras the estimator reads, in pair order."""
        ids: list[str] = []
        for pair in self.vehicle.visual_pairs:
            for cam in (pair.tractor_camera, pair.trailer_camera):
                if cam not in ids:
                    ids.append(cam)
        return tuple(ids)

    def decode_scale(self, camera_id: str) -> int:
        """The scale to decode this camera's images at (the setting, or the coarsest keeping detail)."""
        if self.settings.decode_scale is not None:
            return self.settings.decode_scale
        return self._auto_scales()[camera_id]

    def _auto_scales(self) -> dict[str, int]:
        if not hasattr(self, "_scales"):
            scales: dict[str, int] = {}
            for geometry in self.geometries(1.0):
                for side in (geometry.tractor, geometry.trailer):
                    scales[side.config.id] = _coarsest_scale(
                        side.topdown_map_x, side.topdown_map_y, side.topdown_mask
                    )
            self._scales = scales
        return self._scales

    def geometries(self, image_factor: float) -> list[PairGeometry]:
        """Each pair's tables for images resized by image_factor (built once per factor)."""
        key = round(image_factor, 6)
        if key not in self._geometries:
            s = self.settings
            self._geometries[key] = [
                PairGeometry.build(
                    self.vehicle,
                    pair,
                    image_factor=image_factor,
                    topdown_m_per_px=s.topdown_m_per_px,
                    topdown_half_length_m=s.topdown_half_length_m,
                    topdown_lateral_m=s.topdown_lateral_m,
                )
                for pair in self.vehicle.visual_pairs
            ]
        return self._geometries[key]

    def reset(self) -> None:
        """Forget the temporal prior (after a gap in the input)."""
        self._prior = None

    def estimate(self, images: Mapping[str, NDArray[np.uint8]], stamp_ns: int) -> VisualEstimate:
        """One estimate from images (BGR or grey, any decode scale) by camera id, captured at stamp_ns."""
        results = [
            self._pair(images, geometry_index) for geometry_index in range(len(self.vehicle.visual_pairs))
        ]
        return self._combine(results, stamp_ns)

    def _pair(self, images: Mapping[str, NDArray[np.uint8]], index: int) -> PairResult:
        pair = self.vehicle.visual_pairs[index]
        method = self.settings.method
        missing = [cam for cam in (pair.tractor_camera, pair.trailer_camera) if cam not in images]
        if missing:
            return PairResult(pair.name, method, 0, 0, reason=f"no image from {', '.join(missing)}")
        gray_a, gray_b = (_gray(images[cam]) for cam in (pair.tractor_camera, pair.trailer_camera))
        full_width = self.vehicle.camera(pair.tractor_camera).width
        factor = gray_a.shape[1] / full_width
        factor_b = gray_b.shape[1] / self.vehicle.camera(pair.trailer_camera).width
        if not math.isclose(factor, factor_b, rel_tol=1e-3):
            return PairResult(pair.name, method, 0, 0, reason="the pair's images are at different scales")
        geometry = self.geometries(factor)[index]
        expected = (geometry.tractor.model.height, geometry.tractor.model.width)
        if gray_a.shape != expected or gray_b.shape != (
            geometry.trailer.model.height,
            geometry.trailer.model.width,
        ):
            return PairResult(
                pair.name, method, 0, 0, reason=f"image size {gray_a.shape[::-1]}: expected {expected[::-1]}"
            )
        features_a, features_b = pair_features(method, geometry, self._detector, gray_a, gray_b)
        return estimate_pair(method, geometry, features_a, features_b, self._thresholds, self._norm)

    def _combine(self, results: list[PairResult], stamp_ns: int) -> VisualEstimate:
        """Pairs (and the prior) -> one estimate: pairs that agree are averaged; pairs that disagree
        grossly are settled by the prior (Huber drops the one far from it), or declined without one."""
        s = self.settings
        valid = [r for r in results if r.R_tractor_from_trailer is not None]
        prior = self._usable_prior(stamp_ns)
        used = np.ones(len(valid), bool)
        reason = ""
        sigmas_deg = np.array([math.hypot(r.sigma_yaw_deg, s.pair_sigma_floor_deg) for r in valid])
        rotations = [r.R_tractor_from_trailer for r in valid if r.R_tractor_from_trailer is not None]
        if prior is not None:
            # A pair far from the recent estimate (beyond what the articulation can have moved since)
            # is a wrong answer, however sure of itself: repetitive ground can fit a wrong rotation.
            prior_yaw_deg = rpy_deg_from_matrix(prior[0])[2]
            for index, result in enumerate(valid):
                gate_deg = s.prior_gate_sigmas * math.hypot(prior[1], sigmas_deg[index])
                if abs(wrap_deg(result.yaw_deg - prior_yaw_deg)) > gate_deg:
                    used[index] = False
                    reason = f"{result.name}: {result.yaw_deg:.1f} deg, far from the recent estimate"
        if len(valid) >= 2 and np.all(used) and not _agree(valid, sigmas_deg, s):
            if prior is None:
                used[:] = False
                reason = "the pairs disagree and there is no recent estimate to settle it"
            else:
                settled = huber_rotation_average(
                    [*rotations, prior[0]], np.radians([*sigmas_deg, prior[1]]), s.huber_threshold_sigmas
                )
                # A pair Huber kept at under half its weight disagrees with the rest: not used.
                used = settled.weights[: len(valid)] >= 0.5 / np.radians(sigmas_deg) ** 2
        if not valid or not np.any(used):
            reports = tuple(PairReport(r, False) for r in results)
            if not reason:
                reason = "; ".join(f"{r.name}: {r.reason}" for r in results if r.reason) or "no pair used"
            return VisualEstimate(stamp_ns, s.method, None, 0.0, False, math.inf, None, reports, reason)
        kept = [rot for rot, keep in zip(rotations, used, strict=True) if keep]
        kept_sigmas = list(sigmas_deg[used])
        if prior is not None:
            kept.append(prior[0])
            kept_sigmas.append(prior[1])
        final = huber_rotation_average(kept, np.radians(kept_sigmas), s.huber_threshold_sigmas)
        # The estimate's sigma comes from the pairs alone (the prior only steadies the mean), and is at
        # least half the spread of the pairs it used: independent sides disagreeing show the real error.
        pair_weights = final.weights[: int(np.sum(used))]
        sigma_yaw_deg = math.degrees(1.0 / math.sqrt(float(np.sum(pair_weights))))
        used_yaws = [r.yaw_deg for r, keep in zip(valid, used, strict=True) if keep]
        sigma_yaw_deg = max(sigma_yaw_deg, 0.5 * (max(used_yaws) - min(used_yaws)))
        confidence = min(1.0, (s.full_confidence_sigma_deg / sigma_yaw_deg) ** 2)
        confident = sigma_yaw_deg <= s.confident_max_sigma_deg
        roll_pitch_sigma_deg = min(
            r.sigma_roll_pitch_deg for r, keep in zip(valid, used, strict=True) if keep
        )
        covariance = np.diag(np.radians([roll_pitch_sigma_deg, roll_pitch_sigma_deg, sigma_yaw_deg]) ** 2)
        weights = iter(pair_weights)
        used_by_name = {r.name: bool(keep) for r, keep in zip(valid, used, strict=True)}
        reports = tuple(
            PairReport(r, True, float(next(weights))) if used_by_name.get(r.name) else PairReport(r, False)
            for r in results
        )
        estimate = VisualEstimate(
            stamp_ns,
            s.method,
            final.R_mean,
            confidence,
            confident,
            sigma_yaw_deg,
            covariance,
            reports,
            reason,
        )
        if confident:
            self._prior = _Prior(stamp_ns, final.R_mean, sigma_yaw_deg)
        return estimate

    def _usable_prior(self, stamp_ns: int) -> tuple[Matrix3, float] | None:
        prior = self._prior
        if prior is None:
            return None
        age_s = abs(stamp_ns - prior.stamp_ns) / NS_PER_S
        if age_s > self.settings.prior_max_age_s:
            return None
        return prior.R_tractor_from_trailer, math.hypot(
            prior.sigma_yaw_deg, self.settings.articulation_rate_max_deg_s * age_s
        )


def _agree(
    valid: list[PairResult], sigmas_deg: NDArray[np.float64], settings: VisualEstimatorSettings
) -> bool:
    """Whether the pairs' yaws lie within max_disagreement_sigmas combined sigmas (and at least
    min_disagreement_deg) of each other."""
    yaws = np.array([r.yaw_deg for r in valid])
    spread_deg = float(yaws.max() - yaws.min())
    combined_deg = float(np.sqrt(np.sum(sigmas_deg**2)))
    return spread_deg <= max(settings.max_disagreement_sigmas * combined_deg, settings.min_disagreement_deg)


def _gray(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    raise ValueError(f"image of shape {image.shape}: expected (H, W) grey or (H, W, 3) BGR")


def _coarsest_scale(map_x: NDArray[np.float32], map_y: NDArray[np.float32], mask: NDArray[np.uint8]) -> int:
    """The coarsest decode scale at which the median grid cell still spans MIN_SOURCE_PX_PER_CELL
    source pixels (at full scale), from the warp table's finite differences."""
    du = np.hypot(np.diff(map_x, axis=1)[:-1, :], np.diff(map_y, axis=1)[:-1, :])
    dv = np.hypot(np.diff(map_x, axis=0)[:, :-1], np.diff(map_y, axis=0)[:, :-1])
    seen = mask[:-1, :-1] > 0
    if not np.any(seen):
        return 1
    # The finer direction decides: a cell that is 4 px wide but 1 px tall cannot lose a factor 2.
    px_per_cell = float(np.median(np.minimum(du, dv)[seen]))
    best = 1
    for scale in DECODE_SCALES:
        if px_per_cell / scale >= MIN_SOURCE_PX_PER_CELL:
            best = max(best, scale)
    return best
