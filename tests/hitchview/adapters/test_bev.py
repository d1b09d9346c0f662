"""A rendered BEV -> CompressedImage + BevFrameMetadata."""

from __future__ import annotations

import numpy as np

from hitchview.adapters.bev import bev_messages
from hitchview.adapters.images import image_from_compressed
from hitchview.bev.renderer import BevRenderer, BevSettings
from hitchview.core.poses import BodyPoses
from hitchview.msgs import BevFrameMetadata, CompressedImage, decode, encode
from hitchview.testing import load_shipped, marker_grid, raycast_plane_image, true_body_transforms

T0_NS = 1_700_000_000_000_000_000
FRAME_PERIOD_NS = 66_000_000
# cam6 sends a frame older than the renderer's max age: stale; cam5 sends none: missing.
STALE_AGE_NS = 500_000_000


def test_a_frame_becomes_an_image_and_its_metadata() -> None:
    vehicle = load_shipped("wheel-loader")
    rpy = (0.0, 0.0, 0.0)
    transforms = true_body_transforms(vehicle, rpy, rpy)
    scene = marker_grid(vehicle, spacing_m=1.0, radius_m=0.1, margin_m=0.5)
    images = {
        cam.id: raycast_plane_image(vehicle, cam.id, transforms[cam.body], scene, supersample=1).image
        for cam in vehicle.cameras
        if cam.id != "cam5"
    }
    stamps = {cam: T0_NS + i * 1_000_000 for i, cam in enumerate(images)}
    stamps["cam6"] = T0_NS - STALE_AGE_NS
    with BevRenderer(vehicle, BevSettings(plane_mode="tilted")) as renderer:
        frame = renderer.render(images, BodyPoses.from_imu_rpy_deg(vehicle, rpy, rpy), stamps_ns=stamps)
    image_msg, metadata = bev_messages(
        frame, T0_NS, vehicle.bev.m_per_px, "tilted", camera_stamps_ns=stamps, orientation_stamp_ns=T0_NS
    )
    image_msg = decode(CompressedImage, encode(image_msg))
    metadata = decode(BevFrameMetadata, encode(metadata))
    stamp_ns, decoded = image_from_compressed(image_msg)
    assert stamp_ns == metadata.stamp_ns == T0_NS
    assert image_msg.frame_id == metadata.frame_id == "bev"
    assert decoded.shape == frame.image.shape == (metadata.height, metadata.width, 3)
    np.testing.assert_allclose(np.reshape(metadata.T_pix_from_bev, (3, 3)), vehicle.bev.T_pix_from_bev)
    assert metadata.m_per_px == vehicle.bev.m_per_px and metadata.plane_mode == "tilted"
    assert list(metadata.cameras_used) == ["cam1", "cam2", "cam3", "cam4"]
    assert list(metadata.cameras_missing) == ["cam5", "cam6"]
    assert list(metadata.cameras_stale) == ["cam6"]
    assert dict(metadata.camera_stamps_ns) == {cam: stamps[cam] for cam in metadata.cameras_used}
    assert set(metadata.camera_decode_scales) == set(metadata.cameras_used)
    assert metadata.orientation_stamp_ns == T0_NS and metadata.image_format == "jpeg"
