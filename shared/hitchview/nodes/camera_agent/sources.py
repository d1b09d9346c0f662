"""Frame sources of the camera agent: live streams and devices, video files, image folders.

    source = open_source(StreamSource(kind="stream", url="rtsp://127.0.0.1:8554/cam1"), timeouts)
    frame = source.read(stop)        # a CapturedFrame, or None when a file source has ended
    source.close()

- `stream`: an RTSP / HTTP(S) URL through OpenCV's FFmpeg backend (MJPEG over HTTP included);
- `device`: a V4L2 device (`/dev/video0`) through OpenCV's V4L2 backend where OpenCV has one;
- `video`: a video file (FFmpeg), paced at its own frame rate or `fps`, looping if asked;
- `folder`: the images of a folder in name order, at `fps`, looping if asked.

Capture stamps: a live frame is stamped when it is grabbed (before it is decoded), minus the
source's `delay_ms` (exposure and transfer before it reached us; FFmpeg's own time stamps are
stream-relative, not epoch times). A file's or folder's frame is stamped with the wall-clock time
it is released at its pace: recorded files have no capture time of now.

JPEG passthrough (`passthrough=True`): a source that already delivers JPEG (an MJPEG stream or
video file, read as FFmpeg's undecoded packets, one JPEG each; a folder's .jpg files) gives its own
bytes (`CapturedFrame.jpeg`), checked by their header (`probe_image`), never decoded or encoded
again: at 1080p a decode and a re-encode cost about 13 ms of CPU per frame, more than a core for
six cameras at 15 fps. Other codecs (H.264 streams, PNG files) and devices are decoded as before.

`read` raises `SourceLostError` when a live source drops, fails or stalls past its read timeout (the
caller reconnects), and `MalformedFrameError` for one frame that cannot be used (the caller counts it and
reads on). `open_source` raises `SourceLostError` when the source cannot be opened.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, Protocol, cast

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from hitchview.adapters.images import is_jpeg, probe_image
from hitchview.core.vocabulary import NS_PER_MS, now_ns
from hitchview.errors import HitchviewError

__all__ = [
    "DEFAULT_FOLDER_FPS",
    "IMAGE_SUFFIXES",
    "CapturedFrame",
    "DeviceSource",
    "FolderSource",
    "FrameReader",
    "MalformedFrameError",
    "SourceLostError",
    "SourceSettings",
    "StreamSource",
    "Timeouts",
    "VideoFileSource",
    "open_source",
]

# An image folder's pace when none is set, and a video file's when it declares none (the stack's rate).
DEFAULT_FOLDER_FPS = 15.0
# The files an image folder source reads (lower-cased suffixes).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
JPEG_SUFFIXES = (".jpg", ".jpeg")
# FFmpeg's four-character codes of Motion JPEG, and the capture format of its undecoded packets.
MJPEG_FOURCCS = (b"MJPG", b"mjpg")
RAW_PACKETS = -1
# A paced source sleeps in steps of at most this, so that a stop is seen, s.
PACE_POLL_S = 0.05
# The text `{camera}` in a URL, device or path is replaced by the camera id: one settings file
# serves all six agents.
CAMERA_PLACEHOLDER = "{camera}"


class SourceLostError(HitchviewError):
    """The source could not be opened, dropped, or stalled: reconnect."""


class MalformedFrameError(HitchviewError):
    """One frame that cannot be used (does not decode, empty, not 8-bit BGR); the source goes on."""


class _Source(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StreamSource(_Source):
    """An RTSP or HTTP(S) stream (e.g. MJPEG over HTTP) read with OpenCV's FFmpeg backend."""

    kind: Literal["stream"]
    url: str = Field(pattern=r"^(rtsp|rtsps|http|https|rtmp|udp|tcp)://")
    delay_ms: float = Field(default=0.0, ge=0.0)

    def describe(self, camera: str) -> str:
        return self.url.replace(CAMERA_PLACEHOLDER, camera)


