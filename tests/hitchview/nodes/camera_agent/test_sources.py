"""The camera agent's file sources given damaged files: an image that does not decode is a
MalformedFrameError naming it (the folder goes on), a video that does not open a SourceLostError."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from hitchview.adapters.images import encode_jpeg, encode_png
from hitchview.nodes.camera_agent.sources import (
    FolderSource,
    MalformedFrameError,
    SourceLostError,
    Timeouts,
    VideoFileSource,
    open_source,
)
from hitchview.testing import fuzzed_inputs

CAMERA = "cam1"
WIDTH, HEIGHT = 64, 48
JPEG_QUALITY = 90
# Fast enough that pacing does not slow the test.
FPS = 1000.0
TIMEOUTS = Timeouts(open_s=1.0, read_s=1.0)
FUZZ_CASES = 30
FUZZ_SEED = 15


@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_damaged_images_in_a_folder_are_malformed_frames_naming_the_file(tmp_path: Path, suffix: str) -> None:
    image = np.random.default_rng(FUZZ_SEED).integers(0, 256, (HEIGHT, WIDTH, 3), np.uint8)
    valid = encode_jpeg(image, JPEG_QUALITY) if suffix == ".jpg" else encode_png(image)
    cases = list(fuzzed_inputs(valid, FUZZ_CASES, FUZZ_SEED))
    for i, (_, data) in enumerate(cases):
        (tmp_path / f"{i:03d}{suffix}").write_bytes(data)
    reader = open_source(
        FolderSource(kind="folder", path=str(tmp_path), fps=FPS, loop=False), CAMERA, TIMEOUTS
    )
    stop = threading.Event()
    for i, (kind, _) in enumerate(cases):
        try:
            frame = reader.read(stop)
        except MalformedFrameError as exc:
            assert str(exc).startswith(str(tmp_path / f"{i:03d}{suffix}")) and "\n" not in str(exc), kind
        else:  # a flipped (or, for a JPEG, cut) file may still decode
            assert frame is not None and frame.image.dtype == np.uint8 and frame.image.shape[2] == 3, kind
    assert reader.read(stop) is None  # then the folder ends
    reader.close()


def test_a_video_file_of_random_bytes_is_a_source_lost_error_naming_it(tmp_path: Path) -> None:
    for i, (kind, data) in enumerate(fuzzed_inputs(b"\x00" * WIDTH, FUZZ_CASES, FUZZ_SEED)):
        if kind != "random bytes":
            continue
        path = tmp_path / f"damaged{i}.mp4"
        path.write_bytes(data)
        with pytest.raises(SourceLostError, match=f"{path}: not a video file"):
            open_source(VideoFileSource(kind="video", path=str(path)), CAMERA, TIMEOUTS)
