"""`hitchview can decode` on a candump log the test writes itself, with noise frames mixed in."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from hitchview.can.j1939 import (
    ANGLE_DEG_PER_BIT,
    PGN_ARI,
    PGN_VDS,
    PGN_VDS2,
    encode_identifier,
    encode_vds,
    encode_vds2,
    j1939_from_flu,
)
from hitchview.errors import HitchviewError
from hitchview.testing import assert_one_line_error, fuzzed_inputs, run_cli, run_command

TRACTOR_SA = 0x80
TRAILER_SA = 0x81
OTHER_SA = 0x82
T0_S = 1_700_000_000.0
N_CYCLES = 40
CYCLE_S = 0.05

# Damaged logs per format (the random-bytes ones: each must be an error).
FUZZ_CASES = 30
FUZZ_SEED = 15


def _line(stamp_s: float, arbitration_id: int, data: bytes) -> str:
    return f"({stamp_s:.6f}) can0 {arbitration_id:08X}#{data.hex().upper()}\n"


def _write_log(path: Path) -> tuple[list[dict], dict[str, int]]:
    """A candump -L log with IMU pairs and noise; returns the expected samples and frame counts."""
    rng = random.Random(3)
    lines: list[str] = []
    expected: list[dict] = []
    counts = {"decoded": 0, "ignored": 0, "rejected": 0}
    for i in range(N_CYCLES):
        t = T0_S + i * CYCLE_S
        for k, (body, sa) in enumerate((("tractor", TRACTOR_SA), ("trailer", TRAILER_SA))):
            roll, pitch, yaw = rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(-180, 180)
            bearing, pitch_j, roll_j = j1939_from_flu(roll, pitch, yaw)
            t_vds = t + 0.010 * k
            lines.append(_line(t_vds, encode_identifier(PGN_VDS, sa), encode_vds(bearing, pitch_j)))
            # Noise between the halves: another IMU-like node, another PGN, an 11-bit frame.
            lines.append(_line(t_vds + 0.001, encode_identifier(PGN_VDS, OTHER_SA), encode_vds(1.0, 2.0)))
            lines.append(_line(t_vds + 0.001, 0x0CF00400, bytes(8)))
            lines.append(f"({t_vds + 0.001:.6f}) can0 123#0102\n")
            counts["ignored"] += 3
            if i % 10 == 5:
                # Rejected: a not-available roll and a short VDS2 from the right IMU, before the good one.
                lines.append(
                    _line(t_vds + 0.0015, encode_identifier(PGN_VDS2, sa), b"\xff\xff" + b"\xff" * 6)
                )
                lines.append(_line(t_vds + 0.0016, encode_identifier(PGN_VDS2, sa), b"\x01"))
                counts["rejected"] += 2
            lines.append(_line(t_vds + 0.002, encode_identifier(PGN_VDS2, sa), encode_vds2(roll_j)))
            counts["decoded"] += 2
            expected.append(
                {"t": t_vds + 0.002, "frame": body, "roll_deg": roll, "pitch_deg": pitch, "yaw_deg": yaw}
            )
        # A VDS with a not-available bearing, and ARI with all rates N/A: rejected, no sample.
        lines.append(_line(t + 0.03, encode_identifier(PGN_VDS, TRACTOR_SA), b"\xff\xff" + bytes(6)))
        lines.append(_line(t + 0.03, encode_identifier(PGN_ARI, TRACTOR_SA, priority=3), b"\xff" * 8))
        counts["rejected"] += 2
    path.write_text("".join(lines))
    return expected, counts


def _angle_diff_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


def test_decode_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "imu.log"
    expected, counts = _write_log(log)
    argv = ["can", "decode", str(log), "--imu", "tractor=0x80", "--imu", "trailer=0x81", "--json"]
    assert run_command(argv) == 0
    captured = capsys.readouterr()
    records = [json.loads(line) for line in captured.out.splitlines()]
    assert len(records) == len(expected)
    for got, want in zip(records, expected, strict=True):
        assert got["frame"] == want["frame"]
        assert got["t"] == pytest.approx(want["t"], abs=1e-6)
        for key in ("roll_deg", "pitch_deg"):
            assert abs(got[key] - want[key]) <= ANGLE_DEG_PER_BIT
        assert abs(_angle_diff_deg(got["yaw_deg"], want["yaw_deg"])) <= ANGLE_DEG_PER_BIT
        assert -180.0 < got["yaw_deg"] <= 180.0
    summary = json.loads(captured.err.strip().splitlines()[-1])["summary"]
    assert summary["samples"] == len(expected)
    for key, value in counts.items():
        assert summary[key] == value, key


def test_decode_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "imu.log"
    expected, _ = _write_log(log)
    assert run_command(["can", "decode", str(log), "--imu", "trailer=129"]) == 0
    captured = capsys.readouterr()
    rows = captured.out.splitlines()
    assert rows[0].split() == ["t_s", "frame", "roll_deg", "pitch_deg", "yaw_deg"]
    assert len(rows) - 1 == sum(1 for e in expected if e["frame"] == "trailer")
    assert "decoded" in captured.err.splitlines()[-1]


@pytest.mark.parametrize(
    "imu_args",
    [[], ["dolly=0x80"], ["tractor"], ["tractor=zz"], ["tractor=0x1FF"], ["tractor=1", "trailer=1"]],
)
def test_bad_imu_argument(tmp_path: Path, imu_args: list[str]) -> None:
    log = tmp_path / "imu.log"
    _write_log(log)
    argv = ["can", "decode", str(log)]
    for value in imu_args:
        argv += ["--imu", value]
    with pytest.raises(HitchviewError, match="--imu"):
        run_command(argv)


def test_unreadable_file(tmp_path: Path) -> None:
    missing = tmp_path / "missing.log"
    with pytest.raises(HitchviewError, match=r"missing\.log"):
        run_command(["can", "decode", str(missing), "--imu", "tractor=0x80"])
    garbage = tmp_path / "garbage.log"
    garbage.write_text("this is not a candump line\n")
    with pytest.raises(HitchviewError, match=r"garbage\.log"):
        run_command(["can", "decode", str(garbage), "--imu", "tractor=0x80"])


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_damaged_log_is_one_error_line_without_traceback(tmp_path: Path, suffix: str) -> None:
    """`hitchview can decode` on random bytes (a random-bytes .blf once ended in a traceback)."""
    valid = tmp_path / "valid.log"
    _write_log(valid)
    for i, (kind, data) in enumerate(fuzzed_inputs(valid.read_bytes(), FUZZ_CASES, FUZZ_SEED)):
        if kind != "random bytes":  # a cut candump log is still one
            continue
        path = tmp_path / f"damaged{i}{suffix}"
        path.write_bytes(data)
        run = run_cli(["can", "decode", str(path), "--imu", "tractor=0x80"])
        assert_one_line_error(run, str(path))
