"""The simulator's truth on the bus, read back: the pose from its transforms, the BEV from its PNG."""

from __future__ import annotations

import numpy as np
import pytest

from hitchview.errors import DecodeError
from hitchview.msgs import FrameTransforms
from hitchview.sim.motion import pose_on_terrain, start_state
from hitchview.sim.raycast import ground_truth_bev
from hitchview.sim.recording import (
    decode_truth_png,
    encode_truth_png,
    pose_from_truth_transforms,
    truth_transforms_at,
)
from hitchview.sim.worlds import make_world
from hitchview.testing import load_shipped

STAMP_NS = 1_700_000_000_123_456_789


def test_the_truth_reads_back() -> None:
    vehicle = load_shipped("sim")
    world = make_world("tilted_road", 0)  # both bodies tilted: every rotation matters
    pose = pose_on_terrain(world, vehicle, start_state(vehicle, world.sites["start"]))
    stamp_ns, back = pose_from_truth_transforms(truth_transforms_at(pose, STAMP_NS))
    assert stamp_ns == STAMP_NS
    np.testing.assert_allclose(back.T_world_from_tractor, pose.T_world_from_tractor, atol=1e-9)
    np.testing.assert_allclose(back.T_world_from_trailer, pose.T_world_from_trailer, atol=1e-9)
    image, mask = ground_truth_bev(world, vehicle, pose)
    image_back, mask_back = decode_truth_png(encode_truth_png(image, mask))
    np.testing.assert_array_equal(image_back, image)
    np.testing.assert_array_equal(mask_back, mask)


def test_incomplete_truth_is_a_decode_error_naming_what_is_missing() -> None:
    msg = truth_transforms_at(pose_on_terrain(*_start()), STAMP_NS)
    del msg.transforms[2]
    with pytest.raises(DecodeError, match="no tractor->trailer"):
        pose_from_truth_transforms(msg)
    with pytest.raises(DecodeError, match="no world->bev"):
        pose_from_truth_transforms(FrameTransforms())
    with pytest.raises(DecodeError, match="PNG with BGR and alpha"):
        decode_truth_png(b"not a png")


def _start() -> tuple[object, object, object]:
    vehicle = load_shipped("sim")
    world = make_world("parking", 0)
    return world, vehicle, start_state(vehicle, world.sites["start"])
