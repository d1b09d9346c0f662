"""Camera images <-> bytes and `foxglove.CompressedImage`: decoding at a requested scale, JPEG and PNG.

JPEG decodes straight to 1/2, 1/4 or 1/8 of its size (libjpeg scales its DCT, cv2.IMREAD_REDUCED_*),
which costs less than a full decode; other formats are decoded in full and shrunk with INTER_AREA,
so any input gives the requested scale. A camera model for such an image is
`CameraModel.scaled(1 / scale)`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.core.vocabulary import DECODE_SCALES
from hitchview.errors import DecodeError
from hitchview.msgs import CompressedImage, ns_from_timestamp, timestamp_from_ns

__all__ = [
    "DEFAULT_JPEG_QUALITY",
    "IMAGE_FORMATS",
    "EncodedFrame",
    "ImageFormat",
    "compressed_image",
    "decode_image",
    "encode_compressed_image",
    "encode_jpeg",
    "encode_png",
    "encoded_frame",
    "image_from_compressed",
    "is_jpeg",
    "probe_image",
    "scaled_size",
]

_REDUCED_FLAGS = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}
_REDUCED_GREY_FLAGS = {
    1: cv2.IMREAD_GRAYSCALE,
    2: cv2.IMREAD_REDUCED_GRAYSCALE_2,
    4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
    8: cv2.IMREAD_REDUCED_GRAYSCALE_8,
}
_JPEG_MAGIC = b"\xff\xd8\xff"
JPEG_QUALITY_MAX = 100
# What camera agents and the simulator send: a 1080p frame of about 200-800 kB.
DEFAULT_JPEG_QUALITY: Final = 90
# `foxglove.CompressedImage.format` values this project writes and reads.
ImageFormat = Literal["jpeg", "png"]
IMAGE_FORMATS: Final[tuple[ImageFormat, ...]] = ("jpeg", "png")
# Channels an encoder takes: grey, BGR, or BGRA (the simulator's truth BEV carries its ground mask).
_ENCODABLE_CHANNELS = (1, 3, 4)


def is_jpeg(data: bytes) -> bool:
    """Whether the bytes start as a JPEG file does (SOI marker)."""
    return data[: len(_JPEG_MAGIC)] == _JPEG_MAGIC


def scaled_size(width: int, height: int, scale: int) -> tuple[int, int]:
    """(width, height) of an image decoded at 1/scale: rounded up, as libjpeg's reduced decode does."""
    return -(-width // scale), -(-height // scale)


# JPEG markers (ITU T.81 B.1.1): start and end of image, start of scan, and the start-of-frame
# markers that carry the size (C0-CF but DHT C4, JPG C8 and DAC CC); markers without a length.
_JPEG_EOI = b"\xff\xd9"
_JPEG_SOS = 0xDA
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_NO_LENGTH = frozenset(range(0xD0, 0xD8)) | {0x01}
# Some encoders pad a frame after its end-of-image marker; the marker is looked for this far back.
_JPEG_EOI_TAIL_BYTES = 64
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND"
_PNG_IHDR_END = 24  # magic 8, length 4, "IHDR" 4, width 4, height 4


def probe_image(data: bytes) -> tuple[int, int]:
    """(width, height) px of JPEG or PNG bytes from their headers, without decoding the pixels.

    Checks what a decode would otherwise find late and at full cost: the format, the size, and that
    the data is whole (a JPEG's end-of-image marker, a PNG's IEND chunk). A consumer that decodes
    only some of the frames it receives (the newest, at its own rate) probes each on arrival so that
    malformed input is counted when it comes. ValueError naming what is wrong.
    """
    if data[: len(_JPEG_MAGIC)] == _JPEG_MAGIC:
        return _probe_jpeg(data)
    if data[: len(_PNG_MAGIC)] == _PNG_MAGIC:
        if len(data) < _PNG_IHDR_END or data[12:16] != b"IHDR":
            raise ValueError(f"image data: PNG of {len(data)} bytes without its IHDR header")
        if _PNG_IEND not in data[-_JPEG_EOI_TAIL_BYTES:]:
            raise ValueError(f"image data: PNG of {len(data)} bytes without its IEND chunk (truncated?)")
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    raise ValueError(f"image data: {len(data)} bytes are neither JPEG nor PNG")


def _probe_jpeg(data: bytes) -> tuple[int, int]:
    if _JPEG_EOI not in data[-_JPEG_EOI_TAIL_BYTES:]:
        raise ValueError(f"image data: JPEG of {len(data)} bytes without its end marker (truncated?)")
    at = 2  # after SOI
    while at + 4 <= len(data):
        if data[at] != 0xFF:
            raise ValueError(f"image data: JPEG header broken at byte {at} (expected a marker)")
        marker = data[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
            continue
        if marker in _JPEG_NO_LENGTH:
            at += 2
            continue
        length = int.from_bytes(data[at + 2 : at + 4], "big")
        if marker in _JPEG_SOF:
            if at + 9 > len(data):
                break
            height = int.from_bytes(data[at + 5 : at + 7], "big")
            width = int.from_bytes(data[at + 7 : at + 9], "big")
            return width, height
        if marker == _JPEG_SOS:
            break
        at += 2 + length
    raise ValueError(f"image data: JPEG of {len(data)} bytes without a frame header (SOF)")


def decode_image(data: bytes, scale: int = 1, *, grey: bool = False) -> NDArray[np.uint8]:
    """(h, w, 3) uint8 BGR of encoded image bytes, decoded at 1/scale of their width and height.

    scale: one of DECODE_SCALES. grey: decode to (h, w) grey instead (libjpeg skips the chroma).
    Raises ValueError on any other scale and on bytes that are no image OpenCV can decode.
    """
    if scale not in DECODE_SCALES:
        raise ValueError(f"scale: expected one of {DECODE_SCALES}, got {scale!r}")
    if not data:
        raise ValueError("image data: expected encoded image bytes (JPEG, PNG, ...), got none")
    buffer = np.frombuffer(data, np.uint8)
    jpeg = is_jpeg(data)
    flags = _REDUCED_GREY_FLAGS if grey else _REDUCED_FLAGS
    image = cv2.imdecode(buffer, flags[scale] if jpeg else flags[1])
    if image is None:
        kind = "JPEG" if jpeg else "image"
        raise ValueError(f"image data: {len(data)} bytes are no {kind} OpenCV can decode")
    if not jpeg and scale > 1:
        h, w = image.shape[:2]
        image = cv2.resize(image, scaled_size(w, h, scale), interpolation=cv2.INTER_AREA)
    # OpenCV's stubs type its results as MatLike; an 8-bit decode is uint8.
    return cast(NDArray[np.uint8], image)


def encode_jpeg(image: NDArray[np.uint8], quality: int) -> bytes:
    """JPEG bytes of a (h, w, 3) BGR or (h, w) grey uint8 image at `quality` (1..100)."""
    if not 1 <= quality <= JPEG_QUALITY_MAX:
        raise ValueError(f"quality: expected 1..{JPEG_QUALITY_MAX}, got {quality!r}")
    return _encode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])


