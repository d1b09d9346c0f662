"""`hitchview up` end to end: the whole simulated stack as processes over 127.0.0.1."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from hitchview.cli import build_parser
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.vocabulary import now_ns
from hitchview.errors import ConfigError
from hitchview.msgs import ArticulationEstimate
from hitchview.recording.check import check_recording
from hitchview.stack.launcher import Launcher, LaunchOptions, find_root
from hitchview.transport import Subscriber, client_config, keys, open_session

# The stack's first BEV: every process imports numpy, OpenCV and Zenoh, the sim builds its world.
FIRST_BEV_TIMEOUT_S = 90.0
# The bound: a killed service restarted and the BEV flowing again within this.
RESUME_WITHIN_S = 5.0
# Visual estimates to wait for before stopping (the estimator is the slowest service), and how long.
VISUAL_ESTIMATES_MIN = 2
VISUAL_ESTIMATES_TIMEOUT_S = 30.0
# The restarted renderer's first health report that counts a render (one every HEALTH_PERIOD_S).
RENDERER_STAGES_TIMEOUT_S = 30.0
# The sim vehicle's cameras (the six camera image channels).
SIM_CAMERAS = 6
RERUN_TIMEOUT_S = 60.0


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


@dataclass(frozen=True)
class StackRun:
    """One `hitchview up` run with --record (as `make demo` runs it), shared by the tests below."""

    record: Path
    vehicle: VehicleConfig
    summary: dict[str, Any]
    stopped: dict[str, Any]
    # Visual estimates a client of the router saw before the stop.
    visual_estimates_seen: int


@pytest.fixture(scope="module")
def stack_run(tmp_path_factory: pytest.TempPathFactory) -> StackRun:
    """The whole stack with a recorder; its bev-renderer killed once, the BEV waited for again; run
    until a client saw VISUAL_ESTIMATES_MIN visual estimates (so the recorder has them), then stopped."""
    tmp_path = tmp_path_factory.mktemp("up")
    record = tmp_path / "drive.mcap"
    listen = _free_endpoint()
    options = LaunchOptions(out=tmp_path / "up", listen=listen, record=record, backoff_min_s=0.2)
    launcher = Launcher(options)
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
        with (
            open_session(client_config(listen)) as session,
            Subscriber(
                session, keys.articulation_visual(launcher.vehicle.name), ArticulationEstimate
            ) as visual,
        ):
            pid = launcher.supervisor.pid("bev-renderer")
            assert pid is not None
            os.kill(pid, signal.SIGKILL)
            killed_ns = now_ns()
            assert launcher.monitor is not None
            monitor = launcher.monitor
            # Resumed: a BEV of camera frames captured after the kill, which only the restarted renderer
            # can have made (one the killed renderer sent may still arrive after the kill on a loaded host).
            resumed_s = _wait(
                launcher, lambda: any(r.stamp_ns > killed_ns for r in monitor.bev_records(killed_ns)), 30.0
            )
            assert launcher.supervisor.restarts()["bev-renderer"] == 1
            assert resumed_s <= RESUME_WITHIN_S, f"BEV resumed {resumed_s:.1f} s after the kill"
            _wait(launcher, lambda: visual.received >= VISUAL_ESTIMATES_MIN, VISUAL_ESTIMATES_TIMEOUT_S)
            seen = visual.received
            # The restarted renderer's stages, once a health report of it counts a render.
            _wait(
                launcher,
                lambda: monitor.summary({})["renderer_ms_per_bev"]["render"] is not None,
                RENDERER_STAGES_TIMEOUT_S,
            )
        summary = launcher.summary()
    finally:
        stopped = launcher.stop()
    return StackRun(record, launcher.vehicle, summary, stopped, seen)


def test_the_stack_runs_and_a_killed_service_is_restarted_and_the_bev_resumes(stack_run: StackRun) -> None:
    summary, stopped = stack_run.summary, stack_run.stopped
    assert summary["bev_frames"] > 0 and summary["restarts"]["bev-renderer"] == 1
    assert summary["fusion_status"] in ("ok", "degraded", "initialising")
    stages = summary["renderer_ms_per_bev"]
    assert set(stages) == {"decode", "render", "publish"} and stages["render"] > 0
    # Every process stopped cleanly on SIGTERM.
    assert all(code == 0 for code in stopped["exit_codes"].values()), repr(stopped["exit_codes"])
    assert stack_run.record.is_file() and stack_run.record.stat().st_size > 0


def _image_sizes(vehicle: VehicleConfig) -> dict[str, tuple[int, int]]:
    """(width, height) px of the images on each image key: each camera's, the BEV grid's."""
    sizes = {keys.camera_image(vehicle.name, cam.id): (cam.width, cam.height) for cam in vehicle.cameras}
    sizes[keys.bev_image(vehicle.name)] = (vehicle.bev.width, vehicle.bev.height)
    return sizes


def test_the_recording_reads_back_with_schemas_images_of_their_size_and_increasing_times(
    stack_run: StackRun,
) -> None:
    """The `make demo` recording through the mcap library and the file's own schemas: every channel has
    a schema and every message decodes; the six cameras, both IMUs, the fused orientation, the visual
    estimates and the BEV are there; images decode at the camera's / the BEV grid's size; log times
    increase per channel."""
    vehicle = stack_run.vehicle
    result = check_recording(stack_run.record)
    assert result.problems == []
    sizes = _image_sizes(vehicle)
    assert len(vehicle.cameras) == SIM_CAMERAS
    wanted = [
        *sizes,
        *(keys.imu_orientation(vehicle.name, imu.body) for imu in vehicle.imus),
        keys.orientation_fused(vehicle.name),
        keys.articulation_visual(vehicle.name),
    ]
    for key in wanted:
        assert key in result.channels and result.channels[key].messages > 0, key
    for key, size in sizes.items():
        assert result.channels[key].image_sizes == {size}, key
    assert result.channels[keys.articulation_visual(vehicle.name)].messages >= 1
    assert len(vehicle.imus) == 2


def _rerun_cli() -> Path | None:
    """The `rerun` CLI of rerun-sdk (the view extra): beside this interpreter, else on PATH."""
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.is_file() else shutil.which("rerun")
    return Path(found) if found else None


def test_rerun_imports_the_recording(stack_run: StackRun, tmp_path: Path) -> None:
    """`rerun mcap convert` turns the recording into an .rrd that `rerun rrd verify` accepts, the
    camera and BEV images as Rerun images (Foxglove's CompressedImage understood, not raw bytes)."""
    rerun = _rerun_cli()
    if rerun is None:
        pytest.skip("no `rerun` CLI (rerun-sdk, the view extra: pip install -e '.[view]')")
    rrd = tmp_path / "drive.rrd"
    converted = subprocess.run(
        [str(rerun), "mcap", "convert", str(stack_run.record), "-o", str(rrd)],
        capture_output=True, text=True, timeout=RERUN_TIMEOUT_S, check=False,
    )  # fmt: skip
    assert converted.returncode == 0, converted.stderr
    assert rrd.is_file() and rrd.stat().st_size > 0
    verified = subprocess.run(
        [str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=RERUN_TIMEOUT_S
    )
    assert verified.returncode == 0, verified.stderr
    printed = subprocess.run(
        [str(rerun), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=RERUN_TIMEOUT_S
    )
    assert printed.returncode == 0, printed.stderr
    for key in _image_sizes(stack_run.vehicle):
        entity = f"- /{key} - "
        assert any(entity in line and "EncodedImage:blob" in line for line in printed.stdout.splitlines()), (
            key
        )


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
