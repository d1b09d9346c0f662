from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class CanFrame(_message.Message):
    __slots__ = ("stamp_ns", "arbitration_id", "is_extended_id", "data", "dlc", "is_error_frame", "is_remote_frame", "is_fd", "channel")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    ARBITRATION_ID_FIELD_NUMBER: _ClassVar[int]
    IS_EXTENDED_ID_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    DLC_FIELD_NUMBER: _ClassVar[int]
    IS_ERROR_FRAME_FIELD_NUMBER: _ClassVar[int]
    IS_REMOTE_FRAME_FIELD_NUMBER: _ClassVar[int]
    IS_FD_FIELD_NUMBER: _ClassVar[int]
    CHANNEL_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    arbitration_id: int
    is_extended_id: bool
    data: bytes
    dlc: int
    is_error_frame: bool
    is_remote_frame: bool
    is_fd: bool
    channel: str
    def __init__(self, stamp_ns: _Optional[int] = ..., arbitration_id: _Optional[int] = ..., is_extended_id: _Optional[bool] = ..., data: _Optional[bytes] = ..., dlc: _Optional[int] = ..., is_error_frame: _Optional[bool] = ..., is_remote_frame: _Optional[bool] = ..., is_fd: _Optional[bool] = ..., channel: _Optional[str] = ...) -> None: ...

class CanFrameBatch(_message.Message):
    __slots__ = ("stamp_ns", "frame_id", "frames")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    FRAMES_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    frame_id: str
    frames: _containers.RepeatedCompositeFieldContainer[CanFrame]
    def __init__(self, stamp_ns: _Optional[int] = ..., frame_id: _Optional[str] = ..., frames: _Optional[_Iterable[_Union[CanFrame, _Mapping]]] = ...) -> None: ...
