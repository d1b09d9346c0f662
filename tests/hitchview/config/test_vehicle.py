"""The shipped vehicles against the seed's appendix A, and one-line errors for bad vehicle files."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from hitchview.config.vehicle import MAX_BEV_SIDE_PX, load_vehicle, vehicle_to_json
from hitchview.errors import ConfigError
from hitchview.geometry.rotations import rot_x, rot_z
from hitchview.testing import SIM_VEHICLE, WHEEL_LOADER, assert_one_line_error, fuzzed_inputs, run_cli

SIM, LOADER = SIM_VEHICLE, WHEEL_LOADER

# The seed's appendix in its own axes (x right, y forward, z up): position, yaw psi, tilt alpha.
SEED_SIM = {
    "cam1": ((0.0, 2.1, 0.5630), 0, -25.0, "tractor"),
    "cam2": ((1.0, 0.0, 0.5330), -90, -25.0, "tractor"),
    "cam3": ((0.6979, 0.0, 0.5300), -90, -25.0, "trailer"),
    "cam4": ((0.0, -2.0369, 0.5300), -180, -25.0, "trailer"),
    "cam5": ((-0.6979, 0.0, 0.5300), 90, -25.0, "trailer"),
    "cam6": ((-1.0, 0.0, 0.6130), 90, -25.0, "tractor"),
}
SEED_LOADER = {
    "cam1": ((0.0, 0.0, 2.1), 0, -45.0, "tractor"),
    "cam2": ((1.15, 0.0, 2.1), -90, -57.5, "tractor"),
    "cam3": ((1.2, 0.0, 1.9), -90, -59.5, "trailer"),
    "cam4": ((0.0, -2.36, 2.05), -180, -56.0, "trailer"),
    "cam5": ((-1.2, 0.0, 1.9), 90, -55.0, "trailer"),
    "cam6": ((-1.15, 0.0, 2.1), 90, -45.4, "tractor"),
}
SEED_HITCH = {SIM: ((0.0, -2.6779, 0.0), (0.0, -2.3221, 0.0)), LOADER: ((0.0, -1.0, 0.0), (0.0, -0.92, 0.0))}
# Seed axes -> FLU: (x_s, y_s, z_s) -> (y_s, -x_s, z_s).
FLU_FROM_SEED = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
POSITION_TOL_M = 1e-3
AXIS_TOL_DEG = 0.01


def seed_optical_axis_in_flu(yaw_deg: float, tilt_deg: float) -> np.ndarray:
    """The seed's R_c = Rz(psi) Rx(-90) Rx(alpha) applied to the optical z axis, then into FLU."""
    R_seed = rot_z(math.radians(yaw_deg)) @ rot_x(math.radians(-90.0)) @ rot_x(math.radians(tilt_deg))
    return FLU_FROM_SEED @ R_seed @ np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize(("path", "seed"), [(SIM, SEED_SIM), (LOADER, SEED_LOADER)], ids=["sim", "loader"])
def test_shipped_vehicle_matches_seed_appendix(path: Path, seed: dict) -> None:
    shown = vehicle_to_json(load_vehicle(path))
    assert [c["id"] for c in shown["cameras"]] == [f"cam{i}" for i in range(1, 7)]
    for cam in shown["cameras"]:
        position_seed, yaw_deg, tilt_deg, body = seed[cam["id"]]
        T = np.array(cam["T_frame_from_camera"])
        assert cam["frame"] == body
        np.testing.assert_allclose(T[:3, 3], FLU_FROM_SEED @ position_seed, atol=POSITION_TOL_M)
        expected_axis = seed_optical_axis_in_flu(yaw_deg, tilt_deg)
        angle_deg = math.degrees(math.acos(np.clip(T[:3, 2] @ expected_axis, -1.0, 1.0)))
        assert angle_deg < AXIS_TOL_DEG, cam["id"]
        # The image's x axis points to the camera's right and y down: the horizon stays level.
        assert abs(T[2, 0]) < 1e-9
        assert T[2, 1] < 0.0
    hitch_seed, trailer_seed = SEED_HITCH[path]
    np.testing.assert_allclose(np.array(shown["T_tractor_from_hitch"])[:3, 3], FLU_FROM_SEED @ hitch_seed)
    np.testing.assert_allclose(np.array(shown["T_hitch_from_trailer"])[:3, 3], FLU_FROM_SEED @ trailer_seed)


def test_loader_intrinsics_are_the_seed_calibration() -> None:
    cam = load_vehicle(LOADER).camera("cam1")
    assert cam.model == "fisheye" and (cam.width, cam.height) == (1920, 1080)
    np.testing.assert_allclose(cam.K_matrix[0], [730.0, 0.0, 1004.33506])
    np.testing.assert_allclose(cam.D, [-0.03698064, 0.00851613, -0.01319105, 0.00338194])


def test_sim_pinhole_has_150_degree_horizontal_fov() -> None:
    cam = load_vehicle(SIM).camera("cam1")
    fov_deg = 2 * math.degrees(math.atan(cam.width / 2 / cam.K_matrix[0, 0]))
    assert fov_deg == pytest.approx(150.0, abs=0.01)


