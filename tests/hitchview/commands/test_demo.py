"""`hitchview demo`: a simulated drive through J1939 decoding, fusion and the BEV, against truth."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader

# A short drive keeps the test quick: two seconds at two frames per second.
DURATION_S = "2"
FPS = "2"


def test_demo_pipeline_matches_ground_truth(tmp_path: Path) -> None:
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "hitchview.cli",
            "demo",
            "--out",
            str(tmp_path),
            "--duration",
            DURATION_S,
            "--fps",
            FPS,
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 5 and summary["frames_scored"] >= 4
    # The fused articulation (from the IMUs' J1939 frames alone) follows the true one.
    assert summary["articulation_error_deg_max"] < 1.0
    # The BEV covers the ground and puts the marks near the vehicle where they are.
    assert summary["bev_coverage_median"] > 0.9
    assert summary["mark_median_err_cm"] < 5.0
    assert list(tmp_path.glob("bev_*.png"))
    with (tmp_path / "drive.mcap").open("rb") as stream:
        topics = {channel.topic for _, channel, _ in make_reader(stream).iter_messages()}
    assert "hitchview/sim-tractor-trailer/camera/cam1/image" in topics
    assert "hitchview/sim-tractor-trailer/can/can0/frames" in topics
    assert "demo:" in result.stdout
