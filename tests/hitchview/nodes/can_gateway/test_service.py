"""The can-gateway's settings: a bus that contradicts the remote input is named where it came from."""

from __future__ import annotations

from pathlib import Path

import pytest

from hitchview.errors import ConfigError
from hitchview.nodes.can_gateway.service import CanGatewaySettings
from hitchview.service import load_settings

EXAMPLE = Path(__file__).resolve().parents[4] / "services" / "can-gateway" / "settings.example.yaml"


def test_a_bus_against_the_remote_input_names_the_variable_and_the_field() -> None:
    with pytest.raises(ConfigError, match=r"^HITCHVIEW_BUS: bus: 'can1': with a remote input"):
        load_settings(CanGatewaySettings, EXAMPLE, {"HITCHVIEW_BUS": "can1"})


def test_the_remote_input_s_own_bus_is_accepted() -> None:
    settings = load_settings(CanGatewaySettings, EXAMPLE, {"HITCHVIEW_BUS": "can0"})
    assert settings.bus_name == "can0"
