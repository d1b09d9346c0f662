"""Decoding camera images at a requested scale; JPEG and PNG encoding."""

from __future__ import annotations

import numpy as np
import pytest

from hitchview.adapters.images import DECODE_SCALES, decode_image, encode_jpeg, encode_png, scaled_size

WIDTH, HEIGHT = 160, 96
JPEG_QUALITY = 90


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
