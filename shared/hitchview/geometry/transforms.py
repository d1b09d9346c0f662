"""Rigid transforms as 4x4 homogeneous matrices named `T_a_from_b` (maps b coordinates into a)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Matrix4 = NDArray[np.float64]


def make_transform(R_a_from_b: ArrayLike, t_a_from_b: ArrayLike) -> Matrix4:
    """T_a_from_b from its rotation (3x3) and the position of b's origin in a (3,)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R_a_from_b, dtype=np.float64)
    T[:3, 3] = np.asarray(t_a_from_b, dtype=np.float64).reshape(3)
    return T


def translation(t: ArrayLike) -> Matrix4:
    """A pure translation."""
    return make_transform(np.eye(3), t)


def invert(T_a_from_b: ArrayLike) -> Matrix4:
    """T_b_from_a, using R.T rather than a general matrix inverse."""
    T = np.asarray(T_a_from_b, dtype=np.float64)
    R = T[:3, :3]
    t = T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def transform_points(T_a_from_b: ArrayLike, points_in_b: ArrayLike) -> NDArray[np.float64]:
    """Apply T_a_from_b to points (..., 3) in b; returns points (..., 3) in a."""
    T = np.asarray(T_a_from_b, dtype=np.float64)
    p = np.asarray(points_in_b, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def rotate_vectors(T_a_from_b: ArrayLike, vectors_in_b: ArrayLike) -> NDArray[np.float64]:
    """Rotate direction vectors (..., 3) from b into a (no translation)."""
    T = np.asarray(T_a_from_b, dtype=np.float64)
    return np.asarray(vectors_in_b, dtype=np.float64) @ T[:3, :3].T
