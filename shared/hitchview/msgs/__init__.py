"""Message schemas (protobuf, `hitchview.v1` plus Foxglove's) and the codec every service uses.

    from hitchview.msgs import ImuOrientation, encode, decode, mcap_schema

The names below are re-exported lazily from `hitchview.msgs.codec`, so that importing
`hitchview.msgs.build` (which regenerates the code in `v1/`) never imports the generated code.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hitchview.msgs.codec import (
        MCAP_MESSAGE_ENCODING,
        MCAP_SCHEMA_ENCODING,
        ArticulationEstimate,
        BevFrameMetadata,
        CameraCalibration,
        CanFrame,
        CanFrameBatch,
        CompressedImage,
        FrameTransform,
        FrameTransforms,
        FusedOrientation,
        ImuOrientation,
        Log,
        McapSchema,
        PairEstimate,
        Quaternion,
        RawImage,
        Rotation,
        SchemaRef,
        ServiceHealth,
        decode,
        encode,
        mcap_schema,
        now_ns,
        ns_from_timestamp,
        problems,
        schema_class,
        schema_name,
        schema_names,
        timestamp_from_ns,
    )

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


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("hitchview.msgs.codec"), name)
    raise AttributeError(f"module 'hitchview.msgs' has no attribute {name!r}")
