"""Latest-sample-wins subscription: for images, where a slow consumer skips frames, never queues them.

    with LatestSubscriber(session, keys.camera_image(vehicle, "cam1"), CompressedImage) as images:
        while not stop.is_set():
            received = images.wait_newer(timeout_s=0.1)   # None when nothing new arrived

One slot holds the newest decoded sample; a sample that arrives before the previous one was taken
replaces it and is counted in `superseded`. Samples reach the slot through a zenoh ring buffer and
a thread of the subscriber's own (never a zenoh thread waiting for the GIL: pubsub.Subscriber).
Decoding, malformed and wrong-schema drops are the typed `Subscriber`'s (counted, never raised).
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

import zenoh
from google.protobuf.message import Message

from hitchview.closing import Closeable
from hitchview.transport import Received, Subscriber

__all__ = ["RING_CAPACITY", "LatestSubscriber"]

# Samples zenoh keeps for the subscriber's own thread (pubsub.Subscriber's ring_capacity): enough for
# a burst (a reconnect's, a stalled thread's) to reach the slot, where each replaced sample is
# counted in `superseded` and each malformed one in `dropped_malformed`; beyond it the oldest are
# dropped uncounted. Eight 1080p JPEGs are about 3 MB.
RING_CAPACITY = 8

M = TypeVar("M", bound=Message)


class LatestSubscriber(Closeable, Generic[M]):
    """Keeps only the newest sample of `key`; `wait_newer` hands out each sample at most once."""

    def __init__(self, session: zenoh.Session, key: str, schema: type[M], *, check_key: bool = True) -> None:
        self._ready = threading.Condition()
        self._slot: Received[M] | None = None
        self._superseded = 0
        self._taken = 0
        self._subscriber: Subscriber[M] = Subscriber(
            session, key, schema, self._on_received, check_key=check_key, ring_capacity=RING_CAPACITY
        )
        self.key = key

    def _on_received(self, received: Received[M]) -> None:
        with self._ready:
            if self._slot is not None:
                self._superseded += 1
            self._slot = received
            self._ready.notify_all()

    def wait_newer(self, timeout_s: float | None = None) -> Received[M] | None:
        """The newest sample not handed out yet, or None after `timeout_s` s without one.

        timeout_s None waits until a sample comes."""
        with self._ready:
            if not self._ready.wait_for(lambda: self._slot is not None, timeout=timeout_s):
                return None
            received, self._slot = self._slot, None
            self._taken += 1
            return received

    def latest(self) -> M | None:
        """The newest decoded message (taken or not), or None before the first."""
        return self._subscriber.latest()

    @property
    def superseded(self) -> int:
        """Samples replaced by a newer one before anyone took them (skipped frames)."""
        return self._superseded

    def counters(self) -> dict[str, int]:
        """The subscriber's counters plus `superseded` and `taken`, for ServiceHealth."""
        with self._ready:
            own = {"superseded": self._superseded, "taken": self._taken}
        return {**self._subscriber.counters(), **own}

    def close(self) -> None:
        self._subscriber.close()
