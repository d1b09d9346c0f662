"""Rotations on SO(3).

Conventions (../shared/conventions.md, README "Conventions"):
- roll about x, pitch about y, yaw about z, composed R = Rz(yaw) @ Ry(pitch) @ Rx(roll) (intrinsic ZYX);
- in FLU body frames positive pitch is nose down, positive roll is right side down;
- `R_a_from_b` maps vectors expressed in frame b into frame a.

Angles are radians unless the name says `_deg`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Matrix3 = NDArray[np.float64]

# Below this angle so3_exp / so3_log use series expansions instead of dividing by sin(angle).
_SMALL_ANGLE_RAD = 1e-8
# Tolerance of is_rotation: orthonormality and determinant within this of the identity.
ROTATION_TOLERANCE = 1e-6
FULL_TURN_DEG = 360.0
HALF_TURN_DEG = 180.0

# Optical frame (x right, y down, z forward) expressed in a FLU body frame looking forward:
# columns are the optical axes in FLU.
R_FLU_FROM_OPTICAL: Matrix3 = np.array(
    [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
)


def rot_x(angle_rad: float) -> Matrix3:
    """Rotation about the x axis by `angle_rad` (right-handed)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> Matrix3:
    """Rotation about the y axis by `angle_rad` (right-handed)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> Matrix3:
    """Rotation about the z axis by `angle_rad` (right-handed)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def matrix_from_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Matrix3:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll): a body's orientation, R_world_from_body."""
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def matrix_from_rpy_deg(roll_deg: float, pitch_deg: float, yaw_deg: float) -> Matrix3:
    """`matrix_from_rpy` with angles in degrees."""
    return matrix_from_rpy(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))


def rpy_from_matrix(R: ArrayLike) -> tuple[float, float, float]:
    """Inverse of `matrix_from_rpy`: (roll, pitch, yaw) in radians, pitch in [-pi/2, pi/2].

    At gimbal lock (|pitch| = 90 deg) roll is set to 0 and yaw absorbs the rest.
    """
    m = np.asarray(R, dtype=np.float64)
    sin_pitch = -m[2, 0]
    pitch = math.asin(max(-1.0, min(1.0, sin_pitch)))
    if abs(sin_pitch) > 1.0 - 1e-12:
        roll = 0.0
        yaw = math.atan2(-m[0, 1], m[1, 1])
    else:
        roll = math.atan2(m[2, 1], m[2, 2])
        yaw = math.atan2(m[1, 0], m[0, 0])
    return roll, pitch, yaw


def rpy_deg_from_matrix(R: ArrayLike) -> tuple[float, float, float]:
    """`rpy_from_matrix` in degrees."""
    roll, pitch, yaw = rpy_from_matrix(R)
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def hat(v: ArrayLike) -> Matrix3:
    """Skew-symmetric matrix of a 3-vector: hat(a) @ b == cross(a, b)."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def so3_exp(rotvec: ArrayLike) -> Matrix3:
    """Rotation matrix of an axis-angle vector (Rodrigues)."""
    w = np.asarray(rotvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(w))
    W = hat(w)
    if theta < _SMALL_ANGLE_RAD:
        return np.eye(3) + W + 0.5 * (W @ W)
    a = math.sin(theta) / theta
    b = (1.0 - math.cos(theta)) / (theta * theta)
    return np.eye(3) + a * W + b * (W @ W)


def so3_log(R: ArrayLike) -> NDArray[np.float64]:
    """Axis-angle vector (3,) of a rotation matrix, angle in [0, pi]."""
    m = np.asarray(R, dtype=np.float64)
    cos_theta = max(-1.0, min(1.0, (np.trace(m) - 1.0) / 2.0))
    theta = math.acos(cos_theta)
    vee = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    if theta < _SMALL_ANGLE_RAD:
        return 0.5 * vee
    if math.pi - theta < 1e-6:
        # Near pi the antisymmetric part vanishes; take the axis from the symmetric part.
        B = (m + np.eye(3)) / 2.0
        axis = np.sqrt(np.clip(np.diag(B), 0.0, None))
        i = int(np.argmax(axis))
        axis = B[:, i] / math.sqrt(B[i, i])
        if vee @ axis < 0.0:
            axis = -axis
        return theta * axis / np.linalg.norm(axis)
    return theta / (2.0 * math.sin(theta)) * vee


def angle_between(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Geodesic angle (radians) between two rotations.

    atan2 of the relative rotation's sine (half its antisymmetric part) and cosine (from its
    trace): exact at every angle, unlike acos near 0 or pi, and a fifth of so3_log's cost (the
    renderer asks it for every camera every frame).
    """
    m = (np.asarray(R_a, dtype=np.float64).T @ np.asarray(R_b, dtype=np.float64)).tolist()
    sin_2 = math.hypot(m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1])
    cos_2 = m[0][0] + m[1][1] + m[2][2] - 1.0
    return math.atan2(sin_2, cos_2)