class DeviceSource(_Source):
    """A V4L2 capture device; the calibrated size is requested from it (a mode, never a resize)."""

    kind: Literal["device"]
    device: str = Field(min_length=1)
    delay_ms: float = Field(default=0.0, ge=0.0)
    # A pixel format to ask for, e.g. MJPG (USB cameras give their full size and rate only so).
    fourcc: str | None = Field(default=None, min_length=4, max_length=4)

    def describe(self, camera: str) -> str:
        return self.device.replace(CAMERA_PLACEHOLDER, camera)


class VideoFileSource(_Source):
    """A video file, paced at its own frame rate (or `fps`); `loop` starts it over at its end."""

    kind: Literal["video"]
    path: str = Field(min_length=1)
    fps: float | None = Field(default=None, gt=0.0)
    loop: bool = True

    def describe(self, camera: str) -> str:
        return self.path.replace(CAMERA_PLACEHOLDER, camera)


class FolderSource(_Source):
    """The images of a folder (IMAGE_SUFFIXES) in name order at `fps`; `loop` starts it over."""

    kind: Literal["folder"]
    path: str = Field(min_length=1)
    fps: float = Field(default=DEFAULT_FOLDER_FPS, gt=0.0)
    loop: bool = True

    def describe(self, camera: str) -> str:
        return self.path.replace(CAMERA_PLACEHOLDER, camera)


SourceSettings = Annotated[
    StreamSource | DeviceSource | VideoFileSource | FolderSource, Field(discriminator="kind")
]


@dataclass(frozen=True, slots=True)
class Timeouts:
    """How long a live source may take to open and to deliver one frame, s."""

    open_s: float
    read_s: float


@dataclass(frozen=True, slots=True)
class CapturedFrame:
    """One frame: its capture stamp (ns since the epoch), its pixels and its number in the source.

    image: (h, w, 3) uint8 BGR, or None when the source's own JPEG is passed through: `jpeg`, of
    `jpeg_size_px` (width, height) by its header.
    """

    stamp_ns: int
    image: NDArray[np.uint8] | None
    index: int
    jpeg: bytes | None = None
    jpeg_size_px: tuple[int, int] = (0, 0)

    @classmethod
    def of_jpeg(cls, stamp_ns: int, data: bytes, index: int, what: str) -> CapturedFrame:
        """A passed-through JPEG frame; MalformedFrameError when its header is not a whole JPEG's."""
        if not is_jpeg(data):
            raise MalformedFrameError(f"{what}: frame {index} is not a JPEG ({len(data)} bytes)")
        try:
            size_px = probe_image(data)
        except ValueError as exc:
            raise MalformedFrameError(f"{what}: frame {index}: {exc}") from exc
        return cls(stamp_ns, None, index, data, size_px)

    @property
    def size_px(self) -> tuple[int, int]:
        """(width, height) of the frame."""
        if self.image is None:
            return self.jpeg_size_px
        return self.image.shape[1], self.image.shape[0]


class FrameReader(Protocol):
    """An open source (see the module docstring)."""

    live: bool

    def read(self, stop: threading.Event) -> CapturedFrame | None: ...

    def close(self) -> None: ...


def _bgr(image: object, what: str) -> NDArray[np.uint8]:
    """The frame as (h, w, 3) uint8 BGR (grey frames are expanded); MalformedFrameError otherwise."""
    if not isinstance(image, np.ndarray) or image.size == 0:
        raise MalformedFrameError(f"{what}: no image")
    if image.dtype != np.uint8:
        raise MalformedFrameError(f"{what}: expected 8-bit pixels, got {image.dtype}")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    elif image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if image.ndim != 3 or image.shape[2] != 3:
        raise MalformedFrameError(f"{what}: expected a grey or colour image, got shape {image.shape}")
    return cast(NDArray[np.uint8], image)


