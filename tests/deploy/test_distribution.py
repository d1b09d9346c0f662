"""The stack split across two hosts: two network namespaces joined by a veth pair that the test makes.

The sensor side (a vehicle's camera ECU) runs the six camera agents, reading image folders of frames
the simulator rendered beforehand, the simulator with `cameras: false` publishing only the IMUs'
raw J1939 frames on the remote CAN bus, and the can-gateway decoding them. The other side runs the
router, the visual estimator, the orientation fusion and the BEV renderer, and the test's watcher
(`hitchview.testing.print_stack_outputs`, a process of its own in that namespace). The sensor side
reaches the router only over the veth pair at tcp/10.200.0.1:7447; the rest uses 127.0.0.1 there.

The BEV flows as on one host (every camera in it, oriented by the fusion of CAN frames that crossed
the link); the link is cut (the sensor end set down) until the router has dropped a sensor-side
session for silence (zenoh's lease: a liveliness token goes), so that sessions must be opened again;
meanwhile no BEV of a frame taken after the cut comes and the fusion goes stale. The link comes back:
every sensor-side service is back at the router and the BEV and the fusion resume. Every service
keeps running throughout and stops cleanly.

Needs root and `ip netns` (skipped otherwise, saying why).
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

import hitchview
from hitchview.config.vehicle import load_vehicle
from hitchview.core.vocabulary import now_ns
from hitchview.service import load_service_list
from hitchview.stack.launcher import SERVICE_LIST, find_root
from hitchview.stack.supervisor import ProcessSpec, Supervisor
from hitchview.testing import (
    NetnsError,
    VethPair,
    netns_exists,
    netns_unavailable,
    veth_namespaces,
    write_camera_folders,
)
from hitchview.transport.config import DEFAULT_RECONNECT_MAX_MS

VEHICLE = "sim-tractor-trailer"
WORLD = "parking"
ROUTER_PORT = 7447  # inside the test's own namespaces: no other process can hold it
REST, SENSORS = 0, 1  # the sides of the veth pair
SENSOR_SERVICES = (
    *(f"camera-agent-cam{n}" for n in range(1, 7)),
    "sim",
    "can-gateway",
)
REST_SERVICES = ("visual-estimator", "orientation-fusion", "bev-renderer")
CAMERA_FPS = 10.0  # the sim vehicle's cameras
# Thirteen Python processes start on a 2-core machine, and the fusion waits for a confident visual
# estimate (at most its visual_init_timeout_s, 10 s) before the BEV is oriented.
FIRST_BEV_TIMEOUT_S = 90.0
# zenoh's lease (transport/link/tx/lease, 10 s; the stack keeps zenoh's default): a session not
# heard from for a lease is closed, checked once a lease on each side's own timer, so within two
# leases of the cut. The cut lasts until the router has closed one of the sensor side's sessions.
ZENOH_LEASE_S = json.loads(zenoh.Config().get_json("transport/link/tx/lease")) / 1000.0
CUT_OBSERVED_WITHIN_S = 2 * ZENOH_LEASE_S + 10.0
# The fusion says stale after imu_stale_after_s (1 s) without an IMU sample.
STALE_WITHIN_S = 10.0
# After the link is back: the sensor side's sessions try the router again at least every
# DEFAULT_RECONNECT_MAX_MS (1 s), then declare their keys again, a camera frame comes (0.1 s) and
# is rendered; the rest is margin for a loaded 2-core machine.
RESUME_WITHIN_S = DEFAULT_RECONNECT_MAX_MS / 1000.0 + 9.0
WATCHER_STOP_S = 5.0
_POLL_S = 0.05
_WATCH = (
    "import sys; from hitchview.testing import print_stack_outputs; "
    "print_stack_outputs(sys.argv[1], sys.argv[2])"
)


@pytest.fixture
def veth() -> Iterator[VethPair]:
    """The two namespaces and their link; deleted afterwards, whatever happened."""
    reason = netns_unavailable()
    if reason is not None:
        pytest.skip(reason)
    with contextlib.ExitStack() as stack:
        try:
            pair = stack.enter_context(veth_namespaces("distrib"))
        except NetnsError as exc:
            pytest.skip(f"cannot make network namespaces here: {exc}")
        yield pair


class Watcher:
    """The watcher process's JSON lines, collected on a thread; `wait` polls them with a deadline."""

    def __init__(self, argv: tuple[str, ...], cwd: Path, environment: dict[str, str], log: Path) -> None:
        self._records: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._log_path = log
        self._log = log.open("wb")
        self.process = subprocess.Popen(
            argv, cwd=cwd, env=environment, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._log
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            with contextlib.suppress(ValueError):  # a stray line that is not JSON
                record = json.loads(line)
                with self._lock:
                    self._records.append(record)

    def records(self, kind: str, since_ns: int = 0) -> list[dict[str, Any]]:
        with self._lock:
            return [r for r in self._records if r["kind"] == kind and r["received_ns"] >= since_ns]

    def wait(
        self, condition: Callable[[], bool], timeout_s: float, since_s: float | None = None
    ) -> float | None:
        """Seconds from `since_s` (a time.monotonic(); None: now) until `condition` held, or None
        when it did not within `timeout_s` of then."""
        start_s = time.monotonic() if since_s is None else since_s
        while not condition():
            if time.monotonic() - start_s >= timeout_s or self.process.poll() is not None:
                return None
            time.sleep(_POLL_S)
        return time.monotonic() - start_s

    def close(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(WATCHER_STOP_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._reader.join(WATCHER_STOP_S)
        self._log.close()
        with self._lock:  # beside the logs, for a failure's post-mortem
            lines = [json.dumps(record) for record in self._records]
        self._log_path.with_suffix(".jsonl").write_text("".join(f"{line}\n" for line in lines))


def _environment() -> dict[str, str]:
    """This environment, with the library importable in every child (a checkout or an install)."""
    library = str(Path(hitchview.__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": library if not path else f"{library}{os.pathsep}{path}"}


def _logs(log_dir: Path, lines: int = 5) -> str:
    """The last lines of every process's log, for a failure's message."""
    tails = []
    for log in sorted(log_dir.glob("*.log")):
        text = log.read_text(errors="replace").splitlines()[-lines:]
        tails.append(f"--- {log.name}\n" + "\n".join(text))
    return "\n".join(tails)


def test_the_bev_flows_across_the_link_and_resumes_after_it_is_cut(veth: VethPair, tmp_path: Path) -> None:
    root = find_root()
    vehicle = load_vehicle(VEHICLE)
    cameras = sorted(camera.id for camera in vehicle.cameras)
    frames = write_camera_folders(vehicle, tmp_path / "frames", WORLD)
    entries = {entry.name: entry for entry in load_service_list(root / SERVICE_LIST)}
    router_local = f"tcp/127.0.0.1:{ROUTER_PORT}"
    router_on_link = f"tcp/{veth.addresses[REST]}:{ROUTER_PORT}"
    source = {"kind": "folder", "path": f"{frames}/{{camera}}", "fps": CAMERA_FPS, "loop": True}
    extra = {  # what the sensor side sets apart from the stack's defaults (JSON is one YAML value)
        "sim": {
            "HITCHVIEW_CAMERAS": "false",
            "HITCHVIEW_WORLD": WORLD,
            "HITCHVIEW_MANOEUVRE": "still",  # the frames' pose
            "HITCHVIEW_TRUTH_BEV_HZ": "0",
        },
        **{name: {"HITCHVIEW_SOURCE": json.dumps(source)} for name in SENSOR_SERVICES if "camera" in name},
    }

    def spec(name: str, side: int, router: str) -> ProcessSpec:
        entry = entries[name]
        environment = {
            "HITCHVIEW_ROUTER": router,
            "HITCHVIEW_VEHICLE": VEHICLE,
            **entry.environment,
            **extra.get(name, {}),
        }
        argv = veth.exec_argv(side, (sys.executable, *entry.command()[1:]))
        return ProcessSpec(name, argv, root, environment)

    router = (
        sys.executable,
        "-m",
        "hitchview.cli",
        "router",
        "--listen",
        router_local,
        "--listen",
        router_on_link,
    )
    specs = [
        ProcessSpec("router", veth.exec_argv(REST, router), root),
        *(spec(name, REST, router_local) for name in REST_SERVICES),
        *(spec(name, SENSORS, router_on_link) for name in SENSOR_SERVICES),
    ]
    log_dir = tmp_path / "logs"
    environment = _environment()
    supervisor = Supervisor(specs, log_dir, base_environment=environment)
    watch_argv = veth.exec_argv(REST, (sys.executable, "-c", _WATCH, router_local, VEHICLE))

    def whole(bev: dict[str, Any]) -> bool:
        return bev["cameras"] == cameras

    def sensor_side_dropped(since_ns: int) -> list[str]:
        return [r["service"] for r in watcher.records("alive", since_ns) if not r["alive"]]

    def sensor_side_back(since_ns: int) -> bool:
        """Every sensor-side service at the router: back, or never dropped (its session carried on)."""
        latest = {r["service"]: r["alive"] for r in watcher.records("alive", since_ns)}
        return all(latest.get(name, True) for name in SENSOR_SERVICES)

    supervisor.start()
    watcher = Watcher(watch_argv, root, environment, log_dir / "watcher.log")
    try:
        # As on one host: every camera in the BEV, oriented by the fusion of the CAN frames.
        flowing_s = watcher.wait(
            lambda: any(whole(b) and b["orientation_stamp_ns"] > 0 for b in watcher.records("bev")),
            FIRST_BEV_TIMEOUT_S,
        )
        assert flowing_s is not None, f"no whole, oriented BEV in {FIRST_BEV_TIMEOUT_S} s\n{_logs(log_dir)}"

        veth.set_link(SENSORS, up=False)
        cut_ns, cut_s = now_ns(), time.monotonic()
        stale_s = watcher.wait(
            lambda: any(f["status"] == "stale" for f in watcher.records("fused", cut_ns)), STALE_WITHIN_S
        )
        assert stale_s is not None, f"the fusion did not miss its IMUs\n{_logs(log_dir)}"
        dropped_s = watcher.wait(lambda: sensor_side_dropped(cut_ns) != [], CUT_OBSERVED_WITHIN_S, cut_s)
        assert dropped_s is not None, f"the router kept the sensor side's sessions\n{_logs(log_dir)}"
        dropped = sensor_side_dropped(cut_ns)
        assert set(dropped) <= set(SENSOR_SERVICES)  # the router's own side lost nothing
        # A frame taken after the cut cannot have crossed.
        assert [b for b in watcher.records("bev") if b["stamp_ns"] > cut_ns] == []

        veth.set_link(SENSORS, up=True)
        restored_ns, restored_s = now_ns(), time.monotonic()
        resumed_s = watcher.wait(
            lambda: any(whole(b) for b in watcher.records("bev") if b["stamp_ns"] > restored_ns),
            RESUME_WITHIN_S,
            restored_s,
        )
        assert resumed_s is not None, f"no BEV {RESUME_WITHIN_S} s after the link's return\n{_logs(log_dir)}"
        # The IMUs' path is back too: the fusion runs on fresh CAN frames (restarted after the gap).
        fused_s = watcher.wait(
            lambda: any(f["status"] != "stale" for f in watcher.records("fused", restored_ns)),
            RESUME_WITHIN_S,
            restored_s,
        )
        assert fused_s is not None, f"the fusion stayed stale after the link's return\n{_logs(log_dir)}"
        # Each sensor-side service is at the router again: a new session, or its old one carried on.
        back_s = watcher.wait(lambda: sensor_side_back(cut_ns), RESUME_WITHIN_S, restored_s)
        assert back_s is not None, f"the sensor side is not back at the router\n{_logs(log_dir)}"
        running = {name: supervisor.running(name) for name in supervisor.children}
    finally:
        watcher.close()
        codes = supervisor.stop()
    # Nothing crashed on the way (nothing was restarted: the supervisor was never polled).
    assert all(running.values()), f"{running}\n{_logs(log_dir)}"
    assert all(code == 0 for code in codes.values()), f"{codes}\n{_logs(log_dir)}"
    print(
        f"distribution: whole BEV after {flowing_s:.1f} s; cut: fusion stale after {stale_s:.1f} s, "
        f"the router dropped {len(dropped)} sensor-side session(s) after {dropped_s:.1f} s; after "
        f"the link's return: BEV {resumed_s:.1f} s, fusion {fused_s:.1f} s, sensor side {back_s:.1f} s"
    )


def test_the_namespaces_are_deleted_even_when_the_body_fails() -> None:
    reason = netns_unavailable()
    if reason is not None:
        pytest.skip(reason)
    made: list[VethPair] = []
    try:
        with pytest.raises(RuntimeError, match="body failed"), veth_namespaces("cleanup") as pair:
            made.append(pair)
            assert all(netns_exists(name) for name in pair.namespaces)
            raise RuntimeError("body failed")
    except NetnsError as exc:
        pytest.skip(f"cannot make network namespaces here: {exc}")
    assert made and not any(netns_exists(name) for name in made[0].namespaces)
