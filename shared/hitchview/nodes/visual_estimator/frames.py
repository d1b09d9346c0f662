"""Camera frames kept per camera, and the choice of one frame set to estimate from.

The cameras are not synchronised: each pair's two frames must be captured within `max_skew_ns` of
each other, and the whole set within it, so that one stamp stands for all of them. A few frames
per camera are kept so that a set can be found when the cameras' phases drift apart. They are
kept as they arrived (encoded, `adapters.images.EncodedFrame`); only the chosen set is decoded.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ["HISTORY_FRAMES", "Frame", "FrameSet", "FrameStore", "select_stamps"]

# Frames kept per camera: about 270 ms at 15 Hz, more than one tick of the estimator at 5 Hz.
HISTORY_FRAMES = 4


class Stamped(Protocol):
    @property
    def stamp_ns(self) -> int: ...


S = TypeVar("S", bound=Stamped)


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded (grey, reduced) camera frame and its capture stamp."""

    stamp_ns: int
    image: NDArray[np.uint8]


@dataclass(frozen=True, slots=True)
class FrameSet:
    """The frames one estimate uses, by camera id; `stamp_ns` is the mean of their capture stamps."""

    frames: dict[str, Frame]

    @property
    def stamp_ns(self) -> int:
        stamps = [frame.stamp_ns for frame in self.frames.values()]
        return round(sum(stamps) / len(stamps))

    @property
    def newest_ns(self) -> int:
        return max(frame.stamp_ns for frame in self.frames.values())


def select_stamps(
    stamps: Mapping[str, Sequence[int]],
    pairs: Sequence[tuple[str, str]],
    max_skew_ns: int,
    newer_than_ns: int | None = None,
) -> dict[str, int] | None:
    """The capture stamp to use per camera: the set with the most complete pairs, newest first.

    A set spans at most `max_skew_ns` (newest - oldest); a pair is complete when both its cameras
    have a frame in it, and only complete pairs' cameras are returned. `newer_than_ns`: the set must
    hold a frame captured after it (the previous set's newest), so no set is estimated twice.
    None when no set has a complete pair.
    """
    anchors = sorted({s for cam_stamps in stamps.values() for s in cam_stamps}, reverse=True)
    best: dict[str, int] | None = None
    best_pairs = 0
    for anchor in anchors:
        if newer_than_ns is not None and anchor <= newer_than_ns:
            break
        # The set whose newest frame is `anchor`: each camera's newest frame in [anchor - skew, anchor].
        chosen: dict[str, int] = {}
        for cam, cam_stamps in stamps.items():
            inside = [s for s in cam_stamps if anchor - max_skew_ns <= s <= anchor]
            if inside:
                chosen[cam] = max(inside)
        complete = [(a, b) for a, b in pairs if a in chosen and b in chosen]
        if len(complete) > best_pairs:
            cams = {cam for pair in complete for cam in pair}
            candidate = {cam: chosen[cam] for cam in cams}
            if newer_than_ns is None or max(candidate.values()) > newer_than_ns:
                best, best_pairs = candidate, len(complete)
                if best_pairs == len(pairs):
                    break  # the newest set with every pair: nothing better comes
    return best


class FrameStore(Generic[S]):
    """The newest `HISTORY_FRAMES` frames of each camera (thread-safe: intakes add, the estimator
    takes)."""

    def __init__(self, camera_ids: Sequence[str], history: int = HISTORY_FRAMES) -> None:
        self._lock = threading.Lock()
        self._frames: dict[str, collections.deque[S]] = {
            cam: collections.deque(maxlen=history) for cam in camera_ids
        }

    def add(self, camera_id: str, frame: S) -> None:
        with self._lock:
            self._frames[camera_id].append(frame)

    def take(
        self, pairs: Sequence[tuple[str, str]], max_skew_ns: int, newer_than_ns: int | None
    ) -> dict[str, S] | None:
        """The frames of the set `select_stamps` chooses, by camera, or None."""
        with self._lock:
            frames = {cam: list(deque) for cam, deque in self._frames.items()}
        stamps = {cam: [f.stamp_ns for f in cam_frames] for cam, cam_frames in frames.items()}
        chosen = select_stamps(stamps, pairs, max_skew_ns, newer_than_ns)
        if chosen is None:
            return None
        return {cam: next(f for f in frames[cam] if f.stamp_ns == stamp) for cam, stamp in chosen.items()}
