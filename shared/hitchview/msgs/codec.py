"""Schema registry and codec: the bytes on a Zenoh key are the bytes in the MCAP file.

Every payload is one protobuf message, serialized with `SerializeToString()`; the schema of a key is
fixed by `hitchview.transport.keys`. Schemas are named by their protobuf full name
(`hitchview.v1.ImuOrientation`, `foxglove.CompressedImage`), which is also the MCAP schema name.

Validation (decided here, applied by `encode` and `decode`): protobuf parses many random byte strings
"successfully" (into defaults and unknown fields), so a parse alone proves little. After parsing,
`problems()` checks what every well-formed message of the schema has: a capture time (`stamp_ns > 0`,
or a non-zero foxglove `timestamp`), its frame names (non-empty; the fixed ones such as "tractor",
"trailer", "bev" equal), list lengths (covariances, the 3x3 pixel map) and value ranges (confidence,
CAN identifiers). Unknown fields are accepted so that a newer v1 publisher (fields added, never
renumbered) still talks to an older subscriber. Validation does not tell every schema from every
other (an ImuOrientation's bytes can parse as a valid CanFrameBatch): on Zenoh the sample's encoding
names its schema, and `hitchview.transport` subscribers drop samples declaring another one.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar, overload

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf import message as pb_message
from google.protobuf.descriptor import FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.timestamp_pb2 import Timestamp

from hitchview.core.vocabulary import (
    BODIES,
    CAN_EXTENDED_ID_MAX,
    CAN_FD_MAX_DATA_LEN,
    CAN_STANDARD_ID_MAX,
    FRAME_BEV,
    FRAME_TRACTOR,
    FRAME_TRAILER,
    J1939_GLOBAL_ADDRESS,
    NS_PER_S,
    now_ns,
)
from hitchview.errors import DecodeError
from hitchview.msgs.v1.articulation_pb2 import ArticulationEstimate, PairEstimate
from hitchview.msgs.v1.bev_pb2 import BevFrameMetadata
from hitchview.msgs.v1.can_pb2 import CanFrame, CanFrameBatch
from hitchview.msgs.v1.common_pb2 import Quaternion, Rotation
from hitchview.msgs.v1.health_pb2 import ServiceHealth
from hitchview.msgs.v1.imu_pb2 import ImuOrientation
from hitchview.msgs.v1.orientation_pb2 import FusedOrientation

if TYPE_CHECKING:
    from google._upb._message import FileDescriptor as UpbFileDescriptor

__all__ = [
    "MCAP_MESSAGE_ENCODING",
    "MCAP_SCHEMA_ENCODING",
    "ArticulationEstimate",
    "BevFrameMetadata",
    "CameraCalibration",
    "CanFrame",
    "CanFrameBatch",
    "CompressedImage",
    "FrameTransform",
    "FrameTransforms",
    "FusedOrientation",
    "ImuOrientation",
    "Log",
    "McapSchema",
    "PairEstimate",
    "Quaternion",
    "RawImage",
    "Rotation",
    "SchemaRef",
    "ServiceHealth",
    "decode",
    "encode",
    "mcap_schema",
    "now_ns",
    "ns_from_timestamp",
    "problems",
    "schema_class",
    "schema_name",
    "schema_names",
    "timestamp_from_ns",
]

M = TypeVar("M", bound=pb_message.Message)
SchemaRef = str | type[pb_message.Message]

# MCAP: schema.encoding and channel.message_encoding for protobuf (MCAP well-known encodings).
MCAP_SCHEMA_ENCODING = "protobuf"
MCAP_MESSAGE_ENCODING = "protobuf"


# List lengths: 3x3 and 7x7 row-major matrices.
COVARIANCE_3X3_LEN = 9
COVARIANCE_7X7_LEN = 49
HOMOGRAPHY_3X3_LEN = 9

# A J1939 source address is one byte (254 null and 255 global included).
J1939_ADDRESS_MAX = J1939_GLOBAL_ADDRESS

_IMU_VALID_ALL = (
    ImuOrientation.VALID_ROLL
    | ImuOrientation.VALID_PITCH
    | ImuOrientation.VALID_YAW
    | ImuOrientation.VALID_RATE_X
    | ImuOrientation.VALID_RATE_Y
    | ImuOrientation.VALID_RATE_Z
)

# Every schema a key may carry. Sub-messages (CanFrame, PairEstimate, Rotation...) are not listed:
# they never travel alone.
_SCHEMA_CLASSES: tuple[type[pb_message.Message], ...] = (
    ImuOrientation,
    CanFrameBatch,
    ArticulationEstimate,
    FusedOrientation,
    ServiceHealth,
    BevFrameMetadata,
    CompressedImage,
    RawImage,
    CameraCalibration,
    FrameTransform,
    FrameTransforms,
    Log,
)
_BY_NAME: dict[str, type[pb_message.Message]] = {cls.DESCRIPTOR.full_name: cls for cls in _SCHEMA_CLASSES}


def schema_names() -> tuple[str, ...]:
    """Full names of every registered schema, in registration order."""
    return tuple(_BY_NAME)


def schema_class(schema: SchemaRef) -> type[pb_message.Message]:
    """The registered message class for a schema name or class; KeyError naming it if unknown."""
    name = schema if isinstance(schema, str) else schema.DESCRIPTOR.full_name
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown schema {name!r}; registered: {', '.join(_BY_NAME)}") from None


def schema_name(schema: SchemaRef | pb_message.Message) -> str:
    """The protobuf full name of a registered schema (name, class or instance)."""
    if isinstance(schema, pb_message.Message):
        schema = type(schema)
    return schema_class(schema).DESCRIPTOR.full_name


# --- time -------------------------------------------------------------------------------------------


def timestamp_from_ns(stamp_ns: int) -> Timestamp:
    """A google.protobuf.Timestamp (foxglove messages' `timestamp`) for ns since the Unix epoch."""
    seconds, nanos = divmod(stamp_ns, NS_PER_S)
    return Timestamp(seconds=seconds, nanos=nanos)


def ns_from_timestamp(timestamp: Timestamp) -> int:
    """Inverse of `timestamp_from_ns`: integer ns since the Unix epoch."""
    return timestamp.seconds * NS_PER_S + timestamp.nanos


# --- validation -------------------------------------------------------------------------------------


def _stamped(msg: pb_message.Message, out: list[str]) -> None:
    if msg.stamp_ns <= 0:  # type: ignore[attr-defined]
        out.append("stamp_ns must be > 0")
    if not msg.frame_id:  # type: ignore[attr-defined]
        out.append("frame_id is empty")


def _timestamped(timestamp: Timestamp, field: str, out: list[str]) -> None:
    if ns_from_timestamp(timestamp) <= 0:
        out.append(f"{field} must be > 0")


def _frames(msg: pb_message.Message, parent: str, child: str, out: list[str]) -> None:
    if msg.frame_id != parent:  # type: ignore[attr-defined]
        out.append(f"frame_id must be {parent!r}, got {msg.frame_id!r}")  # type: ignore[attr-defined]
    if msg.child_frame_id != child:  # type: ignore[attr-defined]
        out.append(f"child_frame_id must be {child!r}, got {msg.child_frame_id!r}")  # type: ignore[attr-defined]


def _length(values: object, field: str, allowed: tuple[int, ...], out: list[str]) -> None:
    n = len(values)  # type: ignore[arg-type]
    if n not in allowed:
        out.append(f"{field} must have {' or '.join(map(str, allowed))} values, got {n}")


def _check_imu(msg: ImuOrientation, out: list[str]) -> None:
    _stamped(msg, out)
    if msg.frame_id and msg.frame_id not in BODIES:
        out.append(f"frame_id must be one of {BODIES}, got {msg.frame_id!r}")
    if msg.source_address > J1939_ADDRESS_MAX:
        out.append(f"source_address {msg.source_address} exceeds {J1939_ADDRESS_MAX}")
    if msg.valid_mask & ~_IMU_VALID_ALL:
        out.append(f"valid_mask {msg.valid_mask:#x} has bits outside {_IMU_VALID_ALL:#x}")


def _check_can(msg: CanFrameBatch, out: list[str]) -> None:
    _stamped(msg, out)
    for i, frame in enumerate(msg.frames):
        if frame.stamp_ns <= 0:
            out.append(f"frames[{i}].stamp_ns must be > 0")
        id_max = CAN_EXTENDED_ID_MAX if frame.is_extended_id else CAN_STANDARD_ID_MAX
        if frame.arbitration_id > id_max:
            out.append(f"frames[{i}].arbitration_id {frame.arbitration_id:#x} exceeds {id_max:#x}")
        if len(frame.data) > CAN_FD_MAX_DATA_LEN:
            out.append(f"frames[{i}].data has {len(frame.data)} bytes, max {CAN_FD_MAX_DATA_LEN}")


def _check_articulation(msg: ArticulationEstimate, out: list[str]) -> None:
    _stamped(msg, out)
    _frames(msg, FRAME_TRACTOR, FRAME_TRAILER, out)
    if not msg.HasField("rotation"):
        out.append("rotation is missing")
    if not 0.0 <= msg.confidence <= 1.0:
        out.append(f"confidence must be in [0, 1], got {msg.confidence}")
    for i, pair in enumerate(msg.pairs):
        if not pair.pair:
            out.append(f"pairs[{i}].pair is empty")
        if not 0.0 <= pair.inlier_ratio <= 1.0:
            out.append(f"pairs[{i}].inlier_ratio must be in [0, 1], got {pair.inlier_ratio}")
    _length(msg.covariance, "covariance", (0, COVARIANCE_3X3_LEN), out)


def _check_fused(msg: FusedOrientation, out: list[str]) -> None:
    _stamped(msg, out)
    _frames(msg, FRAME_TRACTOR, FRAME_TRAILER, out)
    for field in ("relative", "tractor_in_bev", "trailer_in_bev"):
        if not msg.HasField(field):
            out.append(f"{field} is missing")
    _length(msg.covariance, "covariance", (0, COVARIANCE_7X7_LEN), out)


def _check_health(msg: ServiceHealth, out: list[str]) -> None:
    _stamped(msg, out)


def _check_bev(msg: BevFrameMetadata, out: list[str]) -> None:
    _stamped(msg, out)
    if msg.frame_id and msg.frame_id != FRAME_BEV:
        out.append(f"frame_id must be {FRAME_BEV!r}, got {msg.frame_id!r}")
    if not msg.m_per_px > 0.0:
        out.append(f"m_per_px must be > 0, got {msg.m_per_px}")
    if msg.width == 0 or msg.height == 0:
        out.append(f"width and height must be > 0, got {msg.width}x{msg.height}")
    _length(msg.T_pix_from_bev, "T_pix_from_bev", (HOMOGRAPHY_3X3_LEN,), out)


def _check_image(msg: CompressedImage | RawImage | CameraCalibration, out: list[str]) -> None:
    _timestamped(msg.timestamp, "timestamp", out)
    if not msg.frame_id:
        out.append("frame_id is empty")


def _check_transform(msg: FrameTransform, out: list[str], prefix: str = "") -> None:
    _timestamped(msg.timestamp, f"{prefix}timestamp", out)
    if not msg.parent_frame_id:
        out.append(f"{prefix}parent_frame_id is empty")
    if not msg.child_frame_id:
        out.append(f"{prefix}child_frame_id is empty")


def _check_transforms(msg: FrameTransforms, out: list[str]) -> None:
    if not msg.transforms:
        out.append("transforms is empty")
    for i, transform in enumerate(msg.transforms):
        _check_transform(transform, out, prefix=f"transforms[{i}].")


def _check_log(msg: Log, out: list[str]) -> None:
    # foxglove.Log has no frame_id: `name` (the service) plays its role.
    _timestamped(msg.timestamp, "timestamp", out)
    if not msg.name:
        out.append("name is empty")


# Each check takes the schema class it is keyed by (Callable is contravariant in the message, so
# no narrower parameter type fits every entry).
_CHECKS: dict[type[pb_message.Message], Callable[[Any, list[str]], None]] = {
    ImuOrientation: _check_imu,
    CanFrameBatch: _check_can,
    ArticulationEstimate: _check_articulation,
    FusedOrientation: _check_fused,
    ServiceHealth: _check_health,
    BevFrameMetadata: _check_bev,
    CompressedImage: _check_image,
    RawImage: _check_image,
    CameraCalibration: _check_image,
    FrameTransform: _check_transform,
    FrameTransforms: _check_transforms,
    Log: _check_log,
}


def problems(msg: pb_message.Message) -> list[str]:
    """What makes `msg` not a well-formed message of its schema (empty list: valid)."""
    out: list[str] = []
    _CHECKS[schema_class(type(msg))](msg, out)
    return out


# --- codec ------------------------------------------------------------------------------------------


def encode(msg: pb_message.Message, *, validate: bool = True) -> bytes:
    """Serialize a registered message into its wire (= MCAP) bytes.

    Raises TypeError for an unregistered message type and ValueError (naming the schema and the
    problems) when `validate` and the message is not well formed: publishing it would only make
    every subscriber drop it.
    """
    if not isinstance(msg, pb_message.Message) or type(msg).DESCRIPTOR.full_name not in _BY_NAME:
        raise TypeError(f"cannot encode {type(msg).__name__}: not a registered schema")
    if validate and (found := problems(msg)):
        raise ValueError(f"invalid {type(msg).DESCRIPTOR.full_name}: {'; '.join(found)}")
    return msg.SerializeToString()


@overload
def decode(schema: type[M], payload: bytes | bytearray | memoryview, *, validate: bool = ...) -> M: ...
@overload
def decode(
    schema: str, payload: bytes | bytearray | memoryview, *, validate: bool = ...
) -> pb_message.Message: ...
def decode(
    schema: SchemaRef, payload: bytes | bytearray | memoryview, *, validate: bool = True
) -> pb_message.Message:
    """Parse `payload` as `schema` (name or class).

    Raises hitchview.errors.DecodeError naming the schema and the cause when the bytes are not
    protobuf, or (with `validate`) parse into a message that is not well formed (see module doc).
    An unknown schema name raises KeyError: that is a programming error, not a bad payload.
    """
    cls = schema_class(schema)
    name = cls.DESCRIPTOR.full_name
    msg = cls()
    try:
        msg.ParseFromString(bytes(payload))
    except pb_message.DecodeError as exc:
        raise DecodeError(f"{name}: payload of {len(payload)} bytes is not valid protobuf: {exc}") from exc
    if validate and (found := problems(msg)):
        raise DecodeError(f"{name}: payload of {len(payload)} bytes is malformed: {'; '.join(found)}")
    return msg


# --- MCAP -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class McapSchema:
    """What an MCAP writer's `register_schema(name=, encoding=, data=)` needs for one schema.

    `data` is a serialized google.protobuf.FileDescriptorSet holding the schema's file and all its
    dependencies (dependencies first), as mcap_protobuf's writer builds it.
    """

    name: str
    encoding: str
    data: bytes


def _file_descriptor_set(file: FileDescriptor | UpbFileDescriptor) -> FileDescriptorSet:
    out = FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: FileDescriptor | UpbFileDescriptor) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dependency in fd.dependencies:
            add(dependency)
        fd.CopyToProto(out.file.add())

    add(file)
    return out


@functools.cache
def mcap_schema(schema: SchemaRef) -> McapSchema:
    """MCAP schema record for a registered schema (name or class); cached, immutable."""
    cls = schema_class(schema)
    return McapSchema(
        name=cls.DESCRIPTOR.full_name,
        encoding=MCAP_SCHEMA_ENCODING,
        data=_file_descriptor_set(cls.DESCRIPTOR.file).SerializeToString(),
    )