def test_bev_grid_maps_forward_up_and_right_right() -> None:
    bev = load_vehicle(LOADER).bev
    assert (bev.width, bev.height) == (1000, 1000)
    T = bev.T_pix_from_bev
    forward = T @ [1.0, 0.0, 1.0] - T @ [0.0, 0.0, 1.0]
    right = T @ [0.0, -1.0, 1.0] - T @ [0.0, 0.0, 1.0]
    assert forward[1] < 0 and forward[0] == 0  # forward is image up
    assert right[0] > 0 and right[1] == 0  # the vehicle's right is image right
    # The grid's corner (x_max, y_max) lies half a pixel outside pixel (0, 0)'s centre.
    np.testing.assert_allclose(T @ [bev.forward_m[1], bev.left_m[1], 1.0], [-0.5, -0.5, 1.0])


def _broken(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(SIM.read_text())
    edit(data)
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _not_orthonormal(data: dict) -> None:
    cam = data["cameras"][1]
    del cam["yaw_deg"], cam["pitch_down_deg"]
    cam["rotation"] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 1.0]]


BAD_CASES = {
    "unknown body": (lambda d: d["cameras"][2].update(body="dolly"), "cameras[cam3].body"),
    "missing K": (lambda d: d["cameras"][0].pop("K"), "cameras[cam1].K: missing"),
    "rotation not orthonormal": (_not_orthonormal, "cameras[cam2].rotation"),
    "zero m_per_px": (lambda d: d["bev"].update(m_per_px=0.0), "bev.m_per_px"),
    "negative m_per_px": (lambda d: d["bev"].update(m_per_px=-0.1), "bev.m_per_px"),
    "grid too large": (lambda d: d["bev"].update(m_per_px=0.001), f"exceeds {MAX_BEV_SIDE_PX}"),
    "duplicate camera ids": (lambda d: d["cameras"][5].update(id="cam1"), "duplicate camera id 'cam1'"),
    "unknown key": (lambda d: d["cameras"][3].update(focal=1.0), "cameras[cam4].focal: unknown key"),
    "unknown top-level key": (lambda d: d.update(colour="red"), "colour: unknown key"),
    "pair on wrong body": (
        lambda d: d["visual_pairs"][0].update(trailer_camera="cam2"),
        "visual_pairs[right].trailer_camera",
    ),
    "fisheye needs 4 coefficients": (lambda d: d["cameras"][0].update(model="fisheye"), "cameras[cam1]"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_vehicle_file_names_file_and_field(tmp_path: Path, case: str) -> None:
    edit, expected = BAD_CASES[case]
    path = _broken(tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert expected in message, message
    assert "\n" not in message


def test_cli_bad_vehicle_exits_nonzero_with_one_line(tmp_path: Path) -> None:
    path = _broken(tmp_path, lambda d: d["cameras"][0].pop("K"))
    result = subprocess.run(
        [sys.executable, "-m", "hitchview.cli", "vehicle", "show", str(path), "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "cameras[cam1].K" in lines[0]
    assert result.stdout == ""


def test_cli_show_json_is_one_object() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "hitchview.cli", "vehicle", "show", str(LOADER), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    shown = json.loads(result.stdout)
    assert set(shown) >= {"name", "T_tractor_from_hitch", "T_hitch_from_trailer", "cameras", "imus", "bev"}
    assert shown["bev"]["width"] == 1000
    assert np.array(shown["cameras"][0]["T_frame_from_camera"]).shape == (4, 4)


def test_missing_file_and_bad_yaml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_vehicle(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("cameras: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML at line"):
        load_vehicle(bad)


# --- damaged vehicle files: a ConfigError naming the file, never another exception --------------------

FUZZ_CASES = 45
FUZZ_SEED = 15


@pytest.mark.parametrize("shipped", [SIM_VEHICLE, WHEEL_LOADER], ids=["sim", "loader"])
def test_damaged_vehicle_files_are_a_config_error_naming_the_file(tmp_path: Path, shipped: Path) -> None:
    for i, (kind, data) in enumerate(fuzzed_inputs(shipped.read_bytes(), FUZZ_CASES, FUZZ_SEED)):
        path = tmp_path / f"damaged{i}.yaml"
        path.write_bytes(data)
        try:
            load_vehicle(path)
        except ConfigError as exc:
            assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc), (kind, str(exc))
        else:  # a flip in a comment or a digit leaves a valid file
            assert kind == "byte flips", kind


def test_damaged_vehicle_file_is_one_error_line_on_the_command_line(tmp_path: Path) -> None:
    for i, (kind, data) in enumerate(fuzzed_inputs(SIM_VEHICLE.read_bytes(), FUZZ_CASES, FUZZ_SEED)):
        if kind == "byte flips":  # may stay valid
            continue
        path = tmp_path / f"damaged{i}.yaml"
        path.write_bytes(data)
        assert_one_line_error(run_cli(["vehicle", "show", str(path)]), str(path))
