"""Weighted rotation averaging on SO(3) (seed eqs. 3.14-3.15): chordal L2 mean, Huber reweighting.

The chordal mean of rotations R_i with weights w_i is the rotation nearest (Frobenius) to sum w_i R_i,
its projection onto SO(3) by SVD. Huber reweighting turns it into a robust M-estimate: a rotation
whose residual angle exceeds `huber_threshold` standard deviations has its weight scaled by
threshold / residual, so a gross outlier pulls the mean by a bounded amount.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hitchview.geometry.rotations import angle_between

__all__ = ["RotationAverage", "chordal_mean", "huber_rotation_average"]

Matrix3 = NDArray[np.float64]

# Reweighting iterations: with a handful of rotations the weights settle in two or three.
HUBER_ITERATIONS = 5
# Residuals are divided by the rotation's sigma; this keeps a zero sigma from dividing by zero.
_MIN_SIGMA_RAD = 1e-9


def chordal_mean(rotations: Sequence[Matrix3], weights: ArrayLike) -> Matrix3:
    """The weighted chordal L2 mean (3, 3) of rotations (each (3, 3)) with weights >= 0, not all 0."""
    w = np.asarray(weights, dtype=np.float64)
    if len(rotations) == 0 or len(rotations) != len(w):
        raise ValueError(
            f"chordal_mean: expected as many weights as rotations, got {len(w)} and {len(rotations)}"
        )
    if np.any(w < 0.0) or not np.sum(w) > 0.0:
        raise ValueError("chordal_mean: expected weights >= 0 with a positive sum")
    M = np.einsum("i,ijk->jk", w, np.asarray(rotations, dtype=np.float64))
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)) or 1.0)])
    return np.asarray(U @ D @ Vt, dtype=np.float64)


@dataclass(frozen=True)
class RotationAverage:
    """The robust mean, each input's final weight (after Huber) and its residual angle (rad)."""

    R_mean: Matrix3
    weights: NDArray[np.float64]
    residuals_rad: NDArray[np.float64]

    @property
    def sigma_rad(self) -> float:
        """Standard deviation of the mean (rad): 1 / sqrt(sum of the final information weights)."""
        return float(1.0 / np.sqrt(np.sum(self.weights)))


def huber_rotation_average(
    rotations: Sequence[Matrix3], sigmas_rad: ArrayLike, huber_threshold: float
) -> RotationAverage:
    """Chordal mean with information weights 1 / sigma^2, Huber-reweighted on residual / sigma.

    rotations: (3, 3) each; sigmas_rad: each rotation's standard deviation (rad, > 0);
    huber_threshold: residuals beyond this many sigmas are down-weighted by threshold / (residual / sigma).
    """
    sigmas = np.maximum(np.asarray(sigmas_rad, dtype=np.float64), _MIN_SIGMA_RAD)
    information = 1.0 / sigmas**2
    weights = information.copy()
    R_mean = chordal_mean(rotations, weights)
    residuals = np.zeros(len(rotations))
    for _ in range(HUBER_ITERATIONS):
        residuals = np.array([angle_between(R_mean, R) for R in rotations])
        normalized = residuals / sigmas
        scale = np.where(normalized > huber_threshold, huber_threshold / np.maximum(normalized, 1e-12), 1.0)
        weights = information * scale
        R_mean = chordal_mean(rotations, weights)
    residuals = np.array([angle_between(R_mean, R) for R in rotations])
    return RotationAverage(R_mean, weights, residuals)
