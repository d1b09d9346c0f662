from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ServiceHealth(_message.Message):
    __slots__ = ("stamp_ns", "frame_id", "status", "counters", "metrics", "message", "uptime_ns", "pid", "version")
    class Status(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        STATUS_UNSPECIFIED: _ClassVar[ServiceHealth.Status]
        STATUS_STARTING: _ClassVar[ServiceHealth.Status]
        STATUS_OK: _ClassVar[ServiceHealth.Status]
        STATUS_DEGRADED: _ClassVar[ServiceHealth.Status]
        STATUS_ERROR: _ClassVar[ServiceHealth.Status]
        STATUS_STOPPING: _ClassVar[ServiceHealth.Status]
    STATUS_UNSPECIFIED: ServiceHealth.Status
    STATUS_STARTING: ServiceHealth.Status
    STATUS_OK: ServiceHealth.Status
    STATUS_DEGRADED: ServiceHealth.Status
    STATUS_ERROR: ServiceHealth.Status
    STATUS_STOPPING: ServiceHealth.Status
    class CountersEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: int
        def __init__(self, key: _Optional[str] = ..., value: _Optional[int] = ...) -> None: ...
    class MetricsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    COUNTERS_FIELD_NUMBER: _ClassVar[int]
    METRICS_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    UPTIME_NS_FIELD_NUMBER: _ClassVar[int]
    PID_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    frame_id: str
    status: ServiceHealth.Status
    counters: _containers.ScalarMap[str, int]
    metrics: _containers.ScalarMap[str, float]
    message: str
    uptime_ns: int
    pid: int
    version: str
    def __init__(self, stamp_ns: _Optional[int] = ..., frame_id: _Optional[str] = ..., status: _Optional[_Union[ServiceHealth.Status, str]] = ..., counters: _Optional[_Mapping[str, int]] = ..., metrics: _Optional[_Mapping[str, float]] = ..., message: _Optional[str] = ..., uptime_ns: _Optional[int] = ..., pid: _Optional[int] = ..., version: _Optional[str] = ...) -> None: ...
