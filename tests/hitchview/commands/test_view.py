"""`hitchview view`'s settings: the file, then the HITCHVIEW_<FIELD> variables, then the command line
on top."""

from __future__ import annotations

from pathlib import Path

import pytest

from hitchview.cli import build_parser
from hitchview.commands.view import free_rrd_path, settings_from_args, view_user
from hitchview.config.vehicle import SIM_VEHICLE_NAME
from hitchview.errors import ConfigError
from hitchview.transport.config import DEFAULT_ROUTER_ENDPOINT


def test_the_settings_file_sets_the_rates_and_the_flags_override_it(tmp_path: Path) -> None:
    path = tmp_path / "view.yaml"
    path.write_text("camera_hz: 1\nrouter: tcp/127.0.0.1:7500\nrrd_footer: true\n", encoding="utf-8")
    parser = build_parser()
    args = parser.parse_args(
        ["view", "--save", "v.rrd", "--settings", str(path), "--vehicle", "wheel-loader"]
    )
    settings = settings_from_args(args)
    assert (settings.camera_hz, settings.rrd_footer, settings.vehicle) == (1.0, True, "wheel-loader")
    assert settings.router == "tcp/127.0.0.1:7500"
    args = parser.parse_args(["view", "--serve", "--settings", str(path), "--connect", "tcp/127.0.0.1:7600"])
    assert settings_from_args(args).router == "tcp/127.0.0.1:7600"
    defaults = settings_from_args(parser.parse_args(["view", "--serve"]))
    assert (defaults.vehicle, defaults.router, defaults.camera_hz) == (
        SIM_VEHICLE_NAME,
        DEFAULT_ROUTER_ENDPOINT,
        2.0,
    )


def test_the_environment_s_router_and_vehicle_are_taken_as_every_service_takes_them(tmp_path: Path) -> None:
    path = tmp_path / "view.yaml"
    path.write_text("router: tcp/127.0.0.1:7500\n", encoding="utf-8")
    environ = {"HITCHVIEW_ROUTER": "tcp/127.0.0.1:7700", "HITCHVIEW_VEHICLE": "wheel-loader"}
    parser = build_parser()
    over_file = settings_from_args(parser.parse_args(["view", "--serve", "--settings", str(path)]), environ)
    assert (over_file.router, over_file.vehicle) == ("tcp/127.0.0.1:7700", "wheel-loader")
    flags = parser.parse_args(
        ["view", "--serve", "--connect", "tcp/127.0.0.1:7600", "--vehicle", SIM_VEHICLE_NAME]
    )
    assert (settings_from_args(flags, environ).router, settings_from_args(flags, environ).vehicle) == (
        "tcp/127.0.0.1:7600",
        SIM_VEHICLE_NAME,
    )
    with pytest.raises(ConfigError, match="HITCHVIEW_CAMERA_HZ: camera_hz"):
        settings_from_args(parser.parse_args(["view", "--serve"]), {"HITCHVIEW_CAMERA_HZ": "fast"})


def test_keep_existing_never_overwrites_a_view(tmp_path: Path) -> None:
    path = tmp_path / "drive.rrd"
    assert free_rrd_path(path) == path
    path.write_bytes(b"first")
    assert free_rrd_path(path) == tmp_path / "drive-1.rrd"
    (tmp_path / "drive-1.rrd").write_bytes(b"second")
    assert free_rrd_path(path) == tmp_path / "drive-2.rrd"


def test_with_the_router_s_access_control_the_view_logs_in_as_a_reader(tmp_path: Path) -> None:
    credentials = tmp_path / "credentials.yaml"
    credentials.write_text("services: {bev-renderer: pw-1}\nreaders: {viewer: pw-2, other: pw-3}\n")
    parser = build_parser()
    args = parser.parse_args(["view", "--serve", "--credentials", str(credentials)])
    settings = settings_from_args(args)
    assert settings.bus_credentials == str(credentials)
    assert view_user(args, settings) == "viewer"  # the file's first read-only user
    args = parser.parse_args(["view", "--serve", "--credentials", str(credentials), "--user", "other"])
    assert view_user(args, settings_from_args(args)) == "other"
    args = parser.parse_args(["view", "--serve"])
    assert view_user(args, settings_from_args(args)) is None  # access control off: no login
    credentials.write_text("services: {bev-renderer: pw-1}\n")
    args = parser.parse_args(["view", "--serve", "--credentials", str(credentials)])
    with pytest.raises(ConfigError, match="readers: expected a read-only user for the view"):
        view_user(args, settings_from_args(args))
