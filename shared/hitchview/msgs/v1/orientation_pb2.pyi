from hitchview.msgs.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class FusedOrientation(_message.Message):
    __slots__ = ("stamp_ns", "frame_id", "child_frame_id", "relative", "roll_rate_deg_s", "pitch_rate_deg_s", "yaw_rate_deg_s", "yaw_bias_deg", "covariance", "tractor_in_bev", "trailer_in_bev", "status", "last_visual_stamp_ns")
    class Status(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        STATUS_UNSPECIFIED: _ClassVar[FusedOrientation.Status]
        STATUS_OK: _ClassVar[FusedOrientation.Status]
        STATUS_DEGRADED: _ClassVar[FusedOrientation.Status]
        STATUS_STALE: _ClassVar[FusedOrientation.Status]
        STATUS_INITIALISING: _ClassVar[FusedOrientation.Status]
    STATUS_UNSPECIFIED: FusedOrientation.Status
    STATUS_OK: FusedOrientation.Status
    STATUS_DEGRADED: FusedOrientation.Status
    STATUS_STALE: FusedOrientation.Status
    STATUS_INITIALISING: FusedOrientation.Status
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    CHILD_FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    RELATIVE_FIELD_NUMBER: _ClassVar[int]
    ROLL_RATE_DEG_S_FIELD_NUMBER: _ClassVar[int]
    PITCH_RATE_DEG_S_FIELD_NUMBER: _ClassVar[int]
    YAW_RATE_DEG_S_FIELD_NUMBER: _ClassVar[int]
    YAW_BIAS_DEG_FIELD_NUMBER: _ClassVar[int]
    COVARIANCE_FIELD_NUMBER: _ClassVar[int]
    TRACTOR_IN_BEV_FIELD_NUMBER: _ClassVar[int]
    TRAILER_IN_BEV_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    LAST_VISUAL_STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    frame_id: str
    child_frame_id: str
    relative: _common_pb2.Rotation
    roll_rate_deg_s: float
    pitch_rate_deg_s: float
    yaw_rate_deg_s: float
    yaw_bias_deg: float
    covariance: _containers.RepeatedScalarFieldContainer[float]
    tractor_in_bev: _common_pb2.Rotation
    trailer_in_bev: _common_pb2.Rotation
    status: FusedOrientation.Status
    last_visual_stamp_ns: int
    def __init__(self, stamp_ns: _Optional[int] = ..., frame_id: _Optional[str] = ..., child_frame_id: _Optional[str] = ..., relative: _Optional[_Union[_common_pb2.Rotation, _Mapping]] = ..., roll_rate_deg_s: _Optional[float] = ..., pitch_rate_deg_s: _Optional[float] = ..., yaw_rate_deg_s: _Optional[float] = ..., yaw_bias_deg: _Optional[float] = ..., covariance: _Optional[_Iterable[float]] = ..., tractor_in_bev: _Optional[_Union[_common_pb2.Rotation, _Mapping]] = ..., trailer_in_bev: _Optional[_Union[_common_pb2.Rotation, _Mapping]] = ..., status: _Optional[_Union[FusedOrientation.Status, str]] = ..., last_visual_stamp_ns: _Optional[int] = ...) -> None: ...
