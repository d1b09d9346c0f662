"""Codec: round trips, validation, garbage handling, registry and time helpers."""

from __future__ import annotations

import random

import pytest
from google.protobuf.message import Message

from hitchview.errors import DecodeError
from hitchview.msgs import codec
from hitchview.msgs.codec import ArticulationEstimate, CanFrameBatch, ImuOrientation

GARBAGE_TRIALS = 300
GARBAGE_MAX_LEN = 64
SEED = 20240611


def test_examples_cover_every_schema(examples: dict[str, Message]) -> None:
    assert set(examples) == set(codec.schema_names())


def test_round_trip_every_schema(examples: dict[str, Message]) -> None:
    for name, msg in examples.items():
        payload = codec.encode(msg)
        assert isinstance(payload, bytes)
        by_name = codec.decode(name, payload)
        by_class = codec.decode(type(msg), payload)
        assert by_name == msg, name
        assert by_class == msg, name
        assert type(by_class) is type(msg)


def test_encode_is_plain_protobuf(examples: dict[str, Message]) -> None:
    # The wire bytes are exactly SerializeToString(): what MCAP tools expect.
    for msg in examples.values():
        assert codec.encode(msg) == msg.SerializeToString()


def test_schema_lookup() -> None:
    assert codec.schema_class("hitchview.v1.ImuOrientation") is ImuOrientation
    assert codec.schema_class(ImuOrientation) is ImuOrientation
    assert codec.schema_name(ImuOrientation(stamp_ns=1)) == "hitchview.v1.ImuOrientation"
    with pytest.raises(KeyError, match=r"hitchview\.v1\.Nope"):
        codec.schema_class("hitchview.v1.Nope")


@pytest.mark.parametrize("payload", [b"", b"\xff" * 10, b"\x0a\x05ab", b"\x08"])
def test_garbage_raises_decode_error(payload: bytes) -> None:
    for name in codec.schema_names():
        with pytest.raises(DecodeError, match=name.replace(".", r"\.")):
            codec.decode(name, payload)


def test_random_bytes_never_decode_nor_escape(examples: dict[str, Message]) -> None:
    rng = random.Random(SEED)
    for name in codec.schema_names():
        for _ in range(GARBAGE_TRIALS):
            payload = rng.randbytes(rng.randint(0, GARBAGE_MAX_LEN))
            with pytest.raises(DecodeError):
                codec.decode(name, payload)


def test_truncated_payload_raises(examples: dict[str, Message]) -> None:
    payload = codec.encode(examples["hitchview.v1.CanFrameBatch"])
    with pytest.raises(DecodeError, match="CanFrameBatch"):
        codec.decode(CanFrameBatch, payload[: len(payload) // 2])


def test_other_schema_bytes_are_rejected(examples: dict[str, Message]) -> None:
    # CAN batch bytes parse as an ImuOrientation (fields 1 and 2 agree) but do not validate. Not every
    # such confusion is caught by validation: the zenoh encoding names the schema for that.
    payload = codec.encode(examples["hitchview.v1.CanFrameBatch"])
    with pytest.raises(DecodeError, match="frame_id must be one of"):
        codec.decode(ImuOrientation, payload)


def test_validation_can_be_skipped() -> None:
    assert codec.decode(ImuOrientation, b"", validate=False) == ImuOrientation()


def test_encode_refuses_malformed_messages() -> None:
    with pytest.raises(ValueError, match="stamp_ns must be > 0"):
        codec.encode(ImuOrientation(frame_id="tractor"))
    with pytest.raises(ValueError, match="frame_id must be one of"):
        codec.encode(ImuOrientation(stamp_ns=1, frame_id="truck"))
    with pytest.raises(ValueError, match="covariance must have 0 or 9 values"):
        codec.encode(
            ArticulationEstimate(
                stamp_ns=1,
                frame_id="tractor",
                child_frame_id="trailer",
                rotation=codec.Rotation(),
                covariance=[1.0],
            )
        )
    with pytest.raises(ValueError, match="arbitration_id"):
        codec.encode(
            CanFrameBatch(
                stamp_ns=1, frame_id="can0", frames=[codec.CanFrame(stamp_ns=1, arbitration_id=0x800)]
            )
        )
    assert codec.encode(ImuOrientation(frame_id="tractor"), validate=False)


def test_encode_refuses_unregistered_types() -> None:
    with pytest.raises(TypeError, match="Rotation"):
        codec.encode(codec.Rotation())


def test_timestamp_helpers() -> None:
    stamp_ns = 1_765_000_000_987_654_321
    ts = codec.timestamp_from_ns(stamp_ns)
    assert (ts.seconds, ts.nanos) == (1_765_000_000, 987_654_321)
    assert codec.ns_from_timestamp(ts) == stamp_ns
    assert codec.now_ns() > stamp_ns - 10**18  # plausibly "ns since the epoch", not seconds


def test_lazy_package_exports() -> None:
    import hitchview.msgs as msgs

    assert msgs.encode is codec.encode
    assert msgs.ImuOrientation is ImuOrientation
    with pytest.raises(AttributeError):
        _ = msgs.does_not_exist
