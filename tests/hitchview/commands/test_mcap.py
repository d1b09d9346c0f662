"""`hitchview mcap info` and `hitchview mcap recover` as a user runs them: output, exit status, and one
line (no traceback) for a file that is not MCAP."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from hitchview import cli
from hitchview.msgs import ImuOrientation
from hitchview.recording.mcap_writer import McapWriter
from hitchview.transport import keys

REPO = Path(__file__).resolve().parents[3]
T0_NS = 1_700_000_000_000_000_000
N_MESSAGES = 300
CHUNK_SIZE_BYTES = 2_000
KEY = keys.imu_orientation("test", "tractor")
RUN_TIMEOUT_S = 60


def _truncated(tmp_path: Path) -> Path:
    path = tmp_path / "broken.mcap"
    with (
        path.open("wb") as stream,
        McapWriter(stream, library="t", chunk_size_bytes=CHUNK_SIZE_BYTES) as writer,
    ):
        for i in range(N_MESSAGES):
            writer.write(KEY, ImuOrientation(stamp_ns=T0_NS + i, frame_id="tractor"), log_time_ns=T0_NS + i)
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) // 2])
    return path


def test_info_and_recover(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    broken = _truncated(tmp_path)
    assert cli.main(["mcap", "info", str(broken)]) == 0
    out = capsys.readouterr().out
    assert "TRUNCATED" in out and KEY in out
    assert cli.main(["mcap", "info", str(broken), "--json"]) == 0
    described = json.loads(capsys.readouterr().out)
    assert described["truncated"] and 0 < described["messages"] < N_MESSAGES
    fixed = tmp_path / "fixed.mcap"
    assert cli.main(["mcap", "recover", str(broken), "-o", str(fixed)]) == 0
    assert f"{described['messages']} messages" in capsys.readouterr().out
    with fixed.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary() is not None
        assert sum(1 for _ in reader.iter_messages()) == described["messages"]
    assert cli.main(["mcap", "info", str(fixed)]) == 0
    assert "complete" in capsys.readouterr().out


def test_random_bytes_are_one_line(tmp_path: Path) -> None:
    noise = tmp_path / "noise.mcap"
    noise.write_bytes(os.urandom(4096))
    env = {**os.environ, "PYTHONPATH": str(REPO / "shared")}
    for argv in (["info", str(noise)], ["recover", str(noise), "-o", str(tmp_path / "out.mcap")]):
        result = subprocess.run(
            [sys.executable, "-m", "hitchview.cli", "mcap", *argv],
            capture_output=True,
            text=True,
            env=env,
            timeout=RUN_TIMEOUT_S,
            check=False,
        )
        assert result.returncode == 2
        assert result.stderr.strip().splitlines() == [
            f"hitchview: error: {noise}: not an MCAP file (no MCAP magic at its start)"
        ]
        assert "Traceback" not in result.stderr
    assert not (tmp_path / "out.mcap").exists()
