"""Processes of the stack on one machine: started, watched, restarted with backoff, stopped cleanly.

A crashed process (killed by a signal or exiting non-zero while the stack runs) is restarted after
a backoff that doubles with each crash in a row (from backoff_min_s to backoff_max_s) and resets
once it has run for STABLE_AFTER_S. A process that exits 0 on its own has finished (a replay at its
end) and is left alone. Stopping sends SIGTERM to the services, then to the router, and SIGKILL to
whatever has not exited within the grace period. Each process writes to its own log file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

__all__ = ["ProcessSpec", "Supervised", "Supervisor"]

# A process that ran this long before crashing starts its next backoff from the beginning.
STABLE_AFTER_S = 10.0
DEFAULT_BACKOFF_MIN_S = 0.5
DEFAULT_BACKOFF_MAX_S = 10.0
# Time the processes get between SIGTERM and SIGKILL (services stop within 2 s by contract).
STOP_GRACE_S = 5.0
_POLL_S = 0.05


@dataclass(frozen=True)
class ProcessSpec:
    """One process: its name, argv (run from `cwd`) and the variables added to the environment."""

    name: str
    argv: tuple[str, ...]
    cwd: Path
    environment: Mapping[str, str] = field(default_factory=dict)


@dataclass
class Supervised:
    """A spec with its running process and history."""

    spec: ProcessSpec
    process: subprocess.Popen[bytes] | None = None
    log: IO[bytes] | None = None
    started_at_s: float = 0.0
    restarts: int = 0
    crashes_in_row: int = 0
    restart_at_s: float | None = None
    finished: bool = False
    exit_codes: list[int] = field(default_factory=list)


class Supervisor:
    """Runs specs as child processes; `poll()` restarts crashed ones; `stop()` ends them all."""

    def __init__(
        self,
        specs: Sequence[ProcessSpec],
        log_dir: Path,
        *,
        backoff_min_s: float = DEFAULT_BACKOFF_MIN_S,
        backoff_max_s: float = DEFAULT_BACKOFF_MAX_S,
        base_environment: Mapping[str, str] | None = None,
    ) -> None:
        self.children = {spec.name: Supervised(spec) for spec in specs}
        if len(self.children) != len(specs):
            raise ValueError("process names must be unique")
        self.log_dir = log_dir
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self._base_environment = dict(os.environ if base_environment is None else base_environment)
        self._stopping = False

    def log_path(self, name: str) -> Path:
        return self.log_dir / f"{name}.log"

    def start(self) -> None:
        """Start every process, in the specs' order (the router first)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for child in self.children.values():
            self._start(child)

    def _start(self, child: Supervised) -> None:
        if child.log is None:
            child.log = self.log_path(child.spec.name).open("ab")
        environment = {**self._base_environment, **child.spec.environment}
        child.process = subprocess.Popen(
            list(child.spec.argv),
            cwd=child.spec.cwd,
            env=environment,
            stdin=subprocess.DEVNULL,
            stdout=child.log,
            stderr=subprocess.STDOUT,
            # Its own process group: a Ctrl-C in the terminal reaches the launcher, which stops the
            # children in order, rather than every child at once.
            start_new_session=True,
        )
        child.started_at_s = time.monotonic()
        child.restart_at_s = None

    def poll(self) -> list[str]:
        """Restart what crashed (after its backoff); the names of the processes (re)started now."""
        now_s = time.monotonic()
        restarted: list[str] = []
        for child in self.children.values():
            if child.finished or self._stopping:
                continue
            process = child.process
            if process is not None and process.poll() is not None:
                code = process.returncode
                child.exit_codes.append(code)
                child.process = None
                if code == 0:
                    child.finished = True
                    continue
                ran_s = now_s - child.started_at_s
                child.crashes_in_row = 1 if ran_s >= STABLE_AFTER_S else child.crashes_in_row + 1
                delay_s = min(self.backoff_min_s * 2 ** (child.crashes_in_row - 1), self.backoff_max_s)
                child.restart_at_s = now_s + delay_s
            if child.process is None and child.restart_at_s is not None and now_s >= child.restart_at_s:
                self._start(child)
                child.restarts += 1
                restarted.append(child.spec.name)
        return restarted

    def running(self, name: str) -> bool:
        process = self.children[name].process
        return process is not None and process.poll() is None

    def pid(self, name: str) -> int | None:
        process = self.children[name].process
        return None if process is None else process.pid

    def restarts(self) -> dict[str, int]:
        return {name: child.restarts for name, child in self.children.items()}

    def stop(self, grace_s: float = STOP_GRACE_S) -> dict[str, int | None]:
        """SIGTERM the services (newest first), then the first process (the router); SIGKILL what
        outlives the grace. The exit codes by name (None: it was not running)."""
        self._stopping = True
        names = list(self.children)
        codes: dict[str, int | None] = {}
        for group in (names[:0:-1], names[:1]):
            for name in group:
                process = self.children[name].process
                if process is not None and process.poll() is None:
                    process.send_signal(signal.SIGTERM)
            deadline_s = time.monotonic() + grace_s
            for name in group:
                process = self.children[name].process
                if process is None:
                    codes[name] = None
                    continue
                while process.poll() is None and time.monotonic() < deadline_s:
                    time.sleep(_POLL_S)
                if process.poll() is None:
                    process.kill()
                    process.wait()
                codes[name] = process.returncode
        for child in self.children.values():
            if child.log is not None:
                child.log.close()
                child.log = None
        return codes
