"""The two IMUs' samples merged into stamp order: runs of one body's samples arriving before the
other's of the same times come out interleaved, the newer sample of a pair waits for nothing, a
body whose stream stopped is waited for only within the window, and an out-of-order sample of one
body passes at once."""

from __future__ import annotations

import pytest

from hitchview.core.samples import ImuSample
from hitchview.fusion.merge import ImuMerge

MS = 1_000_000
WINDOW_NS = 200 * MS
# The filter's default pairing skew.
TOLERANCE_NS = 40 * MS
# The simulated IMUs: 20 Hz, the trailer's 2 ms after the tractor's.
PERIOD_NS = 50 * MS
TRAILER_OFFSET_NS = 2 * MS


def _sample(body: str, stamp_ns: int) -> ImuSample:
    return ImuSample(stamp_ns, body, 0x80 if body == "tractor" else 0x81, 0.0, 0.0, 0.0)


def _stream(body: str, n: int) -> list[ImuSample]:
    offset = TRAILER_OFFSET_NS if body == "trailer" else 0
    return [_sample(body, k * PERIOD_NS + offset) for k in range(n)]


def _stamps(samples: list[ImuSample]) -> list[tuple[str, int]]:
    return [(s.frame_id, s.stamp_ns) for s in samples]


def test_runs_of_one_body_come_out_in_stamp_order_with_the_other_s() -> None:
    tractor, trailer = _stream("tractor", 6), _stream("trailer", 6)
    # As seen under load: three of one body, then three of the other, then alternating.
    arrivals = [
        *tractor[:3],
        *trailer[:3],
        trailer[3],
        tractor[3],
        tractor[4],
        trailer[4],
        trailer[5],
        tractor[5],
    ]
    merge = ImuMerge(WINDOW_NS, TOLERANCE_NS)
    out = [due for sample in arrivals for due in merge.push(sample)]
    # The last trailer sample, newer than every tractor one, is due with its pair's tractor sample.
    assert _stamps(out) == _stamps(sorted([*tractor, *trailer], key=lambda s: s.stamp_ns))
    assert merge.held() == 0 and merge.released_by_window == 0


def test_the_older_sample_of_a_pair_waits_for_the_newer_and_nothing_else() -> None:
    merge = ImuMerge(WINDOW_NS, TOLERANCE_NS)
    tractor, trailer = _stream("tractor", 2), _stream("trailer", 2)
    assert merge.push(tractor[0]) == []  # the trailer's sample of its time may come
    assert _stamps(merge.push(trailer[0])) == _stamps([tractor[0], trailer[0]])
    assert merge.push(tractor[1]) == []
    assert _stamps(merge.push(trailer[1])) == _stamps([tractor[1], trailer[1]])


def test_a_silent_body_is_waited_for_only_within_the_window() -> None:
    merge = ImuMerge(WINDOW_NS, TOLERANCE_NS)
    tractor = _stream("tractor", 10)
    out = [due for sample in tractor for due in merge.push(sample)]
    # The trailer never spoke: each tractor sample is due once it lies the window behind the newest.
    assert _stamps(out) == _stamps([s for s in tractor if tractor[-1].stamp_ns - s.stamp_ns > WINDOW_NS])
    assert merge.released_by_window == len(out)
    # The trailer comes back: the tractor's samples up to its stamp are due, and then it.
    back = _sample("trailer", tractor[-1].stamp_ns + TRAILER_OFFSET_NS)
    assert _stamps(merge.push(back)) == _stamps([*tractor[len(out) :], back])
    assert merge.held() == 0


def test_a_sample_older_than_its_own_body_s_newest_passes_at_once() -> None:
    merge = ImuMerge(WINDOW_NS, TOLERANCE_NS)
    assert merge.push(_sample("tractor", 100 * MS)) == []
    late = _sample("tractor", 50 * MS)
    assert merge.push(late) == [late]
    assert merge.held() == 1


def test_clear_forgets_what_waits() -> None:
    merge = ImuMerge(WINDOW_NS, TOLERANCE_NS)
    merge.push(_sample("tractor", 100 * MS))
    merge.clear()
    assert merge.held() == 0
    # A new timeline that starts earlier is not "late".
    assert merge.push(_sample("trailer", 10 * MS)) == []


def test_bad_input_names_the_field() -> None:
    with pytest.raises(ValueError, match="window_ns"):
        ImuMerge(-1, TOLERANCE_NS)
    with pytest.raises(ValueError, match="tolerance_ns"):
        ImuMerge(WINDOW_NS, -1)
    with pytest.raises(ValueError, match="frame_id"):
        ImuMerge(WINDOW_NS, TOLERANCE_NS).push(_sample("dolly", 0))
