"""Service settings: defaults < file < HITCHVIEW_<FIELD>, and one-line errors naming file or variable."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import pytest
from pydantic import BaseModel, ConfigDict

from hitchview.errors import ConfigError
from hitchview.service import ServiceSettings, env_variable, load_settings
from hitchview.testing import fuzzed_inputs
from hitchview.transport import DEFAULT_ROUTER_ENDPOINT

FILE_ROUTER = "tcp/127.0.0.1:7500"
ENV_ROUTER = "tcp/127.0.0.1:7600"


class _Limits(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    low: int
    high: int


class _Settings(ServiceSettings):
    mode: Literal["fast", "exact"] = "exact"
    rate_hz: float = 10.0
    label: str = "none"
    limits: _Limits | None = None


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "settings.yaml"
    path.write_text(text)
    return path


def test_defaults_and_env_names() -> None:
    settings = load_settings(_Settings, None, {"HITCHVIEW_VEHICLE": "v.yaml"})
    assert settings.vehicle == "v.yaml"
    assert settings.router == DEFAULT_ROUTER_ENDPOINT
    assert settings.connect_timeout_s is None and settings.service_name is None
    assert (settings.mode, settings.rate_hz, settings.limits) == ("exact", 10.0, None)
    assert env_variable("connect_timeout_s") == "HITCHVIEW_CONNECT_TIMEOUT_S"


def test_environment_overrides_the_file(tmp_path: Path) -> None:
    path = _write(tmp_path, f"vehicle: a.yaml\nrouter: {FILE_ROUTER}\nmode: fast\nrate_hz: 5\nlabel: file\n")
    from_file = load_settings(_Settings, path, {})
    assert (from_file.router, from_file.mode, from_file.rate_hz, from_file.label) == (
        FILE_ROUTER,
        "fast",
        5.0,
        "file",
    )
    environ = {
        "HITCHVIEW_ROUTER": ENV_ROUTER,
        "HITCHVIEW_RATE_HZ": "2.5",
        "HITCHVIEW_CONNECT_TIMEOUT_S": "0",
        # A text field keeps the variable verbatim: YAML would have made these a bool and an int.
        "HITCHVIEW_LABEL": "on",
        "HITCHVIEW_SERVICE_NAME": "cam3",
        "HITCHVIEW_LIMITS": "{low: 1, high: 7}",
        "HITCHVIEW_SOMETHING_ELSE": "not a field: left alone",
    }
    settings = load_settings(_Settings, path, environ)
    assert settings.vehicle == "a.yaml" and settings.mode == "fast"  # from the file
    assert settings.router == ENV_ROUTER
    assert settings.rate_hz == 2.5 and settings.connect_timeout_s == 0.0
    assert settings.label == "on" and settings.service_name == "cam3"
    assert settings.limits == _Limits(low=1, high=7)


def _error(cls: type[ServiceSettings], path: Path | None, environ: dict[str, str]) -> str:
    with pytest.raises(ConfigError) as info:
        load_settings(cls, path, environ)
    text = str(info.value)
    assert "\n" not in text
    return text


def test_file_errors_name_the_file_and_the_field(tmp_path: Path) -> None:
    path = _write(tmp_path, "vehicle: a.yaml\nrate_hz: fast\n")
    assert _error(_Settings, path, {}).startswith(f"{path}: rate_hz: ")
    path = _write(tmp_path, "vehicle: a.yaml\nspeed: 3\n")
    assert _error(_Settings, path, {}) == f"{path}: speed: unknown key: expected one of the documented fields"
    path = _write(tmp_path, "router: tcp/127.0.0.1:1\n")
    assert _error(_Settings, path, {}) == f"{path}: vehicle: missing: expected this field"
    path = _write(tmp_path, "vehicle: a.yaml\nrouter: 127.0.0.1:7447\n")
    message = _error(_Settings, path, {})
    assert message.startswith(f"{path}: router: ") and "<protocol>/<address>" in message
    path = _write(tmp_path, "vehicle: a.yaml\nlimits: {low: 1}\n")
    assert _error(_Settings, path, {}) == f"{path}: limits.high: missing: expected this field"


def test_environment_errors_name_the_variable_and_the_field(tmp_path: Path) -> None:
    path = _write(tmp_path, "vehicle: a.yaml\n")
    message = _error(_Settings, path, {"HITCHVIEW_CONNECT_TIMEOUT_S": "-1"})
    assert (
        message.startswith("HITCHVIEW_CONNECT_TIMEOUT_S: connect_timeout_s: ")
        and "greater than or equal to 0" in message
    )
    message = _error(_Settings, path, {"HITCHVIEW_MODE": "slow"})
    assert message.startswith("HITCHVIEW_MODE: mode: ") and "'fast'" in message
    message = _error(_Settings, path, {"HITCHVIEW_LIMITS": "{low: 1"})
    assert message.startswith("HITCHVIEW_LIMITS: ") and "YAML" in message
    # The file's own mistakes still name the file when a variable is set too.
    path = _write(tmp_path, "vehicle: a.yaml\nrate_hz: x\n")
    assert _error(_Settings, path, {"HITCHVIEW_ROUTER": ENV_ROUTER}).startswith(f"{path}: rate_hz: ")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("vehicle: [a\n", "not valid YAML at line"),
        ("- a\n- b\n", "expected a mapping of settings, got list"),
    ],
)
def test_unreadable_files(tmp_path: Path, text: str, expected: str) -> None:
    path = _write(tmp_path, text)
    message = _error(_Settings, path, {})
    assert message.startswith(f"{path}: ") and expected in message


def test_missing_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    assert _error(_Settings, path, {}).startswith(f"{path}: cannot read the settings file")


def test_empty_file_means_defaults(tmp_path: Path) -> None:
    path = _write(tmp_path, "# nothing\n")
    assert load_settings(_Settings, path, {"HITCHVIEW_VEHICLE": "v.yaml"}).vehicle == "v.yaml"


# --- damaged settings files: a ConfigError naming the file, never another exception -------------------

REPO = Path(__file__).resolve().parents[3]
GATEWAY_EXAMPLE = REPO / "services" / "can-gateway" / "settings.example.yaml"
FUZZ_CASES = 45
FUZZ_SEED = 15
# Random inputs at least this long: almost surely not UTF-8 (a shorter one may be an empty YAML file,
# which gives the defaults and would start the service).
MIN_RANDOM_BYTES = 64


def test_damaged_settings_files_are_a_config_error_naming_the_file(tmp_path: Path) -> None:
    from hitchview.nodes.can_gateway.service import CanGatewaySettings

    for i, (kind, data) in enumerate(fuzzed_inputs(GATEWAY_EXAMPLE.read_bytes(), FUZZ_CASES, FUZZ_SEED)):
        path = tmp_path / f"damaged{i}.yaml"
        path.write_bytes(data)
        try:
            load_settings(CanGatewaySettings, path, {})
        except ConfigError as exc:
            assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc), (kind, str(exc))
        else:  # a cut after a field or a flip in a comment leaves valid settings
            assert kind != "random bytes", kind


def test_a_service_given_a_damaged_settings_file_exits_with_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hitchview.commands.service import main
    from hitchview.nodes.can_gateway.service import CanGatewayService

    damaged = [
        data
        for kind, data in fuzzed_inputs(GATEWAY_EXAMPLE.read_bytes(), FUZZ_CASES, FUZZ_SEED)
        if kind == "random bytes" and len(data) >= MIN_RANDOM_BYTES
    ]
    assert damaged
    for i, data in enumerate(damaged):
        path = tmp_path / f"damaged{i}.yaml"
        path.write_bytes(data)
        assert main(CanGatewayService, ["--settings", str(path)]) != 0
        err = capsys.readouterr().err
        assert "Traceback" not in err and err.count("\n") == 1, err
        assert err.startswith(f"can-gateway: error: {path}: "), err
