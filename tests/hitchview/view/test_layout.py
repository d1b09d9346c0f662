"""The view's geometry without rerun: decode scales, the frustums' intrinsics, the bodies' boxes."""

from __future__ import annotations

import numpy as np
import pytest

from hitchview.testing import load_shipped
from hitchview.view import layout


@pytest.mark.parametrize(
    ("width", "max_width", "scale"),
    [(1920, 480, 4), (1920, 500, 4), (1920, 2000, 1), (480, 480, 1), (1000, 512, 2), (9000, 100, 8)],
)
def test_the_decode_scale_is_the_smallest_that_fits(width: int, max_width: int, scale: int) -> None:
    assert layout.decode_scale_for(width, max_width) == scale


def test_a_1080p_camera_is_drawn_at_a_quarter_with_its_intrinsics_scaled_about_the_pixel_corners() -> None:
    camera = load_shipped("wheel-loader").cameras[0]
    assert (camera.width, camera.height) == (1920, 1080)
    view = layout.camera_view(camera, 480)
    assert (view.scale, view.width_px, view.height_px) == (4, 480, 270)
    K = camera.K_matrix
    assert view.image_from_camera[0, 0] == pytest.approx(K[0, 0] / 4)
    assert view.image_from_camera[1, 1] == pytest.approx(K[1, 1] / 4)
    # OpenCV's pixel centres are integers, rerun's sit at +0.5: the centre of the image stays the centre.
    assert view.image_from_camera[0, 2] == pytest.approx((K[0, 2] + 0.5) / 4)
    assert view.image_from_camera[1, 2] == pytest.approx((K[1, 2] + 0.5) / 4)
    assert np.allclose(view.image_from_camera[2], [0.0, 0.0, 1.0])


def test_the_boxes_are_the_footprints_up_to_the_highest_camera() -> None:
    vehicle = load_shipped("sim")
    box = layout.body_box(vehicle, "tractor")
    footprint = vehicle.bodies.tractor.footprint
    top_m = max(cam.position_m[2] for cam in vehicle.cameras if cam.body == "tractor")
    assert box.size_m == pytest.approx((4.6, 2.1, max(top_m, layout.MIN_BODY_HEIGHT_M)))
    assert box.center_m == pytest.approx(
        ((footprint.x_min_m + footprint.x_max_m) / 2, 0.0, box.size_m[2] / 2)
    )
    assert layout.BODY_COLORS["tractor"][0] > layout.BODY_COLORS["tractor"][2]  # red
    assert layout.BODY_COLORS["trailer"][2] > layout.BODY_COLORS["trailer"][0]  # blue


def test_every_series_has_its_own_entity() -> None:
    series = layout.all_series()
    assert len(series) == len(set(series))
    assert "plots/articulation/yaw/fused" in series
    assert "plots/articulation/yaw/visual" in series
    assert "plots/trailer/pitch" in series
    assert layout.YAW_BIAS in series
