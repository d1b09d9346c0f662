from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from typing import ClassVar as _ClassVar, Optional as _Optional

DESCRIPTOR: _descriptor.FileDescriptor

class ImuOrientation(_message.Message):
    __slots__ = ("stamp_ns", "frame_id", "source_address", "roll_deg", "pitch_deg", "yaw_deg", "rate_x_deg_s", "rate_y_deg_s", "rate_z_deg_s", "valid_mask")
    class Valid(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        VALID_NONE: _ClassVar[ImuOrientation.Valid]
        VALID_ROLL: _ClassVar[ImuOrientation.Valid]
        VALID_PITCH: _ClassVar[ImuOrientation.Valid]
        VALID_YAW: _ClassVar[ImuOrientation.Valid]
        VALID_RATE_X: _ClassVar[ImuOrientation.Valid]
        VALID_RATE_Y: _ClassVar[ImuOrientation.Valid]
        VALID_RATE_Z: _ClassVar[ImuOrientation.Valid]
    VALID_NONE: ImuOrientation.Valid
    VALID_ROLL: ImuOrientation.Valid
    VALID_PITCH: ImuOrientation.Valid
    VALID_YAW: ImuOrientation.Valid
    VALID_RATE_X: ImuOrientation.Valid
    VALID_RATE_Y: ImuOrientation.Valid
    VALID_RATE_Z: ImuOrientation.Valid
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    SOURCE_ADDRESS_FIELD_NUMBER: _ClassVar[int]
    ROLL_DEG_FIELD_NUMBER: _ClassVar[int]
    PITCH_DEG_FIELD_NUMBER: _ClassVar[int]
    YAW_DEG_FIELD_NUMBER: _ClassVar[int]
    RATE_X_DEG_S_FIELD_NUMBER: _ClassVar[int]
    RATE_Y_DEG_S_FIELD_NUMBER: _ClassVar[int]
    RATE_Z_DEG_S_FIELD_NUMBER: _ClassVar[int]
    VALID_MASK_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    frame_id: str
    source_address: int
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    rate_x_deg_s: float
    rate_y_deg_s: float
    rate_z_deg_s: float
    valid_mask: int
    def __init__(self, stamp_ns: _Optional[int] = ..., frame_id: _Optional[str] = ..., source_address: _Optional[int] = ..., roll_deg: _Optional[float] = ..., pitch_deg: _Optional[float] = ..., yaw_deg: _Optional[float] = ..., rate_x_deg_s: _Optional[float] = ..., rate_y_deg_s: _Optional[float] = ..., rate_z_deg_s: _Optional[float] = ..., valid_mask: _Optional[int] = ...) -> None: ...
