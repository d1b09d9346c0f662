"""ImuSample <-> ImuOrientation."""

from __future__ import annotations

from hitchview.adapters.imu import orientation_from_sample, sample_from_orientation
from hitchview.can.j1939 import ImuMount
from hitchview.core.samples import ImuSample
from hitchview.msgs import ImuOrientation, decode, encode

T0_NS = 1_700_000_000_000_000_000


def test_sample_round_trips_through_the_message_bytes() -> None:
    sample = ImuSample(T0_NS, "trailer", 0x81, 1.25, -2.5, 170.0)
    msg = decode(ImuOrientation, encode(orientation_from_sample(sample, ImuMount("trailer"))))
    assert sample_from_orientation(msg) == sample


def test_a_message_without_valid_angles_gives_no_sample() -> None:
    msg = orientation_from_sample(ImuSample(T0_NS, "tractor", 0x80, 1.0, 2.0, 3.0), ImuMount("tractor"))
    msg.valid_mask &= ~ImuOrientation.VALID_YAW
    assert sample_from_orientation(msg) is None