class _Pacer:
    """Releases frames at a fixed rate on the wall clock (files and folders)."""

    def __init__(self, fps: float) -> None:
        self.period_s = 1.0 / fps
        self._next_s: float | None = None

    def wait(self, stop: threading.Event) -> bool:
        """Sleep until the next frame is due; False if `stop` was set meanwhile."""
        now_s = time.monotonic()
        if self._next_s is None:
            self._next_s = now_s
        while (left_s := self._next_s - time.monotonic()) > 0.0:
            if stop.wait(min(left_s, PACE_POLL_S)):
                return False
        # Keep the grid unless a whole period was missed (a slow decode): never a burst to catch up.
        self._next_s = max(self._next_s + self.period_s, time.monotonic())
        return not stop.is_set()


def _raw_jpeg_packets(capture: cv2.VideoCapture) -> bool:
    """Switches an FFmpeg capture of an MJPEG stream to undecoded packets (each one JPEG); whether
    it did (False for any other codec: its frames are decoded)."""
    fourcc = int(capture.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little")
    return fourcc in MJPEG_FOURCCS and bool(capture.set(cv2.CAP_PROP_FORMAT, RAW_PACKETS))


def _packet_bytes(packet: object, what: str, index: int) -> bytes:
    if not isinstance(packet, np.ndarray) or packet.dtype != np.uint8 or packet.size == 0:
        raise MalformedFrameError(f"{what}: frame {index} is no packet of bytes")
    return packet.tobytes()


class _LiveReader:
    """A stream or device: `grab` (stamped at once), then `retrieve` (the decode, or the undecoded
    JPEG packet where `raw`)."""

    live = True

    def __init__(self, capture: cv2.VideoCapture, what: str, delay_ns: int, raw: bool = False) -> None:
        self._capture = capture
        self._what = what
        self._delay_ns = delay_ns
        self._raw = raw
        self._index = 0

    def read(self, stop: threading.Event) -> CapturedFrame | None:
        # A blocking grab returns within the read timeout; the stop is checked between frames.
        if not self._capture.grab():
            raise SourceLostError(f"{self._what}: no frame (the stream dropped, ended or stalled)")
        stamp_ns = now_ns() - self._delay_ns
        ok, image = self._capture.retrieve()
        index = self._index
        self._index += 1
        if not ok:
            raise MalformedFrameError(f"{self._what}: frame {index} does not decode")
        if self._raw:
            return CapturedFrame.of_jpeg(stamp_ns, _packet_bytes(image, self._what, index), index, self._what)
        return CapturedFrame(stamp_ns, _bgr(image, self._what), index)

    def close(self) -> None:
        self._capture.release()


class _VideoFileReader:
    """A video file, paced; at its end starts over (`loop`) or ends."""

    live = False

    def __init__(self, path: Path, fps: float | None, loop: bool, passthrough: bool = False) -> None:
        self._path = path
        self._passthrough = passthrough
        self._raw = False
        self._capture = self._open()
        declared = self._capture.get(cv2.CAP_PROP_FPS)
        own_fps = declared if math.isfinite(declared) and declared > 0.0 else DEFAULT_FOLDER_FPS
        self._pacer = _Pacer(fps or own_fps)
        self._loop = loop
        self._index = 0

    def _open(self) -> cv2.VideoCapture:
        capture = cv2.VideoCapture(str(self._path), cv2.CAP_FFMPEG)
        if not capture.isOpened():
            capture.release()
            raise SourceLostError(f"{self._path}: not a video file OpenCV's FFmpeg backend can open")
        self._raw = self._passthrough and _raw_jpeg_packets(capture)
        return capture

    def read(self, stop: threading.Event) -> CapturedFrame | None:
        ok, image = self._capture.read()
        if not ok and self._loop and self._index > 0:
            self._capture.release()
            self._capture = self._open()
            ok, image = self._capture.read()
        if not ok:
            return None  # ended (or holds no frame at all)
        if not self._pacer.wait(stop):
            return None
        self._index += 1
        if self._raw:
            data = _packet_bytes(image, str(self._path), self._index - 1)
            return CapturedFrame.of_jpeg(now_ns(), data, self._index - 1, str(self._path))
        return CapturedFrame(now_ns(), _bgr(image, str(self._path)), self._index - 1)

    def close(self) -> None:
        self._capture.release()


class _FolderReader:
    """The images of a folder in name order, paced; files that do not decode are MalformedFrameError."""

    live = False

    def __init__(self, path: Path, fps: float, loop: bool, passthrough: bool = False) -> None:
        self._passthrough = passthrough
        if not path.is_dir():
            raise SourceLostError(f"{path}: no such image folder")
        self._files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self._files:
            raise SourceLostError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)}) in the folder")
        self._pacer = _Pacer(fps)
        self._loop = loop
        self._index = 0

    def read(self, stop: threading.Event) -> CapturedFrame | None:
        if self._index >= len(self._files) and not self._loop:
            return None
        file = self._files[self._index % len(self._files)]
        if not self._pacer.wait(stop):
            return None
        self._index += 1
        if self._passthrough and file.suffix.lower() in JPEG_SUFFIXES:
            try:
                data = file.read_bytes()
            except OSError as exc:
                raise MalformedFrameError(f"{file}: cannot read: {exc}") from exc
            return CapturedFrame.of_jpeg(now_ns(), data, self._index - 1, str(file))
        image = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if image is None:
            raise MalformedFrameError(f"{file}: not an image OpenCV can decode")
        return CapturedFrame(now_ns(), _bgr(image, str(file)), self._index - 1)

    def close(self) -> None:
        pass


