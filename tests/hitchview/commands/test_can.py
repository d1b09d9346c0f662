"""`hitchview can gateway`'s router: --connect, else $HITCHVIEW_ROUTER as the services take it, else
the stack's default endpoint."""

from __future__ import annotations

import pytest

from hitchview.cli import build_parser
from hitchview.transport.config import DEFAULT_ROUTER_ENDPOINT

GATEWAY = ["can", "gateway", "--vehicle", "sim-tractor-trailer", "--log", "drive.log"]


def test_the_gateway_connects_to_the_environment_s_router_unless_told(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("HITCHVIEW_ROUTER", raising=False)
    assert build_parser().parse_args(GATEWAY).connect == DEFAULT_ROUTER_ENDPOINT
    monkeypatch.setenv("HITCHVIEW_ROUTER", "tcp/127.0.0.1:7700")
    assert build_parser().parse_args(GATEWAY).connect == "tcp/127.0.0.1:7700"
    told = build_parser().parse_args([*GATEWAY, "--connect", "tcp/127.0.0.1:7600"])
    assert told.connect == "tcp/127.0.0.1:7600"
