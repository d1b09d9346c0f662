"""The ray caster's terrain hits against a slow dense reference, determinism, and `bench sim`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hitchview.sim.raycast import (
    HIT_TOLERANCE_M,
    MAX_RANGE_M,
    CameraRaycaster,
    VehicleRaycaster,
    _rotate,
    _terrain_hits,
)
from hitchview.sim.scenario import Scenario, ScenarioConfig
from hitchview.sim.worlds import World
from hitchview.testing import load_shipped, run_command

SIM = load_shipped("sim")
# The reference marches in steps this long (m) along every ray, then bisects.
REFERENCE_STEP_M = 0.04
REFERENCE_BISECTIONS = 30
RAYS_PER_CAMERA = 2500
# Rays whose hit disagrees with the reference (hit against miss, or farther apart than
# max(AGREE_M, AGREE_FRACTION * distance)): grazing rays over crests, where a march's steps can
# cross a sliver of terrain unseen. The ray caster before the coarse grid disagreed on 1.6 %.
AGREE_M = 0.05
AGREE_FRACTION = 0.01
MAX_DISAGREEING_FRACTION = 0.003
# Hits are checked again in world coordinates: float32 rounding differs from the ray caster's (m).
FLOAT_SLACK_M = 1e-4
# Reference chunk (rays) so that its (rays, steps) sample arrays stay small.
REFERENCE_CHUNK = 256


def reference_hits(world: World, origin: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N,) first crossing of the height raster along unit rays d (N, 3): dense march + bisection."""
    steps = np.arange(REFERENCE_STEP_M, MAX_RANGE_M + REFERENCE_STEP_M, REFERENCE_STEP_M, dtype=np.float32)
    cx, cy, cz = (np.float32(v) for v in origin)
    out = np.full(len(d), np.inf, np.float32)
    for start in range(0, len(d), REFERENCE_CHUNK):
        dd = d[start : start + REFERENCE_CHUNK]
        x = cx + steps[None] * dd[:, :1]
        y = cy + steps[None] * dd[:, 1:2]
        below = cz + steps[None] * dd[:, 2:3] - world.sample_height(x, y)[..., 0] <= 0.0
        first = np.argmax(below, axis=1)
        hit = np.nonzero(below.any(axis=1))[0]
        hi = steps[first[hit]]
        lo = np.where(first[hit] > 0, steps[np.maximum(first[hit] - 1, 0)], np.float32(0.0))
        dh = dd[hit]
        for _ in range(REFERENCE_BISECTIONS):
            mid = 0.5 * (lo + hi)
            h = world.sample_height(cx + mid * dh[:, 0], cy + mid * dh[:, 1])[..., 0]
            under = cz + mid * dh[:, 2] - h <= 0.0
            hi = np.where(under, mid, hi)
            lo = np.where(under, lo, mid)
        out[start + hit] = 0.5 * (lo + hi)
    out[out >= MAX_RANGE_M] = np.inf
    return out


def camera_transforms(scenario: Scenario, index: int) -> list[tuple[CameraRaycaster, np.ndarray]]:
    pose = scenario.pose_at_ns(scenario.stamp_ns(index))
    out = []
    for cam in scenario.raycaster.cameras:
        T_world_from_body = (
            pose.T_world_from_tractor if cam.config.body == "tractor" else pose.T_world_from_trailer
        )
        out.append((cam, T_world_from_body @ cam.config.T_body_from_camera))
    return out


@pytest.mark.parametrize("world", ["hill", "crest"])
def test_terrain_hits_match_dense_reference(world: str) -> None:
    scenario = Scenario(
        ScenarioConfig(world=world, vehicle=SIM, manoeuvre="figure8", duration_s=2.0, threads=1)
    )
    rng = np.random.default_rng(7)
    disagreeing = total = 0
    for index in (3, 15):
        for cam, T_world_from_camera in camera_transforms(scenario, index):
            origin = T_world_from_camera[:3, 3]
            d = _rotate(cam.rays.rays_in_camera, T_world_from_camera[:3, :3])
            d_axes = tuple(np.ascontiguousarray(d[:, k]) for k in range(3))
            t = _terrain_hits(
                scenario.world,
                cam.rays,
                d_axes,
                origin,
                cam.coarse_hits(T_world_from_camera),
                cam.highest_ground_m,
            )
            # Every hit is on the terrain (vertically within the tolerance of the height raster).
            hit = np.isfinite(t)
            points_in_world = origin.astype(np.float32) + t[hit, None] * d[hit]
            ground_m = scenario.world.sample_height(points_in_world[:, 0], points_in_world[:, 1])[:, 0]
            assert np.abs(points_in_world[:, 2] - ground_m).max() < HIT_TOLERANCE_M + FLOAT_SLACK_M
            sample = rng.choice(len(d), RAYS_PER_CAMERA, replace=False)
            t_ref = reference_hits(scenario.world, origin, d[sample])
            t_new = t[sample]
            both = np.isfinite(t_new) & np.isfinite(t_ref)
            apart = np.zeros(len(sample), bool)
            apart[both] = np.abs(t_new[both] - t_ref[both]) > np.maximum(
                AGREE_M, AGREE_FRACTION * t_ref[both]
            )
            disagreeing += int(np.count_nonzero((np.isfinite(t_new) != np.isfinite(t_ref)) | apart))
            total += len(sample)
    scenario.close()
    assert disagreeing <= MAX_DISAGREEING_FRACTION * total, f"{disagreeing} of {total} rays disagree"


def test_rendering_does_not_depend_on_threads_or_batching() -> None:
    scenario = Scenario(
        ScenarioConfig(world="hill", vehicle=SIM, manoeuvre="figure8", duration_s=1.0, threads=1)
    )
    pose = scenario.pose_at_ns(scenario.stamp_ns(5))
    images = []
    for threads in (1, 2):
        raycaster = VehicleRaycaster(scenario.world, SIM, (160, 160), threads=threads)
        images.append(raycaster.render(pose))
        raycaster.close()
    assert all(np.array_equal(images[0][k], images[1][k]) for k in images[0])
    # One camera alone (its own coarse march) renders the same as with the vehicle's batched one.
    single = VehicleRaycaster(scenario.world, SIM, (160, 160), threads=1)
    cam = single.cameras[3]
    T_world_from_body = (
        pose.T_world_from_tractor if cam.config.body == "tractor" else pose.T_world_from_trailer
    )
    assert np.array_equal(
        cam.render(T_world_from_body @ cam.config.T_body_from_camera), images[0][cam.config.id]
    )
    scenario.close()


def test_bench_sim_prints_json_figures(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "sim", "--json", "--frames", "2", "--world", "parking", "--size", "96x96"]
    assert run_command(argv) == 0
    captured = capsys.readouterr()
    figures = json.loads(captured.out.strip().splitlines()[-1])
    assert set(figures) == {"worlds", "cameras", "size", "min_fps"}
    assert figures["cameras"] == len(SIM.cameras)
    assert figures["size"] == [96, 96]
    assert figures["worlds"]["parking"]["fps"] > 0.0
    assert figures["min_fps"] == figures["worlds"]["parking"]["fps"]
    assert "parking" in captured.err
