"""The wheel, installed non-editable into a fresh virtual environment, finds its vehicles and DBC.

The wheel is built from a copy of the sources (so no build/ or stale files of the checkout end up
in it) without build isolation, installed with --no-deps, and its dependencies come from this
interpreter's site-packages through a .pth line. A folder added by a .pth line does not have its
own .pth files processed, so the checkout's editable install there never shadows the wheel (the DBC
test asserts that `hitchview` is imported from the new environment). No network is used.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from hitchview.config.vehicle import load_vehicle, resolve_vehicle, vehicle_to_json

# tests/hitchview/test_install.py -> the repository root.
REPO_ROOT = Path(__file__).resolve().parents[2]
# What the build reads (pyproject.toml: readme, package-dir); everything else stays behind.
BUILD_INPUTS = ("pyproject.toml", "README.md", "shared")
BUILD_IGNORED = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")
# Variables that would put the checkout (or another tree) on the new environment's sys.path.
PATH_VARIABLES = ("PYTHONPATH", "PYTHONHOME", "PYTHONUSERBASE", "PYTHONSTARTUP")
STEP_TIMEOUT_S = 120
# The PGNs of deploy/j1939/README.md's table: VDS, VDS2, SSI2, ARI.
IMU_PGNS = [0xF029, 0xF02A, 0xFD89, 0xFEE8]

DBC_PROBE = """
import json, hitchview
from hitchview.can.dbc import DbcDecoder, default_dbc_path
import hitchview.msgs.build  # the developer tool must not break an installed package's imports
print(json.dumps({"package": hitchview.__file__, "dbc": str(default_dbc_path()),
                  "pgns": list(DbcDecoder().pgns)}))
"""


@dataclass(frozen=True)
class Installed:
    root: Path
    python: Path
    hitchview: Path
    env: dict[str, str]

    def run(self, argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            argv, cwd=cwd, env=self.env, capture_output=True, text=True, timeout=STEP_TIMEOUT_S, check=False
        )


def _check(result: subprocess.CompletedProcess[str]) -> subprocess.CompletedProcess[str]:
    assert result.returncode == 0, (
        f"{result.args}: exit {result.returncode}\n{result.stdout}\n{result.stderr}"
    )
    return result


def _clean_env() -> dict[str, str]:
    """This environment without what would put the checkout on a child interpreter's sys.path."""
    env = {key: value for key, value in os.environ.items() if key not in PATH_VARIABLES}
    env["PYTHONNOUSERSITE"] = "1"
    return env


def _step(argv: list[str], cwd: Path) -> None:
    _check(
        subprocess.run(
            argv,
            cwd=cwd,
            env=_clean_env(),
            capture_output=True,
            text=True,
            timeout=STEP_TIMEOUT_S,
            check=False,
        )
    )


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    assert (REPO_ROOT / "pyproject.toml").is_file(), f"{REPO_ROOT}: expected the repository root"
    work = tmp_path_factory.mktemp("install")
    source = work / "source"
    source.mkdir()
    for name in BUILD_INPUTS:
        origin = REPO_ROOT / name
        if origin.is_dir():
            shutil.copytree(origin, source / name, ignore=BUILD_IGNORED)
        else:
            shutil.copy2(origin, source / name)
    wheels = work / "wheels"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input"]
    _step(
        [
            *pip,
            "wheel",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-w",
            str(wheels),
            str(source),
        ],
        work,
    )
    (wheel,) = wheels.glob("hitchview-*.whl")

    root = work / "venv"
    venv.EnvBuilder(symlinks=True, with_pip=False).create(root)
    python = root / "bin" / "python"
    # Installed before the .pth below exists, so pip sees an empty environment (the checkout's
    # editable hitchview in this interpreter's site-packages is neither reinstalled nor touched).
    _step([*pip, "--python", str(python), "install", "--quiet", "--no-deps", "--no-index", str(wheel)], work)
    site_packages = Path(sysconfig.get_path("purelib", vars={"base": str(root), "platbase": str(root)}))
    host_paths = dict.fromkeys([sysconfig.get_path("purelib"), sysconfig.get_path("platlib")])
    (site_packages / "hitchview-test-dependencies.pth").write_text("".join(f"{p}\n" for p in host_paths))

    return Installed(root, python, root / "bin" / "hitchview", _clean_env())


def _in_venv(installed: Installed, path: str) -> bool:
    return Path(path).resolve().is_relative_to(installed.root.resolve())


def _show(installed: Installed, reference: str, cwd: Path) -> dict[str, Any]:
    result = _check(installed.run([str(installed.hitchview), "vehicle", "show", reference, "--json"], cwd))
    return json.loads(result.stdout)


def test_installed_cli_shows_a_shipped_vehicle_by_name_from_any_directory(
    installed: Installed, tmp_path: Path
) -> None:
    # Each CLI start costs seconds: `wheel-loader.yaml` and other spellings are tested in-process.
    expected = json.loads(json.dumps(vehicle_to_json(load_vehicle("wheel-loader"))))
    assert _show(installed, "wheel-loader", tmp_path) == expected


def test_installed_cli_shows_a_vehicle_file_by_path(installed: Installed, tmp_path: Path) -> None:
    data = yaml.safe_load(resolve_vehicle("wheel-loader").read_text())
    data["name"] = "site-loader"
    (tmp_path / "site").mkdir()
    (tmp_path / "site" / "site-loader.yaml").write_text(yaml.safe_dump(data))
    assert _show(installed, "site/site-loader.yaml", tmp_path)["name"] == "site-loader"


def test_installed_cli_rejects_an_unknown_vehicle_in_one_line(installed: Installed, tmp_path: Path) -> None:
    result = installed.run([str(installed.hitchview), "vehicle", "show", "no-such-vehicle"], tmp_path)
    assert result.returncode != 0 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "no-such-vehicle" in lines[0] and "sim-tractor-trailer, wheel-loader" in lines[0]


def test_installed_package_loads_its_own_dbc(installed: Installed, tmp_path: Path) -> None:
    result = _check(installed.run([str(installed.python), "-c", DBC_PROBE], tmp_path))
    probe = json.loads(result.stdout)
    assert _in_venv(installed, probe["package"]), probe["package"]
    assert _in_venv(installed, probe["dbc"]), probe["dbc"]
    assert probe["pgns"] == IMU_PGNS
