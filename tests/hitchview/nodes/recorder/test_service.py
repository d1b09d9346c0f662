"""The recorder in-process over a router on 127.0.0.1: what is published under the vehicle goes into
MCAP byte for byte, every channel with its schema, counts equal to what was published; a key outside
the layout without a known schema is dropped and counted; the file is finished when it stops."""

from __future__ import annotations

import collections
import logging
import random
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import zenoh
from google.protobuf.message import Message
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from hitchview.adapters.images import DEFAULT_JPEG_QUALITY, compressed_image, encode_jpeg
from hitchview.config.vehicle import load_vehicle
from hitchview.errors import ConfigError
from hitchview.msgs import (
    CameraCalibration,
    CanFrameBatch,
    CompressedImage,
    FrameTransforms,
    ImuOrientation,
    ServiceHealth,
    codec,
    encode,
)
from hitchview.nodes.recorder.service import RecorderService, RecorderSettings, output_path, part_path
from hitchview.recording.recover import recover, scan
from hitchview.service import load_settings, running_service
from hitchview.testing import SIM_VEHICLE, mounted_tmpfs
from hitchview.transport import Publisher, encoding_for, keys
from hitchview.transport.testing import lossless_publisher, lossless_put, wait_until

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
EXAMPLE = Path(__file__).resolve().parents[4] / "services" / "recorder" / "settings.example.yaml"
N_IMU = 30
N_CAN = 20
WAIT_S = 10.0


def test_records_what_was_published(
    router_endpoint: str, connect: Callable[[], zenoh.Session], examples: dict[str, Message], tmp_path: Path
) -> None:
    out = tmp_path / "rec.mcap"
    imu_key, can_key = keys.imu_orientation(VEHICLE, "tractor"), keys.can_frames(VEHICLE, "can0")
    # The test's keys and any one-chunk key of the vehicle (the scratch key below), not its health:
    # messages_written then counts only what the test sends, so the wait below means all of it.
    settings = RecorderSettings(
        vehicle=str(SIM_VEHICLE),
        router=router_endpoint,
        output=str(out),
        keys=[imu_key, can_key, f"hitchview/{VEHICLE}/*"],
    )
    session = connect()
    imu_msg = examples["hitchview.v1.ImuOrientation"]
    can_msg = examples["hitchview.v1.CanFrameBatch"]
    assert isinstance(imu_msg, ImuOrientation) and isinstance(can_msg, CanFrameBatch)
    with running_service(RecorderService, settings) as svc:
        imu = lossless_publisher(session, imu_key, ImuOrientation)
        can = lossless_publisher(session, can_key, CanFrameBatch)
        assert imu.wait_for_subscribers(WAIT_S) and can.wait_for_subscribers(WAIT_S)
        for i in range(N_IMU):
            imu_msg.stamp_ns += 1
            imu.put(imu_msg)
            if i < N_CAN:
                can.put(can_msg)
        # A key outside the layout with no schema: counted, not recorded. One outside the vehicle: not seen.
        lossless_put(session, f"hitchview/{VEHICLE}/scratch", b"hello", zenoh.Encoding.TEXT_PLAIN)
        lossless_put(session, imu_key.replace(VEHICLE, "other-vehicle"), encode(imu_msg))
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


def test_a_payload_that_does_not_decode_is_dropped_not_recorded(
    router_endpoint: str, connect: Callable[[], zenoh.Session], examples: dict[str, Message], tmp_path: Path
) -> None:
    out = tmp_path / "rec.mcap"
    imu_key = keys.imu_orientation(VEHICLE, "tractor")
    settings = RecorderSettings(
        vehicle=str(SIM_VEHICLE), router=router_endpoint, output=str(out), keys=[imu_key]
    )
    session = connect()
    good = examples["hitchview.v1.ImuOrientation"]
    assert isinstance(good, ImuOrientation)
    with (
        running_service(RecorderService, settings) as svc,
        lossless_publisher(session, imu_key, ImuOrientation) as imu,
    ):
        assert imu.wait_for_subscribers(WAIT_S)
        imu_encoding = encoding_for(ImuOrientation)  # the right schema, not its bytes
        lossless_put(session, imu_key, b"\xff\x00 not protobuf", imu_encoding)
        lossless_put(
            session, imu_key, encode(ImuOrientation(frame_id="tractor"), validate=False), imu_encoding
        )
        imu.put(good)  # no capture stamp above: protobuf, but not a well-formed ImuOrientation
        health = svc.ctx.health
        assert wait_until(lambda: health.counters()["messages_written"] == 1, WAIT_S)
        assert wait_until(lambda: health.counters()["malformed_dropped"] == 2, WAIT_S)
        # The recorder's own count goes up just before the health's: wait for that one too.
        assert wait_until(lambda: health.counters()["dropped_malformed"] == 2, WAIT_S)
    with out.open("rb") as stream:
        payloads = [m.data for _, _, m in make_reader(stream).iter_messages(topics=[imu_key])]
    assert payloads == [encode(good)]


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


# --- durability, splits, a full disk, Foxglove schemas ------------------------------------------------
T0_NS = 1_700_000_000_000_000_000
IMAGE_SIZE = (48, 64)  # height, width: small JPEGs keep the test quick
FLUSH_PERIOD_S = 0.3
N_IMAGES = 12
N_CALIBRATIONS = 3
# Random (incompressible, like JPEG) payload bytes per image in the split and full-disk tests.
NOISE_BYTES = 4_000
SPLIT_SIZE_MB = 0.02  # ~5 images per file
N_SPLIT = 30
TMPFS_SIZE = "2m"
FULL_CHUNK_BYTES = 64_000
FULL_WAIT_S = 30.0
# The free-space check's threshold on the 2 MB disk: stop with room for the last chunk and summary.
FULL_MIN_FREE_MB = 0.5


def _camera_image(stamp_ns: int, cam: str = "cam1") -> Message:
    image = np.zeros((*IMAGE_SIZE, 3), np.uint8)
    image[:, :, 1] = (stamp_ns // 1000) % 256  # a different image each time
    return compressed_image(encode_jpeg(image, DEFAULT_JPEG_QUALITY), "jpeg", stamp_ns, f"{cam}_optical")


def _noise_image(rng: random.Random, stamp_ns: int) -> CompressedImage:
    return compressed_image(rng.randbytes(NOISE_BYTES), "jpeg", stamp_ns, "cam1_optical")


def _stamps(path: Path, key: str) -> list[int]:
    """The capture stamps (ns) of the images on `key` in a finished file, in file order."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary() is not None, path
        return [
            codec.ns_from_timestamp(CompressedImage.FromString(m.data).timestamp)
            for _, _, m in reader.iter_messages(topics=[key], log_time_order=False)
        ]


def test_recording_reads_back_with_foxglove_schemas(
    router_endpoint: str, connect: Callable[[], zenoh.Session], examples: dict[str, Message], tmp_path: Path
) -> None:
    """Every channel has a schema; images (Foxglove CompressedImage) decode at their size through the
    file's own schema, calibrations and transforms are Foxglove's; log times increase per channel."""
    out = tmp_path / "rec.mcap"
    image_key, bev_key = keys.camera_image(VEHICLE, "cam1"), keys.bev_image(VEHICLE)
    calibration_key, tf_key = keys.camera_calibration(VEHICLE, "cam1"), keys.tf(VEHICLE)
    # These keys only (not the health): the counts below are exactly what the test sends.
    settings = RecorderSettings(
        vehicle=str(SIM_VEHICLE),
        router=router_endpoint,
        output=str(out),
        keys=[image_key, bev_key, calibration_key, tf_key],
    )
    session = connect()
    with running_service(RecorderService, settings) as svc:
        publishers: dict[str, Publisher[Any]] = {
            image_key: lossless_publisher(session, image_key, CompressedImage),
            bev_key: lossless_publisher(session, bev_key, CompressedImage),
            calibration_key: lossless_publisher(session, calibration_key, CameraCalibration),
            tf_key: lossless_publisher(session, tf_key, FrameTransforms),
        }
        assert all(p.wait_for_subscribers(WAIT_S) for p in publishers.values())
        for i in range(N_IMAGES):
            publishers[image_key].put(_camera_image(T0_NS + i))
            publishers[bev_key].put(_camera_image(T0_NS + i, "bev"))
            publishers[tf_key].put(examples["foxglove.FrameTransforms"])
            if i < N_CALIBRATIONS:
                publishers[calibration_key].put(examples["foxglove.CameraCalibration"])
        total = 3 * N_IMAGES + N_CALIBRATIONS
        assert wait_until(lambda: svc.ctx.health.counters()["messages_written"] >= total, WAIT_S)
    with out.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        schema_of = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        assert all(ch.schema_id in summary.schemas for ch in summary.channels.values())
        last_log_ns: dict[str, int] = {}
        sizes = set()
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert message.log_time > last_log_ns.get(channel.topic, 0), channel.topic
            last_log_ns[channel.topic] = message.log_time
            if schema_of[channel.topic] == "foxglove.CompressedImage":
                assert decoded.format == "jpeg"
                sizes.add(cv2.imdecode(np.frombuffer(decoded.data, np.uint8), cv2.IMREAD_COLOR).shape)
    assert schema_of[image_key] == schema_of[bev_key] == "foxglove.CompressedImage"
    assert schema_of[calibration_key] == "foxglove.CameraCalibration"
    assert schema_of[tf_key] == "foxglove.FrameTransforms"
    assert sizes == {(*IMAGE_SIZE, 3)}
    assert _stamps(out, image_key) == [T0_NS + i for i in range(N_IMAGES)]


def test_chunks_close_every_flush_period(
    router_endpoint: str, connect: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    """Without a stop and far below the chunk size, the messages reach the file within the flush
    period: a copy taken now (what a SIGKILL leaves) recovers every one of them."""
    out = tmp_path / "rec.mcap"
    key = keys.camera_image(VEHICLE, "cam1")
    settings = RecorderSettings(
        vehicle=str(SIM_VEHICLE),
        router=router_endpoint,
        output=str(out),
        keys=[key],
        flush_period_s=FLUSH_PERIOD_S,
    )
    with running_service(RecorderService, settings) as svc:
        images = lossless_publisher(connect(), key, CompressedImage)
        assert images.wait_for_subscribers(WAIT_S)
        for i in range(N_IMAGES):
            images.put(_camera_image(T0_NS + i))
        assert wait_until(lambda: svc.ctx.health.counters()["messages_durable"] == N_IMAGES, WAIT_S)
        killed = tmp_path / "as-killed.mcap"
        killed.write_bytes(out.read_bytes())
    result = scan(killed)
    assert not result.complete and result.message_count == N_IMAGES
    recover(killed, tmp_path / "fixed.mcap")
    assert _stamps(tmp_path / "fixed.mcap", key) == [T0_NS + i for i in range(N_IMAGES)]


@pytest.mark.parametrize("split", ["size", "duration"])
def test_files_split_by_size_or_duration(
    router_endpoint: str, connect: Callable[[], zenoh.Session], tmp_path: Path, split: str
) -> None:
    """Each file of the sequence is finished and valid; together they hold every message in order."""
    base = tmp_path / "rec.mcap"
    limits = {"split_size_mb": SPLIT_SIZE_MB} if split == "size" else {"split_duration_s": FLUSH_PERIOD_S}
    key = keys.camera_image(VEHICLE, "cam1")
    settings = RecorderSettings(
        vehicle=str(SIM_VEHICLE),
        router=router_endpoint,
        output=str(base),
        keys=[key],
        **limits,  # type: ignore[arg-type]
    )
    rng = random.Random(15)
    with running_service(RecorderService, settings) as svc:
        images = lossless_publisher(connect(), key, CompressedImage)
        assert images.wait_for_subscribers(WAIT_S)
        for i in range(N_SPLIT):
            images.put(_noise_image(rng, T0_NS + i))
            if split == "duration":
                time.sleep(FLUSH_PERIOD_S / 4)  # the files follow the receive time
        assert wait_until(lambda: svc.ctx.health.counters()["messages_written"] >= N_SPLIT, WAIT_S), (
            svc.ctx.health.counters()
        )
    paths = sorted(tmp_path.glob("rec-*.mcap"))
    assert len(paths) >= 3 and paths == [part_path(base, i) for i in range(len(paths))]
    assert not base.exists() and paths[0].name == "rec-0000.mcap"
    stamps: list[int] = []
    for path in paths:
        part = _stamps(path, key)
        assert part, path
        stamps += part
        if split == "size":  # a file closes at the first message past the size
            assert path.stat().st_size < SPLIT_SIZE_MB * 1e6 + 2 * NOISE_BYTES + 4096
    assert stamps == [T0_NS + i for i in range(N_SPLIT)]


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 2 MB tmpfs the test mounted (root only), unmounted afterwards."""
    mount_point = tmp_path / "disk"
    mount_point.mkdir()
    with mounted_tmpfs(mount_point, TMPFS_SIZE) as problem:
        if problem is not None:
            pytest.skip(problem)
        yield mount_point


@pytest.mark.parametrize("min_free_mb", [FULL_MIN_FREE_MB, 0.0], ids=["free-space-check", "write-fails"])
def test_a_full_disk_stops_the_recording_not_the_service(
    router_endpoint: str,
    connect: Callable[[], zenoh.Session],
    small_disk: Path,
    caplog: pytest.LogCaptureFixture,
    tmp_path: Path,
    min_free_mb: float,
) -> None:
    """On a full disk: ERROR health saying so, an error in the log, the file kept readable (its
    messages a prefix of what was sent), the service still running and counting what it drops.

    With the free-space check the file is finished before any write fails (summary and index,
    nothing lost); without it (0) a write fails with ENOSPC and the file is cut after its last
    complete record and finished in place."""
    out = small_disk / "rec.mcap"
    settings = RecorderSettings(
        vehicle=str(SIM_VEHICLE),
        router=router_endpoint,
        output=str(out),
        chunk_size_bytes=FULL_CHUNK_BYTES,
        flush_period_s=FLUSH_PERIOD_S,
        min_free_mb=min_free_mb,
    )
    key = keys.camera_image(VEHICLE, "cam1")
    rng = random.Random(15)
    sent = 0
    expected = "disk full" if min_free_mb > 0.0 else "No space left on device"
    with caplog.at_level(logging.ERROR), running_service(RecorderService, settings) as svc:
        images = lossless_publisher(connect(), key, CompressedImage)
        assert images.wait_for_subscribers(WAIT_S)

        def full() -> bool:
            nonlocal sent
            images.put(_noise_image(rng, T0_NS + sent))
            sent += 1
            return svc.ctx.health.counters()["stopped_by_error"] == 1

        assert wait_until(full, FULL_WAIT_S)
        report = svc.ctx.health.report()
        assert report.status == ServiceHealth.STATUS_ERROR
        assert expected in report.message and str(out) in report.message
        before = report.counters["dropped_after_error"]
        for _ in range(N_IMAGES):
            images.put(_noise_image(rng, T0_NS + sent))
            sent += 1
        assert wait_until(
            lambda: svc.ctx.health.counters()["dropped_after_error"] >= before + N_IMAGES, WAIT_S
        )
        assert svc.running  # no crash, no restart loop
        counters = svc.ctx.health.counters()
    assert any(expected in r.getMessage() for r in caplog.records)
    kept = scan(out)
    # What went into the file, less the open chunk that could not be written (and the health's).
    assert counters["messages_written"] - counters["messages_lost"] == kept.message_count
    if min_free_mb > 0.0:
        assert counters["messages_lost"] == 0 and kept.complete
        stamps = _stamps(out, key)  # finished: summary and index
    else:  # finished in place (a summary, or a footer only), or at worst cut: recover reads it all
        recover(out, tmp_path / "fixed.mcap")
        stamps = _stamps(tmp_path / "fixed.mcap", key)
    assert stamps == [T0_NS + i for i in range(len(stamps))] and len(stamps) > N_IMAGES
