"""The two bodies' IMU samples merged into one stream in stamp order, before the filter pairs them.

Each body's samples come in order (one publisher per key), but the two keys' samples can reach a
subscriber interleaved in any order: under load the tractor's next three samples have been seen
to arrive before the trailer's three of the same times. The filter pairs a sample with the other
body's latest one, so such a run loses pairs, and the last pairs of a drive with them (the output
then stays behind the newest samples). So a sample waits until the other body's stream has come
within `tolerance_ns` of its stamp (the filter's pairing skew: a sample that could pair with it
from before has arrived, and the newer sample of a pair waits for nothing), or until it lies
`window_ns` behind the newest sample of either body (the other IMU is late or gone: its samples
are not waited for longer).

    merge = ImuMerge(window_ns=200_000_000, tolerance_ns=40_000_000)
    for sample in merge.push(received):   # the samples now due, in stamp order
        filter.process_imu(sample)
"""

from __future__ import annotations

from collections import deque

from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import BODIES


class ImuMerge:
    """Holds each body's samples until they are due; `released_by_window` counts the samples
    released because the other body's stream had not come near them within the window."""

    def __init__(self, window_ns: int, tolerance_ns: int) -> None:
        if window_ns < 0:
            raise ValueError(f"window_ns: expected >= 0, got {window_ns}")
        if tolerance_ns < 0:
            raise ValueError(f"tolerance_ns: expected >= 0, got {tolerance_ns}")
        self.window_ns = window_ns
        self.tolerance_ns = tolerance_ns
        self._held: dict[str, deque[ImuSample]] = {body: deque() for body in BODIES}
        # The newest stamp of each body seen (held or released).
        self._newest: dict[str, int | None] = dict.fromkeys(BODIES)
        self.released_by_window = 0

    def push(self, sample: ImuSample) -> list[ImuSample]:
        """Take one sample (of a body in BODIES); the samples now due, oldest first.

        A sample older than one of its own body already taken (out of order within its own
        stream) is due at once: holding it would not put it back in order.
        """
        body = sample.frame_id
        if body not in self._held:
            raise ValueError(f"frame_id: expected one of {BODIES}, got {body!r}")
        newest = self._newest[body]
        if newest is not None and sample.stamp_ns < newest:
            return [sample]
        self._newest[body] = sample.stamp_ns
        self._held[body].append(sample)
        return self._due()

    def held(self) -> int:
        """How many samples wait."""
        return sum(len(queue) for queue in self._held.values())

    def clear(self) -> None:
        """Forget everything (a restart of the timeline)."""
        for queue in self._held.values():
            queue.clear()
        self._newest = dict.fromkeys(BODIES)

    def _due(self) -> list[ImuSample]:
        due: list[ImuSample] = []
        newest_any = max(stamp for stamp in self._newest.values() if stamp is not None)
        while True:
            heads = {body: queue[0] for body, queue in self._held.items() if queue}
            if not heads:
                return due
            body = min(heads, key=lambda b: heads[b].stamp_ns)
            head = heads[body]
            if len(heads) < len(self._held):
                # The other body holds nothing: due once its stream has come within the tolerance
                # of this stamp, or once this lies the window behind the newest sample.
                other = next(b for b in self._held if b != body)
                stamp = self._newest[other]
                passed = stamp is not None and stamp >= head.stamp_ns - self.tolerance_ns
                if not passed:
                    if newest_any - head.stamp_ns <= self.window_ns:
                        return due
                    self.released_by_window += 1
            due.append(self._held[body].popleft())
