"""The worlds: the bare world is flat, empty and low in texture where the others are not."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hitchview.cli import build_parser
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.sim.worlds import WORLD_NAMES, make_world
from hitchview.testing import load_shipped

SIM = load_shipped("sim")
SIZE = (160, 160)
# The sim cameras look 25 deg down with a 150 deg field of view: their lower half sees only ground.
GROUND_ROWS = slice(SIZE[1] // 2, None)
# The bare ground is a few grey levels of noise; every textured world is far above these.
BARE_GREY_LEVELS_MAX = 12
TEXTURE_RATIO_MIN = 50.0


def _ground_texture(images: dict[str, np.ndarray]) -> tuple[float, int]:
    """(mean squared Sobel gradient, FAST corners at OpenCV's default threshold) of the cameras'
    ground halves."""
    fast = cv2.FastFeatureDetector_create()
    energies, corners = [], 0
    for image in images.values():
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)[GROUND_ROWS]
        gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0)
        gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1)
        energies.append(float(np.mean(gx * gx + gy * gy)))
        corners += len(fast.detect(grey, None))
    return float(np.mean(energies)), corners


def test_bare_world_is_flat_empty_and_faint() -> None:
    world = make_world("bare", 0)
    assert "bare" in WORLD_NAMES and "start" in world.sites
    assert not world.objects and world.marks_xy.shape == (0, 2)
    xy = np.linspace(-world.half_extent_m, world.half_extent_m, 50)
    np.testing.assert_array_equal(world.height_m(*np.meshgrid(xy, xy)), 0.0)
    np.testing.assert_array_equal(world.height_grid, 0.0)
    texture = world.texture
    assert np.all(texture[..., 0] == texture[..., 1]) and np.all(texture[..., 1] == texture[..., 2])
    assert int(np.ptp(texture)) <= BARE_GREY_LEVELS_MAX
    # The same world for the same seed, another for another.
    assert make_world("bare", 0) is world
    assert not np.array_equal(make_world("bare", 1).texture, texture)


@pytest.mark.parametrize("manoeuvre", ["articulate", "figure8"])
def test_bare_world_renders_with_far_less_texture_than_parking(manoeuvre: str) -> None:
    figures = {}
    for world in ("bare", "parking"):
        config = ScenarioConfig(world, SIM, manoeuvre, duration_s=2.0, fps=1.0, size=SIZE, seed=0)
        scenario = Scenario(config)
        try:
            frame = scenario.frame(scenario.frame_count - 1)
        finally:
            scenario.close()
        assert set(frame.images) == {camera.id for camera in SIM.cameras}
        assert all(image.shape == (SIZE[1], SIZE[0], 3) for image in frame.images.values())
        figures[world] = _ground_texture(frame.images)
    (bare_energy, bare_corners), (parking_energy, parking_corners) = figures["bare"], figures["parking"]
    assert bare_energy * TEXTURE_RATIO_MIN < parking_energy
    assert bare_corners == 0 < parking_corners


def test_the_cli_offers_the_bare_world() -> None:
    args = build_parser().parse_args(["sim", "render", "bare", "--manoeuvre", "figure8", "--out", "x.mcap"])
    assert args.world == "bare"
