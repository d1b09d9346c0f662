"""check_recording: every message read back through the file's own schemas; images decoded to their
size; channels without a schema, undecodable messages and log times that do not increase named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from hitchview.adapters.images import compressed_image, encode_jpeg
from hitchview.msgs import ImuOrientation
from hitchview.recording.check import IMAGE_SCHEMA, check_recording
from hitchview.recording.mcap_writer import McapWriter
from hitchview.recording.recover import McapFileError
from hitchview.testing import fuzzed_inputs
from hitchview.transport import keys

VEHICLE = "test"
T0_NS = 1_700_000_000_000_000_000
WIDTH, HEIGHT = 64, 48
N_IMAGES = 3
JPEG_QUALITY = 90
# Bytes that are no protobuf message (a field of wire type 7, which does not exist).
NOT_PROTOBUF = b"\xff\xff\xff\xff"
CAMERA_KEY = keys.camera_image(VEHICLE, "cam1")
BEV_KEY = keys.bev_image(VEHICLE)
IMU_KEY = keys.imu_orientation(VEHICLE, "tractor")


def _image(stamp_ns: int) -> bytes:
    return encode_jpeg(np.full((HEIGHT, WIDTH, 3), stamp_ns % 256, np.uint8), JPEG_QUALITY)


def _write(path: Path, *, damaged: bool) -> None:
    with path.open("wb") as stream, McapWriter(stream, library="test") as writer:
        for i in range(N_IMAGES):
            stamp_ns = T0_NS + i
            writer.write(
                CAMERA_KEY, compressed_image(_image(stamp_ns), "jpeg", stamp_ns, "cam1_optical"), stamp_ns
            )
            bev = b"no image" if damaged and i == 1 else _image(stamp_ns)
            writer.write(BEV_KEY, compressed_image(bev, "jpeg", stamp_ns, "bev"), stamp_ns)
            log_ns = T0_NS - i if damaged else T0_NS + i  # decreasing when damaged
            writer.write(
                IMU_KEY, ImuOrientation(stamp_ns=stamp_ns, frame_id="tractor", source_address=1), log_ns
            )
        if damaged:
            writer.write_encoded(IMU_KEY, ImuOrientation, NOT_PROTOBUF, T0_NS + N_IMAGES)


def test_a_whole_recording_reads_back_without_problems(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    _write(path, damaged=False)
    result = check_recording(path)
    assert result.problems == []
    assert result.channels[CAMERA_KEY].schema == IMAGE_SCHEMA
    assert result.channels[CAMERA_KEY].image_sizes == {(WIDTH, HEIGHT)}
    assert result.channels[IMU_KEY].messages == N_IMAGES
    assert result.channels[IMU_KEY].image_sizes == set()
    assert result.channels[IMU_KEY].last_log_ns - result.channels[IMU_KEY].first_log_ns == N_IMAGES - 1


def test_problems_name_the_file_and_the_channel(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    _write(path, damaged=True)
    result = check_recording(path)
    assert result.channels[BEV_KEY].undecodable == 1 and result.channels[CAMERA_KEY].undecodable == 0
    assert result.channels[IMU_KEY].undecodable == 1
    assert result.channels[IMU_KEY].out_of_order == N_IMAGES - 1
    assert sorted(result.problems) == sorted(
        [
            f"{path}: {BEV_KEY}: 1 of {N_IMAGES} messages do not decode",
            f"{path}: {IMU_KEY}: 1 of {N_IMAGES + 1} messages do not decode",
            f"{path}: {IMU_KEY}: {N_IMAGES - 1} log times do not increase",
        ]
    )


def test_a_channel_without_a_schema_is_a_problem(tmp_path: Path) -> None:
    path = tmp_path / "raw.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="test")
        channel = writer.register_channel(
            topic="raw", message_encoding="application/octet-stream", schema_id=0
        )
        writer.add_message(channel, log_time=T0_NS, data=b"bytes", publish_time=T0_NS)
        writer.finish()
    assert check_recording(path).problems == [f"{path}: raw: no schema"]


def test_a_file_without_summary_or_not_mcap_is_an_mcap_file_error(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    _write(path, damaged=False)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(McapFileError, match=r"cut\.mcap: "):
        check_recording(cut)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(McapFileError, match=r"junk\.mcap: "):
        check_recording(junk)
    with pytest.raises(McapFileError, match=r"missing\.mcap: cannot read"):
        check_recording(tmp_path / "missing.mcap")


FUZZ_CASES = 45
FUZZ_SEED = 15


def test_a_damaged_recording_is_an_mcap_file_error_or_problems(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    _write(path, damaged=False)
    for i, (kind, data) in enumerate(fuzzed_inputs(path.read_bytes(), FUZZ_CASES, FUZZ_SEED)):
        damaged = tmp_path / f"damaged{i}.mcap"
        damaged.write_bytes(data)
        try:
            result = check_recording(damaged)
        except McapFileError as exc:
            assert str(exc).startswith(f"{damaged}: ") and "\n" not in str(exc), (kind, str(exc))
        else:  # a flip in a payload or an index: read back, or said what is wrong
            assert kind == "byte flips", kind
            assert all(line.startswith(f"{damaged}: ") for line in result.problems)
