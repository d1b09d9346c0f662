"""The camera agent's file sources given damaged files: an image that does not decode is a
MalformedFrameError naming it (the folder goes on), a video that does not open a SourceLostError."""

from __future__ import annotations

import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from hitchview.adapters.images import decode_image, encode_jpeg, encode_png, probe_image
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


@pytest.mark.parametrize("passthrough", [False, True])
@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_damaged_images_in_a_folder_are_malformed_frames_naming_the_file(
    tmp_path: Path, suffix: str, passthrough: bool
) -> None:
    image = np.random.default_rng(FUZZ_SEED).integers(0, 256, (HEIGHT, WIDTH, 3), np.uint8)
    valid = encode_jpeg(image, JPEG_QUALITY) if suffix == ".jpg" else encode_png(image)
    cases = list(fuzzed_inputs(valid, FUZZ_CASES, FUZZ_SEED))
    for i, (_, data) in enumerate(cases):
        (tmp_path / f"{i:03d}{suffix}").write_bytes(data)
    reader = open_source(
        FolderSource(kind="folder", path=str(tmp_path), fps=FPS, loop=False),
        CAMERA,
        TIMEOUTS,
        passthrough=passthrough,
    )
    stop = threading.Event()
    for i, (kind, data) in enumerate(cases):
        try:
            frame = reader.read(stop)
        except MalformedFrameError as exc:
            assert str(exc).startswith(str(tmp_path / f"{i:03d}{suffix}")) and "\n" not in str(exc), kind
        else:  # a flipped (or, for a JPEG, cut) file may decode, or (passed through) keep a whole header
            assert frame is not None, kind
            if frame.image is None:
                assert passthrough and suffix == ".jpg" and frame.jpeg == data, kind
                assert probe_image(data) == frame.size_px, kind
            else:
                assert frame.image.dtype == np.uint8 and frame.image.shape[2] == 3, kind
    assert reader.read(stop) is None  # then the folder ends
    reader.close()


def test_jpeg_files_of_a_folder_pass_through_as_their_own_bytes_and_others_are_decoded(
    tmp_path: Path,
) -> None:
    image = np.random.default_rng(FUZZ_SEED).integers(0, 256, (HEIGHT, WIDTH, 3), np.uint8)
    files = {
        "0.jpg": encode_jpeg(image, JPEG_QUALITY),
        "1.png": encode_png(image),
        "2.jpeg": encode_jpeg(image, 50),
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    for passthrough in (True, False):
        folder = FolderSource(kind="folder", path=str(tmp_path), fps=FPS, loop=False)
        reader = open_source(folder, CAMERA, TIMEOUTS, passthrough=passthrough)
        stop = threading.Event()
        frames = [reader.read(stop) for _ in files]
        assert reader.read(stop) is None
        for (name, data), frame in zip(files.items(), frames, strict=True):
            assert frame is not None and frame.size_px == (WIDTH, HEIGHT)
            if passthrough and name.endswith((".jpg", ".jpeg")):
                assert frame.jpeg == data and frame.image is None
            else:
                assert (
                    frame.jpeg is None and frame.image is not None and frame.image.shape == (HEIGHT, WIDTH, 3)
                )


def _write_video(path: Path, fourcc: str, frames: int) -> list[NDArray[np.uint8]]:
    rng = np.random.default_rng(FUZZ_SEED)
    images = [np.full((HEIGHT, WIDTH, 3), rng.integers(0, 256, 3), np.uint8) for _ in range(frames)]
    writer = cv2.VideoWriter(
        str(path), cv2.CAP_FFMPEG, cv2.VideoWriter.fourcc(*fourcc), 15.0, (WIDTH, HEIGHT)
    )
    assert writer.isOpened(), f"OpenCV cannot write {fourcc} here"
    for image in images:
        writer.write(image)
    writer.release()
    return images


@pytest.mark.parametrize(
    ("name", "fourcc", "passed"), [("clip.avi", "MJPG", True), ("clip.mp4", "mp4v", False)]
)
def test_an_mjpeg_video_passes_its_packets_through_and_another_codec_is_decoded(
    tmp_path: Path, name: str, fourcc: str, passed: bool
) -> None:
    path = tmp_path / name
    images = _write_video(path, fourcc, 3)
    reader = open_source(
        VideoFileSource(kind="video", path=str(path), fps=FPS, loop=False), CAMERA, TIMEOUTS, passthrough=True
    )
    stop = threading.Event()
    for written in images:
        frame = reader.read(stop)
        assert frame is not None and frame.size_px == (WIDTH, HEIGHT)
        assert (frame.jpeg is not None) is passed
        pixels = decode_image(frame.jpeg) if frame.jpeg is not None else frame.image
        assert pixels is not None and np.abs(pixels.astype(int) - written).mean() < 8  # the frame written
    assert reader.read(stop) is None
    reader.close()


def test_a_video_file_of_random_bytes_is_a_source_lost_error_naming_it(tmp_path: Path) -> None:
    for i, (kind, data) in enumerate(fuzzed_inputs(b"\x00" * WIDTH, FUZZ_CASES, FUZZ_SEED)):
        if kind != "random bytes":
            continue
        path = tmp_path / f"damaged{i}.mp4"
        path.write_bytes(data)
        with pytest.raises(SourceLostError, match=f"{path}: not a video file"):
            open_source(VideoFileSource(kind="video", path=str(path)), CAMERA, TIMEOUTS)
