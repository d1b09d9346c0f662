from hitchview.msgs.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class PairEstimate(_message.Message):
    __slots__ = ("pair", "match_count", "inlier_count", "inlier_ratio", "yaw_deg", "used")
    PAIR_FIELD_NUMBER: _ClassVar[int]
    MATCH_COUNT_FIELD_NUMBER: _ClassVar[int]
    INLIER_COUNT_FIELD_NUMBER: _ClassVar[int]
    INLIER_RATIO_FIELD_NUMBER: _ClassVar[int]
    YAW_DEG_FIELD_NUMBER: _ClassVar[int]
    USED_FIELD_NUMBER: _ClassVar[int]
    pair: str
    match_count: int
    inlier_count: int
    inlier_ratio: float
    yaw_deg: float
    used: bool
    def __init__(self, pair: _Optional[str] = ..., match_count: _Optional[int] = ..., inlier_count: _Optional[int] = ..., inlier_ratio: _Optional[float] = ..., yaw_deg: _Optional[float] = ..., used: _Optional[bool] = ...) -> None: ...

class ArticulationEstimate(_message.Message):
    __slots__ = ("stamp_ns", "frame_id", "child_frame_id", "rotation", "confidence", "pairs", "covariance")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    CHILD_FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    ROTATION_FIELD_NUMBER: _ClassVar[int]
    CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    PAIRS_FIELD_NUMBER: _ClassVar[int]
    COVARIANCE_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    frame_id: str
    child_frame_id: str
    rotation: _common_pb2.Rotation
    confidence: float
    pairs: _containers.RepeatedCompositeFieldContainer[PairEstimate]
    covariance: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, stamp_ns: _Optional[int] = ..., frame_id: _Optional[str] = ..., child_frame_id: _Optional[str] = ..., rotation: _Optional[_Union[_common_pb2.Rotation, _Mapping]] = ..., confidence: _Optional[float] = ..., pairs: _Optional[_Iterable[_Union[PairEstimate, _Mapping]]] = ..., covariance: _Optional[_Iterable[float]] = ...) -> None: ...
