"""Fixtures: one well-formed example message per registered schema."""

from __future__ import annotations

import pytest
from google.protobuf.message import Message

from hitchview.msgs import codec
from hitchview.msgs.codec import (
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
    PairEstimate,
    Quaternion,
    RawImage,
    Rotation,
    ServiceHealth,
)

STAMP_NS = 1_765_000_000_123_456_789
IDENTITY = Rotation(quaternion=Quaternion(w=1.0))
# A 10 deg yaw about z: q = (0, 0, sin 5deg, cos 5deg).
YAW_10 = Rotation(quaternion=Quaternion(z=0.08715574274765817, w=0.9961946980917455), yaw_deg=10.0)


@pytest.fixture
def examples() -> dict[str, Message]:
    """{schema full name: a valid message}, covering every registered schema."""
    ts = codec.timestamp_from_ns(STAMP_NS)
    msgs: list[Message] = [
        ImuOrientation(
            stamp_ns=STAMP_NS,
            frame_id="trailer",
            source_address=0x83,
            roll_deg=1.25,
            pitch_deg=-2.5,
            yaw_deg=170.0,
            rate_z_deg_s=3.0,
            valid_mask=ImuOrientation.VALID_ROLL | ImuOrientation.VALID_PITCH | ImuOrientation.VALID_RATE_Z,
        ),
        CanFrameBatch(
            stamp_ns=STAMP_NS,
            frame_id="can0",
            frames=[
                CanFrame(
                    stamp_ns=STAMP_NS,
                    arbitration_id=0x18FEE883,
                    is_extended_id=True,
                    data=bytes(range(8)),
                    dlc=8,
                ),
                CanFrame(stamp_ns=STAMP_NS + 1000, arbitration_id=0x123, data=b"\x01", dlc=1),
            ],
        ),
        ArticulationEstimate(
            stamp_ns=STAMP_NS,
            frame_id="tractor",
            child_frame_id="trailer",
            rotation=YAW_10,
            confidence=0.8,
            pairs=[
                PairEstimate(
                    pair="cam2-cam3",
                    match_count=200,
                    inlier_count=150,
                    inlier_ratio=0.75,
                    yaw_deg=10.2,
                    used=True,
                )
            ],
            covariance=[1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 4e-4],
        ),
        FusedOrientation(
            stamp_ns=STAMP_NS,
            frame_id="tractor",
            child_frame_id="trailer",
            relative=YAW_10,
            yaw_rate_deg_s=1.5,
            yaw_bias_deg=0.3,
            covariance=[0.01 if i % 8 == 0 else 0.0 for i in range(49)],
            tractor_in_bev=IDENTITY,
            trailer_in_bev=YAW_10,
            status=FusedOrientation.STATUS_OK,
            last_visual_stamp_ns=STAMP_NS - 100_000_000,
        ),
        ServiceHealth(
            stamp_ns=STAMP_NS,
            frame_id="can-gateway",
            status=ServiceHealth.STATUS_OK,
            counters={"dropped_malformed": 2, "published": 1000},
            metrics={"latency_p50_ms": 1.5},
            uptime_ns=60 * 10**9,
            pid=1234,
            version="0.1.0",
        ),
        BevFrameMetadata(
            stamp_ns=STAMP_NS,
            frame_id="bev",
            m_per_px=0.02,
            width=800,
            height=1200,
            T_pix_from_bev=[0.0, -50.0, 400.0, -50.0, 0.0, 400.0, 0.0, 0.0, 1.0],
            plane_mode="flat",
            cameras_used=["cam1", "cam2"],
            cameras_missing=["cam6"],
            camera_stamps_ns={"cam1": STAMP_NS, "cam2": STAMP_NS + 5},
            image_format="jpeg",
        ),
        CompressedImage(timestamp=ts, frame_id="cam1_optical", data=b"\xff\xd8\xff\xd9", format="jpeg"),
        RawImage(
            timestamp=ts,
            frame_id="cam1_optical",
            width=2,
            height=1,
            encoding="mono8",
            step=2,
            data=b"\x00\x01",
        ),
        CameraCalibration(
            timestamp=ts,
            frame_id="cam1_optical",
            width=1280,
            height=720,
            distortion_model="plumb_bob",
            D=[0.0] * 5,
            K=[800.0, 0, 640, 0, 800, 360, 0, 0, 1],
        ),
        FrameTransform(timestamp=ts, parent_frame_id="tractor", child_frame_id="trailer"),
        FrameTransforms(
            transforms=[
                FrameTransform(timestamp=ts, parent_frame_id="bev", child_frame_id="tractor"),
                FrameTransform(timestamp=ts, parent_frame_id="tractor", child_frame_id="trailer"),
            ]
        ),
        Log(timestamp=ts, level=Log.INFO, message="started", name="can-gateway"),
    ]
    return {type(m).DESCRIPTOR.full_name: m for m in msgs}
