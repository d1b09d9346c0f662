"""The generic MCAP writer: one schema record per schema, one channel per key, the payload bytes unchanged."""

from __future__ import annotations

from pathlib import Path

import pytest
from google.protobuf.message import Message
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from hitchview.msgs import codec
from hitchview.recording.mcap_writer import McapWriter
from hitchview.transport import keys

VEHICLE = "test"
T0_NS = 1_700_000_000_000_000_000


def _records(examples: dict[str, Message]) -> list[tuple[str, Message]]:
    imu = examples["hitchview.v1.ImuOrientation"]
    return [
        (keys.imu_orientation(VEHICLE, "tractor"), imu),
        (keys.imu_orientation(VEHICLE, "trailer"), imu),
        (keys.tf(VEHICLE), examples["foxglove.FrameTransforms"]),
        (keys.imu_orientation(VEHICLE, "tractor"), imu),
    ]


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_records_read_back_byte_for_byte(
    tmp_path: Path, examples: dict[str, Message], compression: str
) -> None:
    records = _records(examples)
    path = tmp_path / "rec.mcap"
    with path.open("wb") as stream, McapWriter(stream, library="test", compression=compression) as writer:  # type: ignore[arg-type]
        for i, (key, msg) in enumerate(records):
            writer.write(key, msg, log_time_ns=T0_NS + i)
        writer.add_metadata("test", {"a": "1"})
        assert writer.messages_written == len(records)
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        # Two IMU keys share one schema record; every key has its own channel.
        assert sorted(s.name for s in summary.schemas.values()) == [
            "foxglove.FrameTransforms",
            "hitchview.v1.ImuOrientation",
        ]
        assert sorted(c.topic for c in summary.channels.values()) == sorted({key for key, _ in records})
        read = list(reader.iter_decoded_messages())
    assert [channel.topic for _, channel, _, _ in read] == [key for key, _ in records]
    for (_, _, message, decoded), (_, msg) in zip(read, records, strict=True):
        assert message.data == codec.encode(msg)
        assert message.publish_time == message.log_time
        # A generic reader decodes it from the file's own schema (a class built from the descriptor).
        assert decoded.DESCRIPTOR.full_name == msg.DESCRIPTOR.full_name
        assert decoded.SerializeToString() == message.data


def test_one_key_carries_one_schema(tmp_path: Path, examples: dict[str, Message]) -> None:
    key = keys.imu_orientation(VEHICLE, "tractor")
    with (tmp_path / "rec.mcap").open("wb") as stream, McapWriter(stream, library="test") as writer:
        writer.write(key, examples["hitchview.v1.ImuOrientation"], T0_NS)
        with pytest.raises(ValueError, match="one schema per key"):
            writer.write(key, examples["foxglove.FrameTransforms"], T0_NS)
