"""Camera images as bytes: decoding at a requested scale, encoding JPEG and PNG (pure functions).

JPEG decodes straight to 1/2, 1/4 or 1/8 of its size (libjpeg scales its DCT, cv2.IMREAD_REDUCED_*),
which costs less than a full decode; other formats are decoded in full and shrunk with INTER_AREA,
so any input gives the requested scale. A camera model for such an image is
`CameraModel.scaled(1 / scale)`.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

# Decode scales OpenCV can give a JPEG directly: the image's width and height divided by these.
DECODE_SCALES: tuple[int, ...] = (1, 2, 4, 8)
_REDUCED_FLAGS = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}
_JPEG_MAGIC = b"\xff\xd8\xff"
JPEG_QUALITY_MAX = 100


def is_jpeg(data: bytes) -> bool:
    """Whether the bytes start as a JPEG file does (SOI marker)."""
    return data[: len(_JPEG_MAGIC)] == _JPEG_MAGIC


def scaled_size(width: int, height: int, scale: int) -> tuple[int, int]:
    """(width, height) of an image decoded at 1/scale: rounded up, as libjpeg's reduced decode does."""
    return -(-width // scale), -(-height // scale)


def decode_image(data: bytes, scale: int = 1) -> NDArray[np.uint8]:
    """(h, w, 3) uint8 BGR of encoded image bytes, decoded at 1/scale of their width and height.

    scale: one of DECODE_SCALES. Raises ValueError on any other scale and on bytes that are no
    image OpenCV can decode.
    """
    if scale not in DECODE_SCALES:
        raise ValueError(f"scale: expected one of {DECODE_SCALES}, got {scale!r}")
    if not data:
        raise ValueError("image data: expected encoded image bytes (JPEG, PNG, ...), got none")
    buffer = np.frombuffer(data, np.uint8)
    jpeg = is_jpeg(data)
    image = cv2.imdecode(buffer, _REDUCED_FLAGS[scale] if jpeg else cv2.IMREAD_COLOR)
    if image is None:
        kind = "JPEG" if jpeg else "image"
        raise ValueError(f"image data: {len(data)} bytes are no {kind} OpenCV can decode")
    if not jpeg and scale > 1:
        h, w = image.shape[:2]
        image = cv2.resize(image, scaled_size(w, h, scale), interpolation=cv2.INTER_AREA)
    return image


def encode_jpeg(image: NDArray[np.uint8], quality: int) -> bytes:
    """JPEG bytes of a (h, w, 3) BGR or (h, w) grey uint8 image at `quality` (1..100)."""
    if not 1 <= quality <= JPEG_QUALITY_MAX:
        raise ValueError(f"quality: expected 1..{JPEG_QUALITY_MAX}, got {quality!r}")
    return _encode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])


def encode_png(image: NDArray[np.uint8]) -> bytes:
    """PNG bytes of a (h, w, 3) BGR or (h, w) grey uint8 image (lossless)."""
    return _encode(".png", image, [])


def _encode(ext: str, image: NDArray[np.uint8], params: list[int]) -> bytes:
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(f"image: expected (h, w) or (h, w, 3) uint8, got {image.shape} {image.dtype}")
    ok, encoded = cv2.imencode(ext, image, params)
    if not ok:
        raise ValueError(f"image: OpenCV could not encode a {image.shape} image as {ext}")
    return encoded.tobytes()
