"""Decoding camera images at a requested scale; JPEG and PNG encoding; images <-> CompressedImage."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import pytest

from hitchview.adapters.images import (
    ImageFormat,
    compressed_image,
    decode_image,
    encode_compressed_image,
    encode_jpeg,
    encode_png,
    encoded_frame,
    image_from_compressed,
    probe_image,
    scaled_size,
)
from hitchview.core.vocabulary import DECODE_SCALES
from hitchview.errors import DecodeError
from hitchview.msgs import CompressedImage, decode, encode
from hitchview.testing import fuzzed_inputs

WIDTH, HEIGHT = 160, 96
JPEG_QUALITY = 90
# Mean absolute error (grey levels) of a smooth image through JPEG at the default quality.
JPEG_MEAN_ERROR_MAX = 3.0


def smooth_image() -> np.ndarray:
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH]
    image = np.stack([u * 255 // WIDTH, v * 255 // HEIGHT, (u + v) % 256], axis=-1)
    return image.astype(np.uint8)


@pytest.mark.parametrize("scale", DECODE_SCALES)
@pytest.mark.parametrize("encoding", ["jpeg", "png"])
def test_any_encoding_decodes_at_the_requested_scale(encoding: str, scale: int) -> None:
    image = smooth_image()
    data = encode_jpeg(image, JPEG_QUALITY) if encoding == "jpeg" else encode_png(image)
    decoded = decode_image(data, scale)
    assert decoded.dtype == np.uint8 and decoded.shape == (HEIGHT // scale, WIDTH // scale, 3)
    # The content is the image's, shrunk: compare with a box-filtered reference.
    reference = image.reshape(HEIGHT // scale, scale, WIDTH // scale, scale, 3).mean(axis=(1, 3))
    assert np.median(np.abs(decoded.astype(float) - reference)) <= 3.0


def test_png_round_trips_exactly_at_full_scale() -> None:
    image = smooth_image()
    assert np.array_equal(decode_image(encode_png(image)), image)


def test_scaled_size_rounds_up() -> None:
    assert scaled_size(1920, 1080, 8) == (240, 135)
    assert scaled_size(481, 479, 2) == (241, 240)


def test_bad_input_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="scale: expected one of"):
        decode_image(encode_png(smooth_image()), 3)
    with pytest.raises(ValueError, match="got none"):
        decode_image(b"")
    with pytest.raises(ValueError, match="no JPEG OpenCV can decode"):
        decode_image(b"\xff\xd8\xff" + b"\x00" * 20)
    with pytest.raises(ValueError, match="no image OpenCV can decode"):
        decode_image(b"not an image")
    with pytest.raises(ValueError, match="quality"):
        encode_jpeg(smooth_image(), 0)
    with pytest.raises(ValueError, match="uint8"):
        encode_png(np.zeros((4, 4), np.float32))


# --- foxglove.CompressedImage -----------------------------------------------------------------------
STAMP_NS = 1_700_000_000_123_456_789


@pytest.mark.parametrize("fmt", ["jpeg", "png"])
def test_compressed_image_round_trips_through_the_message_bytes(fmt: ImageFormat) -> None:
    image = smooth_image()
    msg = decode(CompressedImage, encode(encode_compressed_image(image, fmt, STAMP_NS, "cam1_optical")))
    assert (msg.format, msg.frame_id) == (fmt, "cam1_optical")
    stamp_ns, back = image_from_compressed(msg)
    assert stamp_ns == STAMP_NS
    assert back.shape == image.shape
    tolerance = 0 if fmt == "png" else JPEG_MEAN_ERROR_MAX
    assert np.abs(back.astype(np.int16) - image).mean() <= tolerance


@pytest.mark.parametrize("scale", [2, 4, 8])
def test_a_received_jpeg_decodes_at_the_requested_scale(scale: int) -> None:
    image = smooth_image()
    msg = encode_compressed_image(image, "jpeg", STAMP_NS, "cam1_optical")
    _, back = image_from_compressed(msg, scale)
    h, w = image.shape[:2]
    assert back.shape[:2] == scaled_size(w, h, scale)[::-1]


def test_bytes_that_are_no_image_are_a_decode_error_naming_the_frame() -> None:
    msg = compressed_image(b"\xff\xd8\xff not really", "jpeg", STAMP_NS, "cam4_optical")
    with pytest.raises(DecodeError, match="cam4_optical"):
        image_from_compressed(msg)


def test_png_keeps_an_alpha_channel() -> None:
    bgra = np.dstack([smooth_image(), np.full(smooth_image().shape[:2], 255, np.uint8)])
    decoded = cv2.imdecode(np.frombuffer(encode_png(bgra, compression=1), np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(decoded, bgra)


@pytest.mark.parametrize("grey", [False, True])
@pytest.mark.parametrize("encoding", ["jpeg", "png"])
def test_probe_reads_the_size_from_the_header_as_a_decode_would(encoding: str, grey: bool) -> None:
    image = smooth_image()[..., 0] if grey else smooth_image()
    data = encode_jpeg(image, JPEG_QUALITY) if encoding == "jpeg" else encode_png(image)
    assert probe_image(data) == (WIDTH, HEIGHT) == decode_image(data).shape[1::-1]
    # A progressive JPEG has its frame header under another marker (SOF2).
    if encoding == "jpeg":
        ok, progressive = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
        assert ok and probe_image(progressive.tobytes()) == (WIDTH, HEIGHT)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda jpeg, png: jpeg[: len(jpeg) // 2], r"JPEG of \d+ bytes without its end marker"),
        (lambda jpeg, png: png[: len(png) - 20], r"PNG of \d+ bytes without its IEND chunk"),
        (lambda jpeg, png: jpeg[:4] + b"\x00" * 100 + b"\xff\xd9", r"JPEG header broken at byte \d+"),
        (lambda jpeg, png: b"GIF89a" + bytes(100), r"neither JPEG nor PNG"),
        (lambda jpeg, png: b"", r"0 bytes are neither JPEG nor PNG"),
    ],
)
def test_probe_names_what_is_wrong_with_bytes_that_would_not_decode(
    make: Callable[[bytes, bytes], bytes], message: str
) -> None:
    jpeg, png = encode_jpeg(smooth_image(), JPEG_QUALITY), encode_png(smooth_image())
    data = make(jpeg, png)
    with pytest.raises(ValueError, match=message):
        probe_image(data)
    # What the probe refuses, a decode refuses too (the probe only answers sooner).
    with pytest.raises(ValueError):
        decode_image(data)


def test_probe_allows_padding_after_the_end_of_a_jpeg() -> None:
    jpeg = encode_jpeg(smooth_image(), JPEG_QUALITY)
    assert probe_image(jpeg + bytes(16)) == (WIDTH, HEIGHT)


# --- damaged image bytes: ValueError (DecodeError for a message), never another exception -------------

FUZZ_CASES = 45
FUZZ_SEED = 15


@pytest.mark.parametrize("encoding", ["jpeg", "png"])
def test_damaged_image_bytes_are_a_value_error_or_an_image(encoding: str) -> None:
    image = smooth_image()
    valid = encode_jpeg(image, JPEG_QUALITY) if encoding == "jpeg" else encode_png(image)
    for kind, data in fuzzed_inputs(valid, FUZZ_CASES, FUZZ_SEED):
        try:
            width, height = probe_image(data)
            assert width >= 0 and height >= 0, kind
        except ValueError as exc:
            assert str(exc).startswith("image data: "), (kind, str(exc))
        for scale, grey in ((1, False), (2, True)):
            try:
                decoded = decode_image(data, scale, grey=grey)
            except ValueError as exc:
                assert str(exc).startswith("image data: "), (kind, str(exc))
            else:  # a cut JPEG or flipped pixel data still decodes: to an image of some size
                assert decoded.dtype == np.uint8 and decoded.ndim == (2 if grey else 3), kind
        msg = CompressedImage(data=data, format=encoding, frame_id="cam1")
        try:
            image_from_compressed(msg)
        except DecodeError as exc:
            assert "'cam1'" in str(exc) and "\n" not in str(exc), (kind, str(exc))


def test_an_encoded_frame_is_checked_by_its_stamp_and_header_not_decoded() -> None:
    jpeg = encode_jpeg(smooth_image(), JPEG_QUALITY)
    frame = encoded_frame(compressed_image(jpeg, "jpeg", 5, "cam1"), WIDTH, HEIGHT, "cam1")
    assert (frame.stamp_ns, frame.data) == (5, jpeg)
    with pytest.raises(ValueError, match="no capture stamp"):
        encoded_frame(compressed_image(jpeg, "jpeg", 0, "cam1"), WIDTH, HEIGHT, "cam1")
    with pytest.raises(ValueError, match=rf"image of {WIDTH}x{HEIGHT} px: expected 64x48 px \(camera cam1\)"):
        encoded_frame(compressed_image(jpeg, "jpeg", 5, "cam1"), 64, 48, "cam1")
    with pytest.raises(ValueError, match="without its end marker"):
        encoded_frame(compressed_image(jpeg[:-100], "jpeg", 5, "cam1"), WIDTH, HEIGHT, "cam1")