def is_rotation(R: ArrayLike, tol: float = ROTATION_TOLERANCE) -> bool:
    """True when R is a 3x3 proper rotation: R.T @ R == I and det(R) == +1 within `tol`."""
    m = np.asarray(R, dtype=np.float64)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        return False
    return bool(np.allclose(m.T @ m, np.eye(3), atol=tol) and abs(np.linalg.det(m) - 1.0) < tol)


def R_body_from_optical(yaw_deg: float, pitch_down_deg: float, roll_deg: float = 0.0) -> Matrix3:
    """Camera mounting rotation: Rz(yaw) @ R_FLU_FROM_OPTICAL @ Rx(-pitch_down) @ Rz(roll).

    yaw is the heading of the optical axis in the body (0 forward, +90 left), pitch_down the tilt
    below the horizon, roll a rotation about the optical axis (positive turns the image clockwise
    as seen by the camera).
    """
    return (
        rot_z(math.radians(yaw_deg))
        @ R_FLU_FROM_OPTICAL
        @ rot_x(-math.radians(pitch_down_deg))
        @ rot_z(math.radians(roll_deg))
    )


def relative_rotation(R_world_from_tractor: ArrayLike, R_world_from_trailer: ArrayLike) -> Matrix3:
    """Articulation on SO(3): R_tractor_from_trailer = R_world_from_tractor.T @ R_world_from_trailer."""
    R_a = np.asarray(R_world_from_tractor, dtype=np.float64)
    R_b = np.asarray(R_world_from_trailer, dtype=np.float64)
    return R_a.T @ R_b


def wrap_deg(angle_deg: float) -> float:
    """Angle wrapped into (-180, 180] degrees."""
    wrapped = math.fmod(angle_deg, FULL_TURN_DEG)
    if wrapped > HALF_TURN_DEG:
        wrapped -= FULL_TURN_DEG
    elif wrapped <= -HALF_TURN_DEG:
        wrapped += FULL_TURN_DEG
    return wrapped


def quaternion_xyzw_from_matrix(R: ArrayLike) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (3, 3), w >= 0 (Shepperd's method)."""
    m = np.asarray(R, np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / s)
    q_arr = np.array(q) / np.linalg.norm(q)
    if q_arr[3] < 0.0:
        q_arr = -q_arr
    return float(q_arr[0]), float(q_arr[1]), float(q_arr[2]), float(q_arr[3])


def matrix_from_quaternion_xyzw(x: float, y: float, z: float, w: float) -> Matrix3:
    """Rotation matrix (3, 3) of a quaternion (Hamilton, scalar last); normalised first.

    Raises ValueError for a zero quaternion (no rotation to speak of).
    """
    q = np.array([x, y, z, w], dtype=np.float64)
    norm = float(np.linalg.norm(q))
    if not norm > _SMALL_ANGLE_RAD:
        raise ValueError("quaternion (0, 0, 0, 0) is no rotation")
    x, y, z, w = q / norm
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )
