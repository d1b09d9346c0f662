"""CanFrameBatch <-> python-can conversions, ImuOrientation fields, and IMU mounts from a vehicle file."""

from __future__ import annotations

import json
from pathlib import Path

import can
import numpy as np
import pytest
import yaml

from hitchview.adapters.can import BatchCounts, batch_from_messages, messages_from_batch
from hitchview.adapters.imu import orientation_from_sample
from hitchview.can import inputs
from hitchview.can.j1939 import (
    ANGLE_DEG_PER_BIT,
    PGN_VDS,
    AngularRates,
    ImuDecoder,
    ImuMount,
    StampedMessage,
    encode_identifier,
    imu_mounts,
)
from hitchview.config.vehicle import load_vehicle
from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import NS_PER_S
from hitchview.errors import CanInputError, ConfigError, HitchviewError
from hitchview.geometry.rotations import matrix_from_rpy_deg, rpy_deg_from_matrix
from hitchview.msgs import CanFrame, CanFrameBatch, ImuOrientation, decode, encode
from hitchview.sim.imu import frames_for_sample
from hitchview.testing import SIM_VEHICLE, run_command, write_candump

BUS = "can0"
T0_NS = 1_700_000_000_123_456_789  # deliberately not on whole microseconds
# Angles through a mounting rotation: 1/128-degree quantization of each J1939 angle, mixed by R.
MOUNTED_TOLERANCE_DEG = 2.0 * ANGLE_DEG_PER_BIT


def test_can_input_error_lives_in_errors() -> None:
    assert issubclass(CanInputError, HitchviewError)
    assert inputs.CanInputError is CanInputError


def _varied_messages() -> list[can.Message]:
    """Data, remote, error, 11-bit, CAN FD and other-channel frames, stamps not on whole microseconds."""
    sa = 0x80
    return [
        StampedMessage(
            stamp_ns=T0_NS,
            timestamp=T0_NS / NS_PER_S,
            arbitration_id=encode_identifier(PGN_VDS, sa),
            data=bytes(range(8)),
            channel=BUS,
        ),
        StampedMessage(
            stamp_ns=T0_NS + 1,
            timestamp=(T0_NS + 1) / NS_PER_S,
            arbitration_id=0x123,
            is_extended_id=False,
            data=b"\x01\x02",
            channel=BUS,
        ),
        StampedMessage(
            stamp_ns=T0_NS + 2,
            timestamp=(T0_NS + 2) / NS_PER_S,
            arbitration_id=0x18EAFF00,
            is_remote_frame=True,
            dlc=3,
            channel=BUS,
        ),
        StampedMessage(
            stamp_ns=T0_NS + 3,
            timestamp=(T0_NS + 3) / NS_PER_S,
            arbitration_id=0x20,
            is_error_frame=True,
            data=bytes([0, 4, 0, 0, 0, 0, 0, 0]),
            channel=BUS,
        ),
        StampedMessage(
            stamp_ns=T0_NS + 4,
            timestamp=(T0_NS + 4) / NS_PER_S,
            arbitration_id=0x1ABCDE,
            is_fd=True,
            data=bytes(range(64)),
            channel="can1",
        ),
    ]


def _fields(message: can.Message) -> tuple:
    return (
        message.stamp_ns if isinstance(message, StampedMessage) else None,
        message.arbitration_id,
        message.is_extended_id,
        bytes(message.data),
        message.dlc,
        message.is_error_frame,
        message.is_remote_frame,
        message.is_fd,
        message.channel,
    )


def test_round_trip_is_exact() -> None:
    sent = _varied_messages()
    batch = batch_from_messages(sent, BUS)
    assert batch.stamp_ns == T0_NS
    assert batch.frame_id == BUS
    assert [f.channel for f in batch.frames] == ["", "", "", "", "can1"]
    assert batch.frames[2].dlc == 3 and batch.frames[2].data == b""
    # Through the wire bytes and back: every field, stamps to the nanosecond.
    received = messages_from_batch(decode(CanFrameBatch, encode(batch)))
    assert [_fields(m) for m in received] == [_fields(m) for m in sent]
    assert batch_from_messages(received, BUS) == batch


def test_plain_python_can_messages_use_microsecond_stamps() -> None:
    message = can.Message(timestamp=1_700_000_000.123456, arbitration_id=0x18FEE880, data=b"\x00" * 8)
    batch = batch_from_messages([message], BUS)
    assert batch.frames[0].stamp_ns == 1_700_000_000_123_456_000
    (back,) = messages_from_batch(batch)
    assert back.timestamp == message.timestamp  # float seconds survive exactly as well


def test_batch_stamp_override_and_empty_batch() -> None:
    assert batch_from_messages([], BUS, stamp_ns=T0_NS).stamp_ns == T0_NS
    assert batch_from_messages([], BUS).stamp_ns > 0  # a keep-alive is stamped with "now"
    assert batch_from_messages(_varied_messages(), BUS, stamp_ns=T0_NS + 99).stamp_ns == T0_NS + 99


def test_unencodable_frames_are_left_out_and_counted() -> None:
    counts = BatchCounts()
    bad = [
        can.Message(timestamp=0.0, arbitration_id=0x100, is_extended_id=False),  # no receive time
        can.Message(timestamp=1.0, arbitration_id=0x800, is_extended_id=False),  # 12 bits, not 11
        can.Message(timestamp=1.0, arbitration_id=0x100, is_fd=True, data=bytes(65), check=False),
    ]
    batch = batch_from_messages([*bad, *_varied_messages()], BUS, counts=counts)
    assert counts.frames_unencodable == len(bad)
    assert len(batch.frames) == len(_varied_messages())
    encode(batch)  # always valid


@pytest.mark.parametrize(
    "frame",
    [
        CanFrame(stamp_ns=0, arbitration_id=1, data=b"\x00"),
        CanFrame(stamp_ns=T0_NS, arbitration_id=0x800, is_extended_id=False),
        CanFrame(stamp_ns=T0_NS, arbitration_id=1, is_extended_id=True, data=bytes(9)),
        CanFrame(stamp_ns=T0_NS, arbitration_id=1, is_extended_id=True, data=bytes(65), is_fd=True),
        CanFrame(stamp_ns=T0_NS, arbitration_id=1, is_extended_id=True, is_remote_frame=True, data=b"\x01"),
        CanFrame(stamp_ns=T0_NS, arbitration_id=1, is_extended_id=True, is_remote_frame=True, is_fd=True),
        CanFrame(stamp_ns=T0_NS, arbitration_id=1, is_extended_id=True, is_remote_frame=True, dlc=9),
    ],
    ids=[
        "no-stamp",
        "11-bit-overflow",
        "9-bytes-classic",
        "65-bytes-fd",
        "remote-data",
        "remote-fd",
        "remote-dlc",
    ],
)
def test_malformed_frames_are_counted_not_raised(frame: CanFrame) -> None:
    good = CanFrame(stamp_ns=T0_NS, arbitration_id=0x18FEE880, is_extended_id=True, data=bytes(8))
    batch = CanFrameBatch(stamp_ns=T0_NS, frame_id=BUS, frames=[frame, good])
    counts = BatchCounts()
    messages = messages_from_batch(batch, counts)
    assert counts.frames_malformed == 1
    assert [m.arbitration_id for m in messages] == [good.arbitration_id]


def test_decoder_keeps_exact_stamp_of_stamped_messages() -> None:
    sample = ImuSample(T0_NS, "tractor", 0x80, 1.0, 2.0, 30.0)
    frames = [
        StampedMessage(
            stamp_ns=T0_NS,
            timestamp=m.timestamp,
            arbitration_id=m.arbitration_id,
            data=m.data,
        )
        for m in frames_for_sample(sample)
    ]
    (decoded,) = ImuDecoder({0x80: ImuMount("tractor")}).samples(frames)
    assert decoded.stamp_ns == T0_NS


def test_orientation_fields_and_valid_mask() -> None:
    sample = ImuSample(T0_NS, "trailer", 0x81, 1.0, -2.0, 170.0)
    msg = orientation_from_sample(sample, ImuMount("trailer"))
    assert (msg.stamp_ns, msg.frame_id, msg.source_address) == (T0_NS, "trailer", 0x81)
    assert (msg.roll_deg, msg.pitch_deg, msg.yaw_deg) == (1.0, -2.0, 170.0)
    rpy = ImuOrientation.VALID_ROLL | ImuOrientation.VALID_PITCH | ImuOrientation.VALID_YAW
    assert msg.valid_mask == rpy
    # ARI in J670 axes (x fwd, y right, z down): FLU negates y and z; a missing axis stays invalid.
    rates = AngularRates(T0_NS, roll_rate_deg_s=1.5, pitch_rate_deg_s=None, yaw_rate_deg_s=4.0)
    msg = orientation_from_sample(sample, ImuMount("trailer"), rates)
    assert (msg.rate_x_deg_s, msg.rate_y_deg_s, msg.rate_z_deg_s) == (1.5, 0.0, -4.0)
    assert msg.valid_mask == rpy | ImuOrientation.VALID_RATE_X | ImuOrientation.VALID_RATE_Z
    # A rotated mount mixes the axes: with one missing, none is valid.
    mount = ImuMount.from_rpy_deg("trailer", (0.0, 0.0, 90.0))
    assert orientation_from_sample(sample, mount, rates).valid_mask == rpy
    full = AngularRates(T0_NS, roll_rate_deg_s=1.0, pitch_rate_deg_s=0.0, yaw_rate_deg_s=0.0)
    msg = orientation_from_sample(sample, mount, full)
    # IMU x (roll rate 1 deg/s) points along body +y for a 90-degree yaw mount.
    np.testing.assert_allclose(
        (msg.rate_x_deg_s, msg.rate_y_deg_s, msg.rate_z_deg_s), (0.0, 1.0, 0.0), atol=1e-12
    )
    assert (
        msg.valid_mask
        == rpy | ImuOrientation.VALID_RATE_X | ImuOrientation.VALID_RATE_Y | ImuOrientation.VALID_RATE_Z
    )


