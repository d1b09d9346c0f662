"""`bench recorder`'s measurement runs for every compression and reports its figures (no timing asserted)."""

from __future__ import annotations

import random
from pathlib import Path
from typing import get_args

from hitchview.benchmarks.recorder import measure
from hitchview.recording.mcap_writer import Compression
from hitchview.transport import keys

PAYLOAD_BYTES = 20_000
FPS = 15.0


def test_measure_every_compression(tmp_path: Path) -> None:
    rng = random.Random(15)
    # Random bytes stand in for JPEG (they do not compress either); a second of distinct frames.
    frames = [
        [(keys.camera_image("v", f"cam{c}"), rng.randbytes(PAYLOAD_BYTES)) for c in (1, 2)]
        for _ in range(round(FPS))
    ]
    for compression in get_args(Compression):
        figures = measure(frames, FPS, 1.0, compression, tmp_path)
        assert figures["payload_mb"] == round(2 * FPS * PAYLOAD_BYTES / 1e6, 1)
        assert 0.99 < figures["file_over_payload"] < 1.05
        assert figures["cpu_ms_per_mb"] >= 0.0
    assert list(tmp_path.iterdir()) == []  # the files are removed
