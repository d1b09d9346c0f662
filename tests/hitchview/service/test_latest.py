"""Latest-sample-wins: a slow consumer gets the newest sample, never a backlog."""

from __future__ import annotations

from collections.abc import Callable

import zenoh

from hitchview.msgs import ImuOrientation
from hitchview.service import LatestSubscriber
from hitchview.transport import Publisher, encoding_for, keys
from hitchview.transport.testing import wait_until

VEHICLE = "truck1"
T0_NS = 1_700_000_000_000_000_000
N = 50
WAIT_S = 5.0
NOTHING_NEW_S = 0.05


def test_only_the_newest_sample_is_kept(connect: Callable[[], zenoh.Session]) -> None:
    consumer, producer = connect(), connect()
    key = keys.imu_orientation(VEHICLE, "tractor")
    with (
        LatestSubscriber(consumer, key, ImuOrientation) as latest,
        Publisher(producer, key, ImuOrientation) as pub,
    ):
        assert pub.wait_for_subscribers(WAIT_S)
        assert latest.wait_newer(timeout_s=NOTHING_NEW_S) is None
        for i in range(N):
            pub.put(ImuOrientation(stamp_ns=T0_NS + i, frame_id="tractor"))
        # Zenoh's ring buffer before the slot may drop some of a burst too (uncounted): the newest
        # always arrives, and what reached the slot and was replaced is counted.
        assert wait_until(lambda: (m := latest.latest()) is not None and m.stamp_ns == T0_NS + N - 1, WAIT_S)
        producer.put(key, b"\xff not imu", encoding=encoding_for(ImuOrientation))
        assert wait_until(lambda: latest.counters()["dropped_malformed"] == 1, WAIT_S)
        newest = latest.wait_newer(timeout_s=WAIT_S)
        assert newest is not None and newest.msg.stamp_ns == T0_NS + N - 1
        # Taken: nothing newer is waiting, and the skipped ones are gone for good.
        assert latest.wait_newer(timeout_s=NOTHING_NEW_S) is None
        counters = latest.counters()
        assert 1 <= counters["received"] <= N and counters["taken"] == 1
        assert counters["superseded"] == counters["received"] - 1
        pub.put(ImuOrientation(stamp_ns=T0_NS + N, frame_id="tractor"))
        again = latest.wait_newer(timeout_s=WAIT_S)
        assert again is not None and again.msg.stamp_ns == T0_NS + N
        latest_msg = latest.latest()
        assert latest_msg is not None and latest_msg.stamp_ns == T0_NS + N
