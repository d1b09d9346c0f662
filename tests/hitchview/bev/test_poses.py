"""Ground planes: the tilt between two bodies' planes, and which plane each body's cameras use."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hitchview.bev.poses import GroundPlane, planes_for_mode
from hitchview.config.vehicle import load_vehicle
from hitchview.core.poses import BodyPoses

UP = np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("tilt_rad", [0.0, 1e-7, math.radians(0.02), math.radians(3.0), 1.0, math.pi / 2])
def test_tilt_to_is_the_angle_between_the_normals(tilt_rad: float) -> None:
    level = GroundPlane(np.zeros(3), UP, "tractor")
    # A normal tilt_rad from up, towards a direction that is neither x nor y.
    azimuth_rad = 0.7
    normal = np.array(
        [
            math.sin(tilt_rad) * math.cos(azimuth_rad),
            math.sin(tilt_rad) * math.sin(azimuth_rad),
            math.cos(tilt_rad),
        ]
    )
    tilted = GroundPlane(np.array([1.0, 2.0, 0.5]), normal, "trailer")
    # Relative to the tilt: the renderer compares tilts of hundredths of a degree.
    assert level.tilt_to(tilted) == pytest.approx(tilt_rad, rel=1e-9, abs=1e-18)
    assert tilted.tilt_to(level) == pytest.approx(tilt_rad, rel=1e-9, abs=1e-18)


def test_auto_mode_gives_the_trailer_its_own_plane_only_past_the_threshold() -> None:
    vehicle = load_vehicle("sim-tractor-trailer")
    threshold_rad = math.radians(0.5)
    level = BodyPoses.from_imu_rpy_deg(vehicle, (0.0, 0.0, 0.0), (0.0, 0.3, 0.0))
    steep = BodyPoses.from_imu_rpy_deg(vehicle, (0.0, 0.0, 0.0), (0.0, 2.0, 0.0))
    for poses, own in ((level, False), (steep, True)):
        planes = planes_for_mode(poses, "auto", threshold_rad)
        assert planes["tractor"].body == "tractor"
        assert planes["trailer"].body == ("trailer" if own else "tractor")
    assert planes_for_mode(steep, "flat", 0.0)["trailer"].body == "tractor"
    assert planes_for_mode(level, "tilted", 0.0)["trailer"].body == "trailer"
    with pytest.raises(ValueError, match="plane mode 'steep'"):
        planes_for_mode(level, "steep", 0.0)  # type: ignore[arg-type]
