"""Rotations and transforms <-> messages: `hitchview.v1.Rotation`, `foxglove.FrameTransform(s)`.

The tf tree every publisher and subscriber shares (conventions): world -> bev -> tractor -> hitch ->
trailer, and each camera's mounting body -> `<cam_id>_optical`. A `FrameTransform` with parent a and
child b carries T_a_from_b (it maps b coordinates into a), as ROS 2's `TransformStamped` does.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from hitchview.adapters.calibration import camera_frame_id
from hitchview.config.vehicle import CameraConfig, VehicleConfig
from hitchview.core.poses import BodyPoses
from hitchview.core.vocabulary import FRAME_BEV, FRAME_HITCH, FRAME_TRACTOR, FRAME_TRAILER, FRAME_WORLD
from hitchview.errors import DecodeError
from hitchview.geometry.rotations import (
    matrix_from_quaternion_xyzw,
    quaternion_xyzw_from_matrix,
    rpy_deg_from_matrix,
)
from hitchview.geometry.transforms import make_transform
from hitchview.msgs import FrameTransform, FrameTransforms, Rotation, ns_from_timestamp, timestamp_from_ns

__all__ = [
    "camera_transforms",
    "frame_transform",
    "frame_transforms_from_poses",
    "matrix_from_rotation",
    "poses_from_frame_transforms",
    "rotation_message",
    "transform_from_frame_transform",
    "transforms_by_frames",
]


def rotation_message(R_parent_from_child: NDArray[np.float64]) -> Rotation:
    """`hitchview.v1.Rotation` of a rotation matrix (3, 3): the quaternion and the ZYX Euler angles."""
    msg = Rotation()
    q = msg.quaternion
    q.x, q.y, q.z, q.w = quaternion_xyzw_from_matrix(R_parent_from_child)
    msg.roll_deg, msg.pitch_deg, msg.yaw_deg = rpy_deg_from_matrix(R_parent_from_child)
    return msg


def matrix_from_rotation(msg: Rotation) -> NDArray[np.float64]:
    """The rotation matrix (3, 3) of a `Rotation`, from its quaternion (the exact value).

    DecodeError for a zero quaternion (an unset field).
    """
    q = msg.quaternion
    try:
        return matrix_from_quaternion_xyzw(q.x, q.y, q.z, q.w)
    except ValueError as exc:
        raise DecodeError(f"Rotation.quaternion: {exc}") from None


def frame_transform(
    stamp_ns: int, parent: str, child: str, T_parent_from_child: NDArray[np.float64]
) -> FrameTransform:
    """`foxglove.FrameTransform` carrying T_parent_from_child (4, 4) at stamp_ns."""
    msg = FrameTransform(parent_frame_id=parent, child_frame_id=child)
    msg.timestamp.CopyFrom(timestamp_from_ns(stamp_ns))
    msg.translation.x, msg.translation.y, msg.translation.z = (float(v) for v in T_parent_from_child[:3, 3])
    r = msg.rotation
    r.x, r.y, r.z, r.w = quaternion_xyzw_from_matrix(T_parent_from_child[:3, :3])
    return msg


def transform_from_frame_transform(msg: FrameTransform) -> NDArray[np.float64]:
    """T_parent_from_child (4, 4) of a `FrameTransform`; DecodeError for a zero quaternion."""
    r = msg.rotation
    try:
        R = matrix_from_quaternion_xyzw(r.x, r.y, r.z, r.w)
    except ValueError as exc:
        raise DecodeError(f"FrameTransform {msg.parent_frame_id}->{msg.child_frame_id}: {exc}") from None
    return make_transform(R, np.array([msg.translation.x, msg.translation.y, msg.translation.z]))


def transforms_by_frames(msg: FrameTransforms) -> dict[tuple[str, str], tuple[int, NDArray[np.float64]]]:
    """{(parent, child): (stamp_ns, T_parent_from_child)} of every transform in the message."""
    return {
        (t.parent_frame_id, t.child_frame_id): (
            ns_from_timestamp(t.timestamp),
            transform_from_frame_transform(t),
        )
        for t in msg.transforms
    }


def frame_transforms_from_poses(
    vehicle: VehicleConfig,
    poses: BodyPoses,
    stamp_ns: int,
    T_world_from_bev: NDArray[np.float64] | None = None,
) -> FrameTransforms:
    """The bodies' tf tree: [world -> bev,] bev -> tractor, tractor -> hitch, hitch -> trailer.

    world -> bev only where it is known (the simulator's truth); the IMUs give no position.
    """
    T_tractor_from_hitch = vehicle.T_tractor_from_hitch
    T_hitch_from_trailer = (
        np.linalg.inv(T_tractor_from_hitch)
        @ np.linalg.inv(poses.T_bev_from_tractor)
        @ (poses.T_bev_from_trailer)
    )
    msg = FrameTransforms()
    if T_world_from_bev is not None:
        msg.transforms.append(frame_transform(stamp_ns, FRAME_WORLD, FRAME_BEV, T_world_from_bev))
    msg.transforms.extend(
        [
            frame_transform(stamp_ns, FRAME_BEV, FRAME_TRACTOR, poses.T_bev_from_tractor),
            frame_transform(stamp_ns, FRAME_TRACTOR, FRAME_HITCH, T_tractor_from_hitch),
            frame_transform(stamp_ns, FRAME_HITCH, FRAME_TRAILER, T_hitch_from_trailer),
        ]
    )
    return msg


def poses_from_frame_transforms(msg: FrameTransforms) -> tuple[int, BodyPoses]:
    """(stamp_ns, BodyPoses) from a tf message holding bev -> tractor, tractor -> hitch, hitch -> trailer.

    DecodeError naming the missing transform.
    """
    found = transforms_by_frames(msg)
    chain = ((FRAME_BEV, FRAME_TRACTOR), (FRAME_TRACTOR, FRAME_HITCH), (FRAME_HITCH, FRAME_TRAILER))
    for parent, child in chain:
        if (parent, child) not in found:
            raise DecodeError(f"FrameTransforms: no {parent} -> {child} transform")
    stamp_ns, T_bev_from_tractor = found[chain[0]]
    T_bev_from_trailer = T_bev_from_tractor @ found[chain[1]][1] @ found[chain[2]][1]
    return stamp_ns, BodyPoses(T_bev_from_tractor, T_bev_from_trailer)


def camera_transforms(cameras: Iterable[CameraConfig], stamp_ns: int) -> FrameTransforms:
    """Each camera's mounting: its body -> its optical frame, T_body_from_camera."""
    msg = FrameTransforms()
    msg.transforms.extend(
        frame_transform(stamp_ns, cam.body, camera_frame_id(cam), cam.T_body_from_camera) for cam in cameras
    )
    return msg
