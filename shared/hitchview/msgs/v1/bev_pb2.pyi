from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional

DESCRIPTOR: _descriptor.FileDescriptor

class BevFrameMetadata(_message.Message):
    __slots__ = ("stamp_ns", "frame_id", "m_per_px", "width", "height", "T_pix_from_bev", "plane_mode", "cameras_used", "cameras_missing", "camera_stamps_ns", "orientation_stamp_ns", "image_format", "cameras_stale", "camera_decode_scales")
    class CameraStampsNsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: int
        def __init__(self, key: _Optional[str] = ..., value: _Optional[int] = ...) -> None: ...
    class CameraDecodeScalesEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: int
        def __init__(self, key: _Optional[str] = ..., value: _Optional[int] = ...) -> None: ...
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    M_PER_PX_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    T_PIX_FROM_BEV_FIELD_NUMBER: _ClassVar[int]
    PLANE_MODE_FIELD_NUMBER: _ClassVar[int]
    CAMERAS_USED_FIELD_NUMBER: _ClassVar[int]
    CAMERAS_MISSING_FIELD_NUMBER: _ClassVar[int]
    CAMERA_STAMPS_NS_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    IMAGE_FORMAT_FIELD_NUMBER: _ClassVar[int]
    CAMERAS_STALE_FIELD_NUMBER: _ClassVar[int]
    CAMERA_DECODE_SCALES_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    frame_id: str
    m_per_px: float
    width: int
    height: int
    T_pix_from_bev: _containers.RepeatedScalarFieldContainer[float]
    plane_mode: str
    cameras_used: _containers.RepeatedScalarFieldContainer[str]
    cameras_missing: _containers.RepeatedScalarFieldContainer[str]
    camera_stamps_ns: _containers.ScalarMap[str, int]
    orientation_stamp_ns: int
    image_format: str
    cameras_stale: _containers.RepeatedScalarFieldContainer[str]
    camera_decode_scales: _containers.ScalarMap[str, int]
    def __init__(self, stamp_ns: _Optional[int] = ..., frame_id: _Optional[str] = ..., m_per_px: _Optional[float] = ..., width: _Optional[int] = ..., height: _Optional[int] = ..., T_pix_from_bev: _Optional[_Iterable[float]] = ..., plane_mode: _Optional[str] = ..., cameras_used: _Optional[_Iterable[str]] = ..., cameras_missing: _Optional[_Iterable[str]] = ..., camera_stamps_ns: _Optional[_Mapping[str, int]] = ..., orientation_stamp_ns: _Optional[int] = ..., image_format: _Optional[str] = ..., cameras_stale: _Optional[_Iterable[str]] = ..., camera_decode_scales: _Optional[_Mapping[str, int]] = ...) -> None: ...
