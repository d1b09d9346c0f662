"""Payload bytes go into MCAP unchanged and come back decodable, by us and by generic tools."""

from __future__ import annotations

from pathlib import Path

from google.protobuf.message import Message
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory

from hitchview.msgs import codec
from hitchview.transport import keys

VEHICLE = "test"


def _write(path: Path, records: list[tuple[str, Message]]) -> None:
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}
        for topic, msg in records:
            info = codec.mcap_schema(type(msg))
            if info.name not in schema_ids:
                schema_ids[info.name] = writer.register_schema(
                    name=info.name, encoding=info.encoding, data=info.data
                )
            if topic not in channel_ids:
                channel_ids[topic] = writer.register_channel(
                    topic=topic, message_encoding=codec.MCAP_MESSAGE_ENCODING, schema_id=schema_ids[info.name]
                )
            stamp_ns = codec.now_ns()
            writer.add_message(
                channel_id=channel_ids[topic],
                log_time=stamp_ns,
                publish_time=stamp_ns,
                data=codec.encode(msg),
            )
        writer.finish()


def _records(examples: dict[str, Message]) -> list[tuple[str, Message]]:
    return [
        (keys.imu_orientation(VEHICLE, "trailer"), examples["hitchview.v1.ImuOrientation"]),
        (keys.orientation_fused(VEHICLE), examples["hitchview.v1.FusedOrientation"]),
        (keys.camera_image(VEHICLE, "cam1"), examples["foxglove.CompressedImage"]),
        (keys.tf(VEHICLE), examples["foxglove.FrameTransforms"]),
        (keys.imu_orientation(VEHICLE, "trailer"), examples["hitchview.v1.ImuOrientation"]),
    ]


def test_mcap_round_trip_with_our_codec(tmp_path: Path, examples: dict[str, Message]) -> None:
    records = _records(examples)
    path = tmp_path / "rec.mcap"
    _write(path, records)
    with path.open("rb") as stream:
        read = list(make_reader(stream).iter_messages())
    assert len(read) == len(records)
    for (topic, msg), (schema, channel, message) in zip(records, read, strict=True):
        assert channel.topic == topic
        assert schema.encoding == "protobuf"
        assert channel.message_encoding == "protobuf"
        assert message.data == codec.encode(msg)  # stored bytes = wire bytes
        assert schema.name == keys.schema_name_for_key(topic)
        assert codec.decode(schema.name, message.data) == msg


def test_mcap_schema_is_self_contained(tmp_path: Path, examples: dict[str, Message]) -> None:
    # mcap_protobuf builds message classes from the stored FileDescriptorSet alone, as Foxglove does.
    records = _records(examples)
    path = tmp_path / "rec.mcap"
    _write(path, records)
    with path.open("rb") as stream:
        decoded = list(make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert len(decoded) == len(records)
    for (_, msg), (_, _, _, proto) in zip(records, decoded, strict=True):
        assert proto.SerializeToString() == msg.SerializeToString()


def test_mcap_schema_lists_dependencies_first() -> None:
    from google.protobuf.descriptor_pb2 import FileDescriptorSet

    fds = FileDescriptorSet.FromString(codec.mcap_schema("hitchview.v1.FusedOrientation").data)
    names = [f.name for f in fds.file]
    assert names == ["hitchview/v1/common.proto", "hitchview/v1/orientation.proto"]
    fds = FileDescriptorSet.FromString(codec.mcap_schema("foxglove.CompressedImage").data)
    assert [f.name for f in fds.file][-1] == "foxglove/CompressedImage.proto"
    assert "google/protobuf/timestamp.proto" in [f.name for f in fds.file]
