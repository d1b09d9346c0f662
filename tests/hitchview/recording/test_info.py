"""`mcap_info`: a finished file from its summary, a truncated one from its complete records (said so)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hitchview.msgs import ImuOrientation
from hitchview.recording.info import mcap_info
from hitchview.recording.mcap_writer import McapWriter
from hitchview.recording.recover import McapFileError, scan
from hitchview.transport import keys

VEHICLE = "test"
T0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 10_000_000  # 100 Hz
N_MESSAGES = 201  # two seconds at 100 Hz on one key, half of that on the other
CHUNK_SIZE_BYTES = 2_000


def _write(path: Path) -> None:
    with (
        path.open("wb") as stream,
        McapWriter(
            stream, library="test-lib", compression="lz4", chunk_size_bytes=CHUNK_SIZE_BYTES
        ) as writer,
    ):
        for i in range(N_MESSAGES):
            stamp_ns = T0_NS + i * PERIOD_NS
            msg = ImuOrientation(stamp_ns=stamp_ns, frame_id="tractor", source_address=0x80)
            writer.write(keys.imu_orientation(VEHICLE, "tractor"), msg, log_time_ns=stamp_ns)
            if i % 2 == 0:
                writer.write(keys.imu_orientation(VEHICLE, "trailer"), msg, log_time_ns=stamp_ns)


def test_info_of_a_finished_and_a_truncated_file(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    _write(path)
    info = mcap_info(path)
    assert info.complete and info.library == "test-lib" and info.compression == ["lz4"]
    assert info.messages == N_MESSAGES + (N_MESSAGES + 1) // 2
    assert info.duration_s == pytest.approx(2.0)
    assert info.schemas == ["hitchview.v1.ImuOrientation"]
    by_topic = {c.topic: c for c in info.channels}
    tractor = by_topic[keys.imu_orientation(VEHICLE, "tractor")]
    trailer = by_topic[keys.imu_orientation(VEHICLE, "trailer")]
    assert tractor.messages == N_MESSAGES and tractor.rate_hz == pytest.approx(100.0)
    assert trailer.rate_hz == pytest.approx(50.0, rel=0.02)
    assert tractor.schema == "hitchview.v1.ImuOrientation"
    text = "\n".join(info.lines())
    assert "complete" in text and tractor.topic in text

    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) // 2])
    cut = mcap_info(path)
    assert not cut.complete and "cut short" in cut.problem
    assert cut.messages == scan(path).message_count and 0 < cut.messages < info.messages
    assert "TRUNCATED" in "\n".join(cut.lines())
    assert cut.as_dict()["truncated"] is True


def test_info_of_what_is_not_mcap(tmp_path: Path) -> None:
    path = tmp_path / "noise.mcap"
    path.write_bytes(b"not an mcap file at all")
    with pytest.raises(McapFileError, match=r"noise\.mcap: not an MCAP file"):
        mcap_info(path)
    with pytest.raises(McapFileError, match="cannot read"):
        mcap_info(tmp_path / "missing.mcap")
