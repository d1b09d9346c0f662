"""Rotations, FrameTransforms and the bodies' tf tree <-> messages."""

from __future__ import annotations

import numpy as np
import pytest

from hitchview.adapters.calibration import camera_frame_id
from hitchview.adapters.transforms import (
    camera_transforms,
    frame_transform,
    frame_transforms_from_poses,
    matrix_from_rotation,
    poses_from_frame_transforms,
    rotation_message,
    transform_from_frame_transform,
    transforms_by_frames,
)
from hitchview.core.poses import BodyPoses
from hitchview.errors import DecodeError
from hitchview.geometry.rotations import matrix_from_rpy_deg
from hitchview.geometry.transforms import make_transform
from hitchview.msgs import FrameTransforms, Rotation, decode, encode
from hitchview.testing import load_shipped

T0_NS = 1_700_000_000_000_000_000
# Large angles on every axis, and one near the quaternion's w = 0 branch (a half turn).
RPY_CASES_DEG = [(10.0, -20.0, 30.0), (-5.0, 3.0, -179.0), (0.0, 0.0, 180.0), (170.0, 5.0, 95.0)]


@pytest.mark.parametrize("rpy_deg", RPY_CASES_DEG)
def test_rotation_round_trip(rpy_deg: tuple[float, float, float]) -> None:
    R = matrix_from_rpy_deg(*rpy_deg)
    msg = rotation_message(R)
    np.testing.assert_allclose(matrix_from_rotation(msg), R, atol=1e-12)
    # The Euler fields describe the same rotation as the quaternion.
    np.testing.assert_allclose(matrix_from_rpy_deg(msg.roll_deg, msg.pitch_deg, msg.yaw_deg), R, atol=1e-12)
    assert msg.quaternion.w >= 0.0


def test_an_unset_rotation_is_a_decode_error() -> None:
    with pytest.raises(DecodeError, match="quaternion"):
        matrix_from_rotation(Rotation())


def test_frame_transform_round_trip() -> None:
    T = make_transform(matrix_from_rpy_deg(3.0, -7.0, 120.0), np.array([1.5, -0.25, 2.0]))
    msg = frame_transform(T0_NS, "tractor", "hitch", T)
    assert (msg.parent_frame_id, msg.child_frame_id) == ("tractor", "hitch")
    np.testing.assert_allclose(transform_from_frame_transform(msg), T, atol=1e-12)


def test_body_poses_round_trip_through_the_tf_tree() -> None:
    vehicle = load_shipped("sim")
    poses = BodyPoses.from_imu_rpy_deg(vehicle, (2.0, -3.0, 40.0), (-4.0, 1.0, 10.0))
    T_world_from_bev = make_transform(matrix_from_rpy_deg(0.0, 0.0, 40.0), np.array([10.0, 5.0, 0.3]))
    msg = decode(
        FrameTransforms, encode(frame_transforms_from_poses(vehicle, poses, T0_NS, T_world_from_bev))
    )
    frames = [(t.parent_frame_id, t.child_frame_id) for t in msg.transforms]
    assert frames == [("world", "bev"), ("bev", "tractor"), ("tractor", "hitch"), ("hitch", "trailer")]
    found = transforms_by_frames(msg)
    np.testing.assert_allclose(found[("tractor", "hitch")][1], vehicle.T_tractor_from_hitch, atol=1e-12)
    np.testing.assert_allclose(found[("world", "bev")][1], T_world_from_bev, atol=1e-12)
    stamp_ns, back = poses_from_frame_transforms(msg)
    assert stamp_ns == T0_NS
    np.testing.assert_allclose(back.T_bev_from_tractor, poses.T_bev_from_tractor, atol=1e-12)
    np.testing.assert_allclose(back.T_bev_from_trailer, poses.T_bev_from_trailer, atol=1e-12)


def test_a_tf_tree_without_the_hitch_is_a_decode_error() -> None:
    vehicle = load_shipped("sim")
    poses = BodyPoses.from_imu_rpy_deg(vehicle, (0.0, 0.0, 0.0), (0.0, 0.0, 20.0))
    msg = frame_transforms_from_poses(vehicle, poses, T0_NS)
    del msg.transforms[1]
    with pytest.raises(DecodeError, match="tractor -> hitch"):
        poses_from_frame_transforms(msg)


def test_camera_mountings_name_the_body_and_the_optical_frame() -> None:
    vehicle = load_shipped("wheel-loader")
    msg = camera_transforms(vehicle.cameras, T0_NS)
    assert len(msg.transforms) == len(vehicle.cameras)
    for cam, transform in zip(vehicle.cameras, msg.transforms, strict=True):
        assert (transform.parent_frame_id, transform.child_frame_id) == (cam.body, camera_frame_id(cam))
        np.testing.assert_allclose(
            transform_from_frame_transform(transform), cam.T_body_from_camera, atol=1e-12
        )
