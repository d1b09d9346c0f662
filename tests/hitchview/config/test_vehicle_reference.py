"""Vehicle references: a path or a shipped vehicle's name, resolved by one function for every command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

import hitchview.can
import hitchview.config
from hitchview import testing
from hitchview.can.dbc import default_dbc_path
from hitchview.cli import build_parser
from hitchview.config.vehicle import (
    SIM_VEHICLE_NAME,
    WHEEL_LOADER_NAME,
    load_vehicle,
    resolve_vehicle,
    shipped_vehicle_names,
    shipped_vehicles_dir,
)
from hitchview.core.samples import ImuSample
from hitchview.errors import ConfigError
from hitchview.sim.imu import frames_for_sample
from hitchview.testing import run_command, write_candump

SHIPPED = ("sim-tractor-trailer", "wheel-loader")


def _copy_named(source: Path, destination: Path, name: str) -> Path:
    """A copy of a vehicle file under another vehicle name, to tell which file was loaded."""
    data = yaml.safe_load(source.read_text())
    data["name"] = name
    destination.write_text(yaml.safe_dump(data))
    return destination


def test_shipped_files_are_package_data_beside_their_modules() -> None:
    assert shipped_vehicle_names() == SHIPPED
    assert shipped_vehicles_dir().parent == Path(hitchview.config.__file__).parent
    assert default_dbc_path().parent == Path(hitchview.can.__file__).parent
    assert default_dbc_path().is_file()
    assert (SIM_VEHICLE_NAME, WHEEL_LOADER_NAME) == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_name_resolves_with_or_without_its_suffix(name: str) -> None:
    expected = shipped_vehicles_dir() / f"{name}.yaml"
    assert resolve_vehicle(name) == resolve_vehicle(f"{name}.yaml") == expected
    assert load_vehicle(name).name == name


def test_testing_helpers_go_through_the_same_resolution() -> None:
    assert resolve_vehicle(SIM_VEHICLE_NAME) == testing.SIM_VEHICLE
    assert resolve_vehicle(WHEEL_LOADER_NAME) == testing.WHEEL_LOADER
    assert shipped_vehicles_dir() == testing.VEHICLES_DIR
    assert testing.load_shipped("sim").name == SIM_VEHICLE_NAME
    with pytest.raises(AttributeError, match="NO_SUCH_VEHICLE"):
        _ = testing.NO_SUCH_VEHICLE


def test_an_existing_file_wins_over_a_shipped_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    _copy_named(resolve_vehicle("wheel-loader"), tmp_path / "wheel-loader.yaml", "local-loader")
    assert load_vehicle("wheel-loader.yaml").name == "local-loader"
    assert load_vehicle("wheel-loader").name == "wheel-loader"  # no file of that exact name here
    assert load_vehicle(tmp_path / "wheel-loader.yaml").name == "local-loader"


@pytest.mark.parametrize("kind", ["unknown name", "missing path", "dot-slash name"])
def test_an_unknown_reference_is_one_line_naming_it_and_the_shipped_names(
    kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    reference = {
        "unknown name": "no-such-vehicle",
        # A path that names a folder is never taken for a shipped name, even if its file name is one.
        "missing path": str(tmp_path / "deploy" / "wheel-loader.yaml"),
        "dot-slash name": "./wheel-loader",
    }[kind]
    with pytest.raises(ConfigError) as caught:
        load_vehicle(reference)
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(f"{reference}: ")
    assert "sim-tractor-trailer, wheel-loader" in message


def test_vehicle_show_takes_a_name(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_command(["vehicle", "show", "wheel-loader.yaml", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "wheel-loader"


def test_can_decode_takes_a_vehicle_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "loader.log"
    # The wheel loader's tractor IMU is source address 0x80.
    sample = ImuSample(1_700_000_000_000_000_000, "tractor", 0x80, 1.0, 2.0, 3.0)
    write_candump(log, list(frames_for_sample(sample)), "can0")
    assert run_command(["can", "decode", str(log), "--vehicle", "wheel-loader", "--json"]) == 0
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [record["frame"] for record in records] == ["tractor"]


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["sim", "render", "parking", "--out", "x.mcap"], "sim-tractor-trailer"),
        (["sim", "render", "parking", "--vehicle", "wheel-loader", "--out", "x.mcap"], "wheel-loader"),
        (["bench", "sim"], "sim-tractor-trailer"),
    ],
)
def test_vehicle_options_default_to_and_take_shipped_names(argv: list[str], expected: str) -> None:
    args = build_parser().parse_args(argv)
    assert load_vehicle(args.vehicle).name == expected
