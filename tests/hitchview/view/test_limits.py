"""The view's rate limits: in stamp time, on a fixed grid, with every drop counted."""

from __future__ import annotations

import itertools

from hitchview.core.vocabulary import NS_PER_S
from hitchview.view.limits import StampRateLimiter, period_ns

START_NS = 1_767_000_000 * NS_PER_S


def _stamps(rate_hz: float, seconds: float) -> list[int]:
    return [START_NS + round(i * NS_PER_S / rate_hz) for i in range(round(rate_hz * seconds))]


def test_a_15_hz_stream_limited_to_2_hz_keeps_two_per_second_and_counts_the_rest() -> None:
    limiter = StampRateLimiter({"cam1": period_ns(2.0)})
    stamps = _stamps(15.0, 10.0)
    kept = [s for s in stamps if limiter.admit("cam1", s)]
    assert len(kept) == 20  # not 10 / (8 frames / 15 Hz) = 18.75: the slots stay on a 0.5 s grid
    counts = limiter.counts()["cam1"]
    assert (counts.admitted, counts.dropped) == (20, 130)
    assert limiter.dropped == 130
    # No two kept frames closer than a frame short of the period.
    assert min(b - a for a, b in itertools.pairwise(kept)) >= period_ns(2.0) - period_ns(15.0)


def test_entities_are_limited_apart_and_unlisted_ones_pass_at_full_rate() -> None:
    limiter = StampRateLimiter({"bev": period_ns(4.0)}, default_period_ns=period_ns(None))
    stamps = _stamps(100.0, 1.0)
    assert sum(limiter.admit("bev", s) for s in stamps) == 4
    assert sum(limiter.admit("plots/tractor/yaw", s) for s in stamps) == 100
    assert limiter.counts()["plots/tractor/yaw"].dropped == 0


def test_the_grid_restarts_after_a_gap_and_when_time_goes_back() -> None:
    limiter = StampRateLimiter({"x": period_ns(1.0)})
    assert limiter.admit("x", START_NS)
    assert not limiter.admit("x", START_NS + NS_PER_S // 2)
    gap_ns = START_NS + 10 * NS_PER_S + 123
    assert limiter.admit("x", gap_ns)  # after the gap: a new grid from here
    assert not limiter.admit("x", gap_ns + NS_PER_S - 1)
    assert limiter.admit("x", gap_ns + NS_PER_S)
    assert limiter.admit("x", START_NS)  # a replay that loops starts over
    assert not limiter.admit("x", START_NS + 1)
