"""python-can sources: the in-process virtual bus and log files (written with python-can's writers)."""

from __future__ import annotations

import threading
from pathlib import Path

import can
import pytest

from hitchview.can.inputs import CanInputError, bus_messages, log_messages, open_bus
from hitchview.can.j1939 import (
    PGN_VDS,
    PGN_VDS2,
    ImuDecoder,
    ImuMount,
    encode_identifier,
    encode_vds,
    encode_vds2,
    j1939_from_flu,
)
from hitchview.testing import fuzzed_inputs

SA = 0x80
T0_S = 1_700_000_000.0


def _imu_messages(n: int) -> list[can.Message]:
    messages = []
    for i in range(n):
        bearing, pitch_j, roll_j = j1939_from_flu(0.5, -1.0, float(i))
        t = T0_S + 0.05 * i
        messages.append(
            can.Message(
                timestamp=t, arbitration_id=encode_identifier(PGN_VDS, SA), data=encode_vds(bearing, pitch_j)
            )
        )
        messages.append(
            can.Message(
                timestamp=t + 0.002, arbitration_id=encode_identifier(PGN_VDS2, SA), data=encode_vds2(roll_j)
            )
        )
    return messages


def test_virtual_bus_to_samples() -> None:
    channel = "hitchview-test-inputs"
    with open_bus("virtual", channel) as rx, can.Bus(interface="virtual", channel=channel) as tx:
        sent = _imu_messages(5)
        for message in sent:
            tx.send(message)
        frames = list(bus_messages(rx, max_messages=len(sent), idle_timeout_s=1.0))
    assert len(frames) == len(sent)
    decoder = ImuDecoder({SA: ImuMount("tractor")})
    samples = list(decoder.samples(frames))
    assert [round(s.yaw_deg) for s in samples] == [0, 1, 2, 3, 4]


def test_bus_messages_stops_on_event_and_idle() -> None:
    with open_bus("virtual", "hitchview-test-idle") as rx:
        assert list(bus_messages(rx, idle_timeout_s=0.2)) == []
        stop = threading.Event()
        stop.set()
        assert list(bus_messages(rx, stop=stop)) == []


def test_open_bus_error_names_interface() -> None:
    with pytest.raises(CanInputError, match="no-such-interface"):
        open_bus("no-such-interface", "x")


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_log_formats_round_trip(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"imu{suffix}"
    sent = _imu_messages(4)
    with can.Logger(str(path)) as writer:
        for message in sent:
            writer.on_message_received(message)
    frames = list(log_messages(path))
    assert [f.arbitration_id for f in frames] == [m.arbitration_id for m in sent]
    decoder = ImuDecoder({SA: ImuMount("tractor")})
    samples = list(decoder.samples(frames))
    assert len(samples) == 4
    if suffix != ".asc":  # .asc stores times relative to its header
        assert samples[0].stamp_ns == pytest.approx((T0_S + 0.002) * 1e9, abs=2e3)


def test_realtime_replay_keeps_frames_and_stamps(tmp_path: Path) -> None:
    path = tmp_path / "imu.log"
    sent = _imu_messages(2)  # spans 0.052 s
    with can.Logger(str(path)) as writer:
        for message in sent:
            writer.on_message_received(message)
    frames = list(log_messages(path, realtime=True))
    assert [f.timestamp for f in frames] == pytest.approx([m.timestamp for m in sent], abs=1e-6)


# --- damaged logs: a CanInputError naming the file, never another exception ----------------------------

FUZZ_CASES = 30
FUZZ_SEED = 15


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".log.gz", ".trc", ".csv", ".db"])
def test_damaged_logs_are_a_can_input_error_naming_the_file(tmp_path: Path, suffix: str) -> None:
    valid_path = tmp_path / f"valid{suffix}"
    with can.Logger(str(valid_path)) as writer:
        for message in _imu_messages(20):
            writer.on_message_received(message)
    for i, (kind, data) in enumerate(fuzzed_inputs(valid_path.read_bytes(), FUZZ_CASES, FUZZ_SEED)):
        path = tmp_path / f"case{i}{suffix}"
        path.write_bytes(data)
        try:
            frames = list(log_messages(path))
        except CanInputError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc), (kind, str(exc))
        else:  # a cut or flipped text log can still hold frames: then they are frames
            assert kind != "random bytes" or suffix not in (".blf", ".log.gz", ".db"), kind
            assert all(isinstance(frame, can.Message) for frame in frames)