# ---- IMU mounts from the vehicle file -----------------------------------------------------------------
MOUNT_RPY_DEG = (4.0, -3.0, 90.0)  # the trailer IMU turned a quarter turn left, slightly tilted


def _mounted_vehicle(tmp_path: Path) -> Path:
    data = yaml.safe_load(SIM_VEHICLE.read_text())
    data["imus"][1]["mounting_rpy_deg"] = list(MOUNT_RPY_DEG)
    path = tmp_path / "mounted.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _body_and_imu_samples() -> list[tuple[tuple[float, float, float], ImuSample]]:
    """(true body rpy, what the mounted trailer IMU reports) for a few orientations."""
    R_body_from_imu = matrix_from_rpy_deg(*MOUNT_RPY_DEG)
    out = []
    for i, body_rpy in enumerate([(2.0, -5.0, 30.0), (-8.0, 3.0, -120.0), (0.5, 10.0, 179.0)]):
        imu_rpy = rpy_deg_from_matrix(matrix_from_rpy_deg(*body_rpy) @ R_body_from_imu)
        out.append((body_rpy, ImuSample(T0_NS + i * 50_000_000, "trailer", 0x81, *imu_rpy)))
    return out


def _angle_diff_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


def test_imu_mounts_apply_the_vehicle_rotation(tmp_path: Path) -> None:
    mounts = imu_mounts(load_vehicle(_mounted_vehicle(tmp_path)))
    assert set(mounts) == {0x80, 0x81}
    assert mounts[0x80].body == "tractor" and mounts[0x80].is_identity
    np.testing.assert_allclose(mounts[0x81].R_body_from_imu, matrix_from_rpy_deg(*MOUNT_RPY_DEG))
    decoder = ImuDecoder(mounts)
    cases = _body_and_imu_samples()
    decoded = list(decoder.samples(f for _, s in cases for f in frames_for_sample(s)))
    assert len(decoded) == len(cases)
    for (body_rpy, _), got in zip(cases, decoded, strict=True):
        assert got.frame_id == "trailer"
        assert abs(got.roll_deg - body_rpy[0]) <= MOUNTED_TOLERANCE_DEG
        assert abs(got.pitch_deg - body_rpy[1]) <= MOUNTED_TOLERANCE_DEG
        assert abs(_angle_diff_deg(got.yaw_deg, body_rpy[2])) <= MOUNTED_TOLERANCE_DEG


def test_imu_mounts_needs_imus(tmp_path: Path) -> None:
    data = yaml.safe_load(SIM_VEHICLE.read_text())
    data["imus"] = []
    path = tmp_path / "no-imus.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="imus"):
        imu_mounts(load_vehicle(path))


def test_decode_command_with_vehicle_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "mounted.log"
    cases = _body_and_imu_samples()
    write_candump(log, [f for _, s in cases for f in frames_for_sample(s, vds2_delay_ns=2_000_000)], BUS)
    vehicle = _mounted_vehicle(tmp_path)
    assert run_command(["can", "decode", str(log), "--vehicle", str(vehicle), "--json"]) == 0
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(records) == len(cases)
    for (body_rpy, _), got in zip(cases, records, strict=True):
        assert got["frame"] == "trailer"
        assert abs(got["roll_deg"] - body_rpy[0]) <= MOUNTED_TOLERANCE_DEG
        assert abs(got["pitch_deg"] - body_rpy[1]) <= MOUNTED_TOLERANCE_DEG
        assert abs(_angle_diff_deg(got["yaw_deg"], body_rpy[2])) <= MOUNTED_TOLERANCE_DEG
    # The same log decoded with --imu (identity mount) reports the IMU's own, different angles.
    assert run_command(["can", "decode", str(log), "--imu", "trailer=0x81", "--json"]) == 0
    unmounted = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert abs(_angle_diff_deg(unmounted[0]["yaw_deg"], cases[0][0][2])) > 45.0


@pytest.mark.parametrize("extra", [[], ["--imu", "tractor=0x80", "--vehicle", str(SIM_VEHICLE)]])
def test_decode_needs_exactly_one_of_imu_and_vehicle(tmp_path: Path, extra: list[str]) -> None:
    log = tmp_path / "empty.log"
    log.write_text("")
    with pytest.raises(ConfigError, match=r"--imu.*--vehicle|--vehicle.*--imu"):
        run_command(["can", "decode", str(log), *extra])
