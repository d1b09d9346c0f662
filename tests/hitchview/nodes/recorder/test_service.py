"""The recorder in-process over a router on 127.0.0.1: what is published under the vehicle goes into
MCAP byte for byte, every channel with its schema, counts equal to what was published; a key outside
the layout without a known schema is dropped and counted; the file is finished when it stops."""

from __future__ import annotations

import collections
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import pytest
import zenoh
from google.protobuf.message import Message
from mcap.reader import make_reader

from hitchview.config.vehicle import load_vehicle
from hitchview.errors import ConfigError
from hitchview.msgs import CanFrameBatch, ImuOrientation, encode
from hitchview.nodes.recorder.service import RecorderService, RecorderSettings, output_path
from hitchview.service import load_settings, running_service
from hitchview.testing import SIM_VEHICLE
from hitchview.transport import Publisher, keys
from hitchview.transport.testing import wait_until

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
EXAMPLE = Path(__file__).resolve().parents[4] / "services" / "recorder" / "settings.example.yaml"
N_IMU = 30
N_CAN = 20
WAIT_S = 10.0


def test_records_what_was_published(
    router_endpoint: str, connect: Callable[[], zenoh.Session], examples: dict[str, Message], tmp_path: Path
) -> None:
    out = tmp_path / "rec.mcap"
    settings = RecorderSettings(vehicle=str(SIM_VEHICLE), router=router_endpoint, output=str(out))
    session = connect()
    imu_msg = examples["hitchview.v1.ImuOrientation"]
    can_msg = examples["hitchview.v1.CanFrameBatch"]
    assert isinstance(imu_msg, ImuOrientation) and isinstance(can_msg, CanFrameBatch)
    imu_key, can_key = keys.imu_orientation(VEHICLE, "tractor"), keys.can_frames(VEHICLE, "can0")
    with running_service(RecorderService, settings) as svc:
        imu = Publisher(session, imu_key, ImuOrientation)
        can = Publisher(session, can_key, CanFrameBatch)
        assert imu.wait_for_subscribers(WAIT_S) and can.wait_for_subscribers(WAIT_S)
        for i in range(N_IMU):
            imu_msg.stamp_ns += 1
            imu.put(imu_msg)
            if i < N_CAN:
                can.put(can_msg)
        # A key outside the layout with no schema: counted, not recorded. One outside the vehicle: not seen.
        session.put(f"hitchview/{VEHICLE}/scratch", b"hello", encoding=zenoh.Encoding.TEXT_PLAIN)
        session.put(imu_key.replace(VEHICLE, "other-vehicle"), encode(imu_msg))
        recorder = svc.ctx.health
        assert wait_until(lambda: recorder.counters()["messages_written"] >= N_IMU + N_CAN, WAIT_S)
        assert wait_until(lambda: recorder.counters()["unknown_dropped"] == 1, WAIT_S)
        counters = recorder.counters()
        assert counters["bytes_written"] >= N_IMU * len(encode(imu_msg))
        assert counters["keys_seen"] >= 2
    with out.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None  # finished: summary and index
        by_topic = collections.Counter(channel.topic for _, channel, _ in reader.iter_messages())
        for channel in summary.channels.values():
            assert channel.schema_id in summary.schemas, channel.topic
            assert channel.message_encoding == "protobuf"
        names = {
            summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id].name
            for c in summary.channels
        }
        payloads = [m.data for _, ch, m in reader.iter_messages(topics=[can_key])]
    assert by_topic[imu_key] == N_IMU and by_topic[can_key] == N_CAN
    assert names[imu_key] == "hitchview.v1.ImuOrientation" and names[can_key] == "hitchview.v1.CanFrameBatch"
    assert payloads[0] == encode(can_msg)  # the bytes as published
    assert not any("other-vehicle" in topic or "scratch" in topic for topic in by_topic)


def test_output_and_settings(tmp_path: Path) -> None:
    start = datetime(2024, 1, 31, 12, 0, 0, tzinfo=UTC)
    assert output_path("rec/{vehicle}.mcap", "v", start) == Path("rec/v.mcap")
    assert output_path("rec", "v", start) == Path("rec/v-20240131T120000Z.mcap")
    example = load_settings(RecorderSettings, EXAMPLE, {})
    assert example.keys is None and example.compression == "lz4" and example.flush_period_s == 1.0
    with pytest.raises(ConfigError, match="keys"):
        load_settings(RecorderSettings, None, {"HITCHVIEW_VEHICLE": VEHICLE, "HITCHVIEW_KEYS": "[]"})
    with pytest.raises(ConfigError, match="output"):
        load_settings(RecorderSettings, None, {"HITCHVIEW_VEHICLE": VEHICLE, "HITCHVIEW_OUTPUT": "{nope}"})
    blocker = tmp_path / "file"
    blocker.write_text("")
    settings = RecorderSettings(vehicle=str(SIM_VEHICLE), output=str(blocker / "x.mcap"))
    with pytest.raises(ConfigError, match="cannot create"):
        RecorderService(settings, load_vehicle(VEHICLE))