def encode_png(image: NDArray[np.uint8], compression: int | None = None) -> bytes:
    """PNG bytes of a (h, w, 3) BGR, (h, w, 4) BGRA or (h, w) grey uint8 image (lossless).

    compression: zlib level 0..9 (None: OpenCV's default); low levels for large images sent often.
    """
    params = [] if compression is None else [cv2.IMWRITE_PNG_COMPRESSION, int(compression)]
    return _encode(".png", image, params)


def _encode(ext: str, image: NDArray[np.uint8], params: list[int]) -> bytes:
    channels = 1 if image.ndim == 2 else image.shape[-1] if image.ndim == 3 else 0
    if image.dtype != np.uint8 or channels not in _ENCODABLE_CHANNELS:
        raise ValueError(f"image: expected (h, w) or (h, w, 3 or 4) uint8, got {image.shape} {image.dtype}")
    ok, encoded = cv2.imencode(ext, image, params)
    if not ok:
        raise ValueError(f"image: OpenCV could not encode a {image.shape} image as {ext}")
    return encoded.tobytes()


# --- foxglove.CompressedImage -------------------------------------------------------------------------
def compressed_image(data: bytes, fmt: ImageFormat, stamp_ns: int, frame_id: str) -> CompressedImage:
    """`foxglove.CompressedImage` of encoded bytes (e.g. a camera's own JPEG), stamped at capture."""
    msg = CompressedImage(frame_id=frame_id, data=data, format=fmt)
    msg.timestamp.CopyFrom(timestamp_from_ns(stamp_ns))
    return msg


def encode_compressed_image(
    image: NDArray[np.uint8],
    fmt: ImageFormat,
    stamp_ns: int,
    frame_id: str,
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
) -> CompressedImage:
    """`foxglove.CompressedImage` of a BGR (or grey) image, encoded as `fmt`."""
    data = encode_jpeg(image, jpeg_quality) if fmt == "jpeg" else encode_png(image)
    return compressed_image(data, fmt, stamp_ns, frame_id)


@dataclass(frozen=True, slots=True)
class EncodedFrame:
    """A received camera frame as it came (encoded, its header checked) and its capture stamp."""

    stamp_ns: int
    data: bytes


def encoded_frame(msg: CompressedImage, width: int, height: int, camera_id: str) -> EncodedFrame:
    """The frame of a received image, not decoded: for a consumer that decodes only the frames it
    uses. ValueError when it has no capture stamp or its header is no whole JPEG or PNG of
    width x height px (`probe_image`); pixels that do not decode are found when it is decoded."""
    stamp_ns = ns_from_timestamp(msg.timestamp)
    if stamp_ns <= 0:
        raise ValueError("no capture stamp")
    got_width, got_height = probe_image(msg.data)
    if (got_width, got_height) != (width, height):
        raise ValueError(
            f"image of {got_width}x{got_height} px: expected {width}x{height} px (camera {camera_id})"
        )
    return EncodedFrame(stamp_ns, msg.data)


def image_from_compressed(msg: CompressedImage, scale: int = 1) -> tuple[int, NDArray[np.uint8]]:
    """(capture stamp ns, (h, w, 3) BGR at 1/scale) of a received image (a JPEG decodes reduced).

    DecodeError naming the frame and the format for bytes that are no image.
    """
    try:
        image = decode_image(msg.data, scale)
    except ValueError as exc:
        raise DecodeError(f"CompressedImage {msg.frame_id!r} ({msg.format or 'no format'}): {exc}") from None
    return ns_from_timestamp(msg.timestamp), image
