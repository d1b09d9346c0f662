"""A rendered BEV -> `foxglove.CompressedImage` (bev/image) + `hitchview.v1.BevFrameMetadata` (bev/metadata).

Both carry the same stamp (the capture time of the oldest camera image used, as the schema says), so a
subscriber matches an image with its metadata by stamp; the image has frame_id `bev`, so standard
viewers show it without this schema.
"""

from __future__ import annotations

from collections.abc import Mapping

from hitchview.adapters.images import DEFAULT_JPEG_QUALITY, ImageFormat, encode_compressed_image
from hitchview.bev.poses import PlaneMode
from hitchview.bev.renderer import BevFrame
from hitchview.core.vocabulary import FRAME_BEV
from hitchview.msgs import BevFrameMetadata, CompressedImage

__all__ = ["bev_messages"]


def bev_messages(
    frame: BevFrame,
    stamp_ns: int,
    m_per_px: float,
    plane_mode: PlaneMode,
    *,
    camera_stamps_ns: Mapping[str, int] | None = None,
    orientation_stamp_ns: int = 0,
    image_format: ImageFormat = "jpeg",
    jpeg_quality: int = DEFAULT_JPEG_QUALITY,
) -> tuple[CompressedImage, BevFrameMetadata]:
    """The BEV image (encoded once) and its metadata.

    stamp_ns: the capture time the frame stands for; camera_stamps_ns: each camera's image capture
    time (only the cameras used are kept); orientation_stamp_ns: the FusedOrientation the poses came
    from (0: none). Cameras not present (stale or missing) go into `cameras_missing`, the stale ones
    also into `cameras_stale`.
    """
    image = encode_compressed_image(frame.image, image_format, stamp_ns, FRAME_BEV, jpeg_quality)
    used = [cam for cam in frame.camera_ids if frame.status.get(cam) == "present"]
    stamps = camera_stamps_ns or {}
    height, width = frame.image.shape[:2]
    metadata = BevFrameMetadata(
        stamp_ns=stamp_ns,
        frame_id=FRAME_BEV,
        m_per_px=m_per_px,
        width=width,
        height=height,
        T_pix_from_bev=[float(v) for v in frame.T_pix_from_bev.ravel()],
        plane_mode=plane_mode,
        cameras_used=used,
        cameras_missing=[cam for cam in frame.camera_ids if cam not in used],
        cameras_stale=[cam for cam in frame.camera_ids if frame.status.get(cam) == "stale"],
        camera_stamps_ns={cam: stamps[cam] for cam in used if cam in stamps},
        orientation_stamp_ns=orientation_stamp_ns,
        image_format=image_format,
        camera_decode_scales={cam: frame.scales[cam] for cam in used if cam in frame.scales},
    )
    return image, metadata
