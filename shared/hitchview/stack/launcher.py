"""`hitchview up`: the router and every service of the one service list, as processes on this machine.

Which entries run follows their `profiles` (services/services.yaml): with the simulated vehicle
(`sim`, the default), replaying a recording (`replay`), or with external sensors (`external`:
`LaunchOptions.external_sensors`): only the entries every profile runs (the gateway, the estimators,
the renderer, the recorder), no simulator, replay or camera agents, because something else publishes
the camera and CAN keys (a benchmark's player, a bench rig). The recorder only when a recording is
asked for. Every service gets the router's endpoint and the vehicle through its HITCHVIEW_<FIELD>
variables, plus what the mode sets (the sim's world and manoeuvre, the replay's file and keys, the
recorder's output). The supervisor restarts a crashed service with backoff; the monitor watches the
bus for the summary.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

import hitchview
from hitchview.config.vehicle import SIM_VEHICLE_NAME, load_vehicle
from hitchview.errors import ConfigError
from hitchview.nodes.sim.service import SimSettings
from hitchview.service.catalog import PROFILES, ServiceEntry, load_service_list
from hitchview.stack.monitor import MarksTruth, StackMonitor
from hitchview.stack.supervisor import ProcessSpec, Supervisor
from hitchview.transport.config import DEFAULT_ROUTER_ENDPOINT
from hitchview.transport.security import AccessControl, BusCredentials, load_credentials_file

__all__ = ["LaunchOptions", "Launcher", "find_root"]

Mode = Literal["sim", "replay", "external"]
ROUTER = "router"
RECORDER = "recorder"
# `hitchview view --save` as one more supervised process (`LaunchOptions.rerun`).
VIEWER = "viewer"
SERVICE_LIST = Path("services") / "services.yaml"
# The keys a replay puts back on the bus: what the sensors (and the simulator's truth) sent; the
# services compute the rest again.
REPLAY_KEYS = ("hitchview/*/camera/**", "hitchview/*/can/**", "hitchview/*/truth/**")
DEFAULT_WORLD = "parking"
DEFAULT_MANOEUVRE = "figure8"
# The monitor retries its session this often while the router starts.
MONITOR_CONNECT_RETRY_S = 0.5
STEP_S = 0.1
# The sim service's seed (the launcher sets none): its world is make_world(world, SIM_SEED).
SIM_SEED: int = SimSettings.model_fields["seed"].default


def find_root(root: Path | None = None) -> Path:
    """The project root holding services/services.yaml: `root`, else the checkout of this package."""
    candidates = [root] if root is not None else [Path(hitchview.__file__).resolve().parents[2]]
    for candidate in candidates:
        if (candidate / SERVICE_LIST).is_file():
            return candidate
    where = root if root is not None else candidates[0]
    raise ConfigError(
        f"{where / SERVICE_LIST}: no service list: expected a HitchView checkout (or --root DIR)"
    )


@dataclass(frozen=True)
class LaunchOptions:
    """What to run. duration_s None: until stopped. record: an MCAP path for the recorder.
    rerun: an `.rrd` path for the live view (`hitchview view --save`, a process of its own, so
    rerun is imported by none of the stack's).

    external_sensors: run no sensor source (sim, replay, camera agents); the caller publishes the
    camera images, calibrations, tf and CAN batches on the vehicle's keys. Not with `replay`.
    access_control: a credentials file (deploy/security/README.md): the router requires its users and
    applies the service list's access-control list, every service authenticates with it, and the
    monitor as its first reader.
    """

    out: Path
    vehicle: str = SIM_VEHICLE_NAME
    world: str = DEFAULT_WORLD
    manoeuvre: str = DEFAULT_MANOEUVRE
    replay: Path | None = None
    duration_s: float | None = None
    record: Path | None = None
    listen: str = DEFAULT_ROUTER_ENDPOINT
    root: Path | None = None
    backoff_min_s: float = 0.5
    external_sensors: bool = False
    access_control: Path | None = None
    rerun: Path | None = None

    @property
    def mode(self) -> Mode:
        if self.external_sensors:
            return "external"
        return "replay" if self.replay is not None else "sim"


class Launcher:
    """Builds the processes of a LaunchOptions; start(), run() or step(), stop(), summary()."""

    def __init__(self, options: LaunchOptions) -> None:
        self.options = options
        self.root = find_root(options.root)
        if options.external_sensors and options.replay is not None:
            raise ConfigError("--replay with external sensors: expected one source of the sensor keys")
        if options.replay is not None and not options.replay.is_file():
            raise ConfigError(f"--replay {options.replay}: no such file")
        if options.record is not None and options.record.exists():
            # The recorder never overwrites a recording; say so before anything starts.
            raise ConfigError(f"--record {options.record}: exists already: expected a new file")
        if options.rerun is not None and options.rerun.exists():
            raise ConfigError(f"--rerun {options.rerun}: exists already: expected a new file")
        entries = load_service_list(self.root / SERVICE_LIST)
        self.entries = [entry for entry in entries if self._runs(entry)]
        self._monitor_credentials = self._check_access_control(entries)
        specs = [self._router_spec()] + [self._spec(entry) for entry in self.entries]
        if options.rerun is not None:
            specs.append(self._viewer_spec(options.rerun))
        self.supervisor = Supervisor(specs, options.out / "logs", backoff_min_s=options.backoff_min_s)
        # Before anything starts: a vehicle that does not load is one line (the services would all fail).
        self.vehicle = load_vehicle(options.vehicle)
        self.monitor: StackMonitor | None = None
        self.stop_event = threading.Event()
        self._started_s: float | None = None
        self._monitor_retry_at_s = 0.0

    def _runs(self, entry: ServiceEntry) -> bool:
        if entry.name == RECORDER and self.options.record is None:
            return False
        mode = self.options.mode
        if mode == "external":
            # The sensor sources are the entries limited to a profile; the rest is the stack itself.
            return all(entry.runs_in(profile) for profile in PROFILES)
        return entry.runs_in(mode)

    def _check_access_control(self, entries: list[ServiceEntry]) -> BusCredentials | None:
        """The monitor's credentials (a reader of the file); the file checked before anything starts."""
        path = self.options.access_control
        if path is None:
            return None
        users = load_credentials_file(path)
        AccessControl(users, entries, source=str(self.root / SERVICE_LIST))
        if not users.readers:
            raise ConfigError(f"{path}: readers: expected a read-only user for the launcher's monitor")
        return users.credentials_for(next(iter(users.readers)))

    def _router_spec(self) -> ProcessSpec:
        argv: tuple[str, ...] = (
            sys.executable,
            "-m",
            "hitchview.cli",
            "router",
            "--listen",
            self.options.listen,
        )
        if self.options.access_control is not None:
            services = self.root / SERVICE_LIST
            argv += (
                "--access-control",
                str(self.options.access_control.resolve()),
                "--services",
                str(services),
            )
        return ProcessSpec(ROUTER, argv, self.root)

    def _viewer_spec(self, rrd: Path) -> ProcessSpec:
        o = self.options
        argv: tuple[str, ...] = (
            sys.executable, "-m", "hitchview.cli", "view", "--connect", o.listen, "--vehicle", o.vehicle
        )  # fmt: skip
        if o.access_control is not None:  # as the monitor: the file's first read-only user
            argv = (*argv, "--credentials", str(o.access_control.resolve()))
        # --keep-existing: after a crash the restarted viewer goes on in FILE-1.rrd, FILE-2.rrd, ...
        return ProcessSpec(VIEWER, (*argv, "--keep-existing", "--save", str(rrd.resolve())), self.root)

    def _spec(self, entry: ServiceEntry) -> ProcessSpec:
        o = self.options
        environment = {"HITCHVIEW_ROUTER": o.listen, "HITCHVIEW_VEHICLE": o.vehicle, **entry.environment}
        if o.access_control is not None:
            environment["HITCHVIEW_BUS_CREDENTIALS"] = str(o.access_control.resolve())
        folder = entry.folder.removeprefix("services/")
        if folder == "sim":
            environment |= {"HITCHVIEW_WORLD": o.world, "HITCHVIEW_MANOEUVRE": o.manoeuvre}
        elif folder == "replay" and o.replay is not None:
            environment |= {
                "HITCHVIEW_PATH": str(o.replay.resolve()),
                "HITCHVIEW_KEYS": json.dumps(list(REPLAY_KEYS)),
            }
        elif folder == RECORDER and o.record is not None:
            environment["HITCHVIEW_OUTPUT"] = str(o.record.resolve())
        # The launcher's own interpreter: the services run in the same environment as it.
        argv = (sys.executable, *entry.command()[1:])
        return ProcessSpec(entry.name, argv, self.root, environment)

    def start(self) -> None:
        for path in (self.options.record, self.options.rerun):
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
        self.supervisor.start()
        self._started_s = time.monotonic()
        self._connect_monitor()

    def _connect_monitor(self) -> None:
        """The monitor's session, once the router accepts it (tried again each step until then)."""
        if self.monitor is not None:
            return
        now_s = time.monotonic()
        if now_s < self._monitor_retry_at_s:
            return
        try:
            self.monitor = StackMonitor(
                self.options.listen,
                self.vehicle.name,
                marks=self._marks_truth(),
                credentials=self._monitor_credentials,
            )
        except zenoh.ZError:  # the router is still starting
            self._monitor_retry_at_s = now_s + MONITOR_CONNECT_RETRY_S

    def _marks_truth(self) -> MarksTruth | None:
        """On the simulator, its world (as the sim service builds it) for the ground-marks check."""
        if self.options.mode != "sim":
            return None
        return MarksTruth(self.options.world, self.vehicle, SIM_SEED)

    def step(self) -> list[str]:
        """Restart what crashed; the names restarted now."""
        self._connect_monitor()
        return self.supervisor.poll()

    def run(self) -> None:
        """Until duration_s has passed or stop_event is set (Ctrl-C, SIGTERM)."""
        duration_s = self.options.duration_s
        assert self._started_s is not None, "start() first"
        while not self.stop_event.is_set():
            if duration_s is not None and time.monotonic() - self._started_s >= duration_s:
                break
            for name in self.step():
                print(
                    f"hitchview up: restarted {name} (log {self.supervisor.log_path(name)})", file=sys.stderr
                )
            self.stop_event.wait(STEP_S)

    def summary(self) -> dict[str, Any]:
        restarts = {name: n for name, n in self.supervisor.restarts().items() if name != ROUTER}
        figures: dict[str, Any] = {"mode": self.options.mode, "vehicle": self.options.vehicle}
        if self.options.mode == "sim":
            figures |= {"world": self.options.world, "manoeuvre": self.options.manoeuvre}
        if self._started_s is not None:
            figures["run_s"] = round(time.monotonic() - self._started_s, 1)
        if self.monitor is not None:
            figures |= self.monitor.summary(restarts)
        else:
            figures["restarts"] = restarts
        figures["logs"] = str(self.supervisor.log_dir)
        if self.options.record is not None:
            figures["recording"] = str(self.options.record)
        if self.options.rerun is not None:
            figures["rerun"] = str(self.options.rerun)
        return figures

    def stop(self) -> dict[str, Any]:
        """Stop every process; the summary (taken before the services stop)."""
        figures = self.summary()
        if self.monitor is not None:
            self.monitor.close()
        figures["exit_codes"] = self.supervisor.stop()
        return figures