def _open_live(
    target: str | int, api: int, params: list[int], what: str, delay_ms: float, passthrough: bool = False
) -> _LiveReader:
    capture = cv2.VideoCapture(target, api, params)
    if not capture.isOpened():
        capture.release()
        raise SourceLostError(f"{what}: cannot open")
    raw = passthrough and _raw_jpeg_packets(capture)
    return _LiveReader(capture, what, round(delay_ms * NS_PER_MS), raw)


def open_source(
    source: SourceSettings,
    camera: str,
    timeouts: Timeouts,
    size: tuple[int, int] | None = None,
    passthrough: bool = False,
) -> FrameReader:
    """An open reader of `source` for `camera` (`{camera}` in it replaced); SourceLostError if it cannot be
    opened. `size` (width, height) is requested from a device (its mode), never used to resize.
    passthrough: JPEG frames of streams, video files and folders come as their own bytes (see the
    module docstring); a device's are decoded (V4L2's undecoded buffers are not FFmpeg's packets)."""
    what = source.describe(camera)
    if isinstance(source, StreamSource):
        params = [
            cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
            round(timeouts.open_s * 1000),
            cv2.CAP_PROP_READ_TIMEOUT_MSEC,
            round(timeouts.read_s * 1000),
        ]
        return _open_live(what, cv2.CAP_FFMPEG, params, what, source.delay_ms, passthrough)
    if isinstance(source, DeviceSource):
        device_params: list[int] = []
        if source.fourcc is not None:
            device_params += [cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*source.fourcc)]
        if size is not None:
            device_params += [cv2.CAP_PROP_FRAME_WIDTH, size[0], cv2.CAP_PROP_FRAME_HEIGHT, size[1]]
        # OpenCV builds without V4L2 (not Linux) pick whatever backend opens the device.
        api = cv2.CAP_V4L2 if _has_v4l2() else cv2.CAP_ANY
        return _open_live(what, api, device_params, what, source.delay_ms)
    if isinstance(source, VideoFileSource):
        return _VideoFileReader(Path(what), source.fps, source.loop, passthrough)
    return _FolderReader(Path(what), source.fps, source.loop, passthrough)


def _has_v4l2() -> bool:
    return any(cv2.videoio_registry.getBackendName(b) == "V4L2" for b in cv2.videoio_registry.getBackends())
