"""`hitchview up` end to end: the whole simulated stack as processes over 127.0.0.1."""

from __future__ import annotations

import os
import signal
import socket
import time
from pathlib import Path

import pytest

from hitchview.cli import build_parser
from hitchview.core.vocabulary import now_ns
from hitchview.errors import ConfigError
from hitchview.stack.launcher import Launcher, LaunchOptions, find_root

# The stack's first BEV: every process imports numpy, OpenCV and Zenoh, the sim builds its world.
FIRST_BEV_TIMEOUT_S = 90.0
# The bound: a killed service restarted and the BEV flowing again within this.
RESUME_WITHIN_S = 5.0


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _wait(launcher: Launcher, condition, timeout_s: float) -> float:
    start = time.monotonic()
    while not condition():
        assert time.monotonic() - start < timeout_s, "timed out"
        launcher.step()
        time.sleep(0.05)
    return time.monotonic() - start


def test_the_stack_runs_and_a_killed_service_is_restarted_and_the_bev_resumes(tmp_path: Path) -> None:
    record = tmp_path / "drive.mcap"
    launcher = Launcher(
        LaunchOptions(out=tmp_path / "up", listen=_free_endpoint(), record=record, backoff_min_s=0.2)
    )
    assert [e.name for e in launcher.entries] == [
        "can-gateway", "visual-estimator", "orientation-fusion", "bev-renderer", "sim", "recorder"
    ]  # fmt: skip
    launcher.start()
    try:
        _wait(
            launcher,
            lambda: launcher.monitor is not None and launcher.monitor.bev_frames_since(0) > 0,
            FIRST_BEV_TIMEOUT_S,
        )
        pid = launcher.supervisor.pid("bev-renderer")
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        killed_ns = now_ns()
        assert launcher.monitor is not None
        monitor = launcher.monitor
        resumed_s = _wait(launcher, lambda: monitor.bev_frames_since(killed_ns + 100_000_000) > 0, 30.0)
        assert launcher.supervisor.restarts()["bev-renderer"] == 1
        assert resumed_s <= RESUME_WITHIN_S, f"BEV resumed {resumed_s:.1f} s after the kill"
        summary = launcher.summary()
    finally:
        stopped = launcher.stop()
    assert summary["bev_frames"] > 0 and summary["restarts"]["bev-renderer"] == 1
    assert summary["fusion_status"] in ("ok", "degraded", "initialising")
    # Every process stopped cleanly on SIGTERM.
    assert all(code == 0 for code in stopped["exit_codes"].values()), repr(stopped["exit_codes"])
    assert record.is_file() and record.stat().st_size > 0


def test_no_service_list_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"services\.yaml"):
        find_root(tmp_path)


def test_a_missing_replay_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="--replay"):
        Launcher(LaunchOptions(out=tmp_path, replay=tmp_path / "none.mcap"))


def test_an_existing_recording_is_never_overwritten(tmp_path: Path) -> None:
    existing = tmp_path / "drive.mcap"
    existing.write_bytes(b"recorded")
    with pytest.raises(ConfigError, match="exists already"):
        Launcher(LaunchOptions(out=tmp_path, record=existing))
    assert existing.read_bytes() == b"recorded"


def test_replay_mode_runs_the_replay_instead_of_the_simulator(tmp_path: Path) -> None:
    recording = tmp_path / "drive.mcap"
    recording.write_bytes(b"")
    launcher = Launcher(LaunchOptions(out=tmp_path, replay=recording))
    names = [e.name for e in launcher.entries]
    assert "replay" in names and "sim" not in names and "recorder" not in names
    assert not any(name.startswith("camera-agent") for name in names)
    replay = next(
        child.spec for child in launcher.supervisor.children.values() if child.spec.name == "replay"
    )
    assert replay.environment["HITCHVIEW_PATH"] == str(recording.resolve())


def test_external_sensors_mode_runs_no_sensor_source(tmp_path: Path) -> None:
    launcher = Launcher(LaunchOptions(out=tmp_path, external_sensors=True, record=tmp_path / "r.mcap"))
    assert launcher.options.mode == "external"
    assert [e.name for e in launcher.entries] == [
        "can-gateway", "visual-estimator", "orientation-fusion", "bev-renderer", "recorder"
    ]  # fmt: skip


def test_external_sensors_and_a_replay_are_a_clear_error(tmp_path: Path) -> None:
    recording = tmp_path / "drive.mcap"
    recording.write_bytes(b"")
    with pytest.raises(ConfigError, match="external sensors"):
        Launcher(LaunchOptions(out=tmp_path, external_sensors=True, replay=recording))


def test_access_control_reaches_the_router_every_service_and_the_monitor(tmp_path: Path) -> None:
    credentials = tmp_path / "credentials.yaml"
    credentials.write_text(
        "services: {can-gateway: pw-1, visual-estimator: pw-2, orientation-fusion: pw-3,"
        " bev-renderer: pw-4, sim: pw-5}\nreaders: {viewer: pw-6}\n"
    )
    launcher = Launcher(LaunchOptions(out=tmp_path, access_control=credentials))
    specs = {child.spec.name: child.spec for child in launcher.supervisor.children.values()}
    argv = specs["router"].argv
    assert argv[argv.index("--access-control") + 1] == str(credentials.resolve())
    for entry in launcher.entries:
        assert specs[entry.name].environment["HITCHVIEW_BUS_CREDENTIALS"] == str(credentials.resolve())
    # The file is checked before anything starts; the monitor needs a read-only user.
    # The live view logs in from the same file (as its first reader, as the monitor does).
    viewer = (
        Launcher(LaunchOptions(out=tmp_path, access_control=credentials, rerun=tmp_path / "v.rrd"))
        .supervisor.children["viewer"]
        .spec
    )
    assert viewer.argv[viewer.argv.index("--credentials") + 1] == str(credentials.resolve())
    credentials.write_text("services: {can-gateway: pw-1}\n")
    with pytest.raises(ConfigError, match="readers: expected a read-only user"):
        Launcher(LaunchOptions(out=tmp_path, access_control=credentials))
    credentials.write_text("services: {no-such-service: pw-1}\nreaders: {viewer: pw-6}\n")
    with pytest.raises(ConfigError, match="no-such-service: no such entry"):
        Launcher(LaunchOptions(out=tmp_path, access_control=credentials))


def test_the_live_view_records_as_a_supervised_process_of_its_own(tmp_path: Path) -> None:
    rrd = tmp_path / "view" / "drive.rrd"
    listen = _free_endpoint()
    launcher = Launcher(LaunchOptions(out=tmp_path / "up", listen=listen, rerun=rrd))
    viewer = launcher.supervisor.children["viewer"].spec
    assert viewer.argv[1:5] == ("-m", "hitchview.cli", "view", "--connect")
    assert viewer.argv[5] == listen
    assert viewer.argv[-2:] == ("--save", str(rrd.resolve()))
    # The command line the supervisor will run is one `hitchview view` accepts.
    args = build_parser().parse_args(list(viewer.argv[3:]))
    assert (args.save, args.keep_existing, args.connect) == (rrd.resolve(), True, listen)
    assert "viewer" not in Launcher(LaunchOptions(out=tmp_path / "up")).supervisor.children


def test_an_existing_rerun_file_is_never_overwritten(tmp_path: Path) -> None:
    existing = tmp_path / "drive.rrd"
    existing.write_bytes(b"viewed")
    with pytest.raises(ConfigError, match=r"--rerun .* exists already"):
        Launcher(LaunchOptions(out=tmp_path, rerun=existing))
    assert existing.read_bytes() == b"viewed"
