"""The camera agent's capture thread: reads its source, keeps only the newest frame, reconnects.

    slot = LatestFrame()
    capture = Capture(lambda: open_source(...), slot, Backoff(0.5, 10.0), health)
    capture.start()
    frame = slot.wait_newer(0.1)     # the newest frame not taken yet, or None
    capture.stop()

Latest frame wins: one slot, a frame that arrives before the previous one was taken replaces it
(counted in `superseded`), so a slow publisher skips frames and never queues them. A source that
fails to open or drops is reopened after a wait that doubles from `Backoff.first_s` up to
`Backoff.max_s` (reset once frames flow again); every failure is counted and recorded in health.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from hitchview.nodes.camera_agent.sources import (
    CapturedFrame,
    FrameReader,
    MalformedFrameError,
    SourceLostError,
)
from hitchview.service import Health

__all__ = ["Backoff", "Capture", "LatestFrame"]

_log = logging.getLogger(__name__)

# How long `stop` waits for the capture thread: a blocked live read ends within the read timeout,
# but a stop must finish within 2 s, so a thread still blocked is left (a daemon) and logged.
JOIN_TIMEOUT_S = 1.0
# Log the first malformed frame and then one in this many.
LOG_EVERY_N = 100


@dataclass(frozen=True, slots=True)
class Backoff:
    """Waits between attempts to open a source: first_s, doubling, at most max_s."""

    first_s: float
    max_s: float
    factor: float = 2.0


class LatestFrame:
    """One slot holding the newest captured frame (thread-safe: the capture puts, the publisher takes)."""

    def __init__(self) -> None:
        self._ready = threading.Condition()
        self._frame: CapturedFrame | None = None
        self._captured = 0
        self._superseded = 0

    def put(self, frame: CapturedFrame) -> None:
        with self._ready:
            if self._frame is not None:
                self._superseded += 1
            self._frame = frame
            self._captured += 1
            self._ready.notify_all()

    def wait_newer(self, timeout_s: float) -> CapturedFrame | None:
        """The newest frame not taken yet, or None after `timeout_s` s without one."""
        with self._ready:
            if not self._ready.wait_for(lambda: self._frame is not None, timeout=timeout_s):
                return None
            frame, self._frame = self._frame, None
            return frame

    def counters(self) -> dict[str, int]:
        """For health: `received` (frames captured), `superseded` (replaced before being taken)."""
        with self._ready:
            return {"received": self._captured, "superseded": self._superseded}


class Capture:
    """Reads frames from `open_reader()`'s readers into `slot` on a thread of its own."""

    def __init__(
        self,
        open_reader: Callable[[], FrameReader],
        slot: LatestFrame,
        backoff: Backoff,
        health: Health,
        what: str,
    ) -> None:
        self._open_reader = open_reader
        self._slot = slot
        self._backoff = backoff
        self._health = health
        self.what = what
        self._lock = threading.Lock()
        self._counters = dict.fromkeys(("open_failures", "stream_drops", "reconnects", "frames_malformed"), 0)
        self._connected = False
        self._last_failure = ""
        self._retry_at_s: float | None = None
        self._stop = threading.Event()
        self.ended = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"capture-{what}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.ident is not None:
            self._thread.join(JOIN_TIMEOUT_S)
            if self._thread.is_alive():
                _log.warning("%s: capture still blocked in a read; left to end with the process", self.what)

    def counters(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counters)

    def state(self) -> tuple[bool, str, float | None]:
        """(connected, the last failure, seconds until the next attempt or None)."""
        with self._lock:
            retry_at_s = self._retry_at_s
            left_s = None if retry_at_s is None else max(0.0, retry_at_s - time.monotonic())
            return self._connected, self._last_failure, left_s

    def _count(self, name: str) -> int:
        with self._lock:
            self._counters[name] += 1
            return self._counters[name]

    def _failed(self, counter: str, text: str, delay_s: float) -> None:
        self._count(counter)
        self._health.record_error(text)
        with self._lock:
            self._connected = False
            self._last_failure = text
            self._retry_at_s = time.monotonic() + delay_s
        _log.warning("%s; retrying in %.1f s", text, delay_s)

    def _loop(self) -> None:
        delay_s = self._backoff.first_s
        failed_before = False
        while not self._stop.is_set():
            try:
                reader = self._open_reader()
            except SourceLostError as exc:
                self._failed("open_failures", str(exc), delay_s)
            else:
                if failed_before:
                    self._count("reconnects")
                with self._lock:
                    self._connected, self._retry_at_s = True, None
                try:
                    if self._read_all(reader):
                        return
                    delay_s = self._backoff.first_s  # frames flowed: the next failure starts over
                except SourceLostError as exc:
                    self._failed("stream_drops", str(exc), self._backoff.first_s)
                    delay_s = self._backoff.first_s
                finally:
                    reader.close()
            failed_before = True
            if self._stop.wait(delay_s):
                break
            delay_s = min(delay_s * self._backoff.factor, self._backoff.max_s)
        with self._lock:
            self._connected = False

    def _read_all(self, reader: FrameReader) -> bool:
        """Frames into the slot until stopped (False) or the source ended (True, `ended` set);
        SourceLostError when it drops."""
        while not self._stop.is_set():
            try:
                frame = reader.read(self._stop)
            except MalformedFrameError as exc:
                n = self._count("frames_malformed")
                self._health.count_malformed()
                self._health.record_error(str(exc))
                if n == 1 or n % LOG_EVERY_N == 0:
                    _log.warning("dropped malformed frame #%d: %s", n, exc)
                continue
            if frame is None:
                if not self._stop.is_set():
                    _log.info("%s: the source ended", self.what)
                    self.ended.set()
                    return True
                return False
            self._slot.put(frame)
        return False
