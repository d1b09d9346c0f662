"""Rate limits on what the viewer logs, in the messages' stamp time, with counts of what was dropped.

Each entity (a camera's images, the BEV, the body poses, one time series) may be logged at most
once per period of stamp time. The slots follow a fixed grid from the first admitted stamp, so a
15 Hz stream limited to 2 Hz logs 2 per second on average rather than drifting to the next frame
after each half second; after a gap the grid restarts at the first stamp after it. A stamp earlier
than the last admitted one (a replay that loops, a restarted publisher) starts the entity afresh.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field

from hitchview.core.vocabulary import NS_PER_S

__all__ = ["RateCounts", "StampRateLimiter", "period_ns"]


def period_ns(rate_hz: float | None) -> int:
    """The minimum stamp spacing of a rate, ns; 0 (no limit) for None."""
    return 0 if rate_hz is None else round(NS_PER_S / rate_hz)


@dataclass
class RateCounts:
    """What one entity's limiter let through and what it dropped."""

    admitted: int = 0
    dropped: int = 0


@dataclass
class _Slot:
    last_ns: int
    due_ns: int


@dataclass
class StampRateLimiter:
    """`admit(entity, stamp_ns)` says whether to log; thread-safe (zenoh callbacks run on several threads).

    periods_ns: each entity's minimum spacing; entities not in it use default_period_ns (0: every one).
    """

    periods_ns: Mapping[str, int] = field(default_factory=dict)
    default_period_ns: int = 0
    _slots: dict[str, _Slot] = field(default_factory=dict, init=False)
    _counts: dict[str, RateCounts] = field(default_factory=dict, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False)

    def period_for(self, entity: str) -> int:
        return self.periods_ns.get(entity, self.default_period_ns)

    def admit(self, entity: str, stamp_ns: int) -> bool:
        period = self.period_for(entity)
        with self._lock:
            counts = self._counts.setdefault(entity, RateCounts())
            slot = self._slots.get(entity)
            if slot is None or stamp_ns < slot.last_ns or period == 0:
                self._slots[entity] = _Slot(stamp_ns, stamp_ns + period)
                counts.admitted += 1
                return True
            if stamp_ns < slot.due_ns:
                counts.dropped += 1
                return False
            # On the grid; after a gap longer than a period, a new grid from this stamp.
            slot.due_ns = slot.due_ns + period if stamp_ns < slot.due_ns + period else stamp_ns + period
            slot.last_ns = stamp_ns
            counts.admitted += 1
            return True

    def counts(self) -> dict[str, RateCounts]:
        """A snapshot: entity -> its counts."""
        with self._lock:
            return {entity: RateCounts(c.admitted, c.dropped) for entity, c in self._counts.items()}

    @property
    def dropped(self) -> int:
        with self._lock:
            return sum(c.dropped for c in self._counts.values())

    @property
    def admitted(self) -> int:
        with self._lock:
            return sum(c.admitted for c in self._counts.values())
