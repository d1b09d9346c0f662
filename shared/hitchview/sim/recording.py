"""Write a scenario into MCAP with the live system's keys and schemas, so replay plays it through services.

Channels (topic = the Zenoh key, message bytes = hitchview.msgs.encode(msg), schema from mcap_schema,
log_time = publish_time = the message's stamp):
- keys.camera_image(vehicle, cam_id): foxglove.CompressedImage, JPEG, frame_id = the camera's optical
  frame `<cam_id>_optical` (hitchview.adapters.calibration.camera_frame_id);
- keys.camera_calibration(vehicle, cam_id): foxglove.CameraCalibration of the camera as rendered
  (scaled intrinsics when --size changed the images), at the first frame and then at 1 Hz (the
  first frame at least CALIBRATION_PERIOD_NS after the previous calibration), as camera agents do;
- keys.tf(vehicle): foxglove.FrameTransforms body -> `<cam_id>_optical` for every camera (its
  mounting, as camera agents publish it), with each calibration;
- keys.can_frames(vehicle, bus): hitchview.v1.CanFrameBatch, the IMUs' J1939 frames in 10 ms batches;
- keys.truth_tf(vehicle): foxglove.FrameTransforms world->bev, bev->tractor, tractor->trailer;
- keys.truth_bev_image(vehicle): foxglove.CompressedImage, PNG with 4 channels (BGR + alpha =
  ground mask, 255 = ground), frame_id "bev", on the vehicle's BEV grid.
The vehicle config (YAML text, as rendered: scaled intrinsics when --size changed the images) is an
attachment `vehicle.yaml`; metadata `hitchview.sim` records the scenario.
"""

from __future__ import annotations

import heapq
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import can
import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from hitchview.adapters.calibration import camera_calibration, camera_frame_id
from hitchview.adapters.can import batch_from_messages
from hitchview.adapters.images import (
    DEFAULT_JPEG_QUALITY,
    compressed_image,
    encode_compressed_image,
    encode_png,
)
from hitchview.adapters.transforms import camera_transforms, frame_transform, transforms_by_frames
from hitchview.can.j1939 import frame_stamp_ns
from hitchview.core.vocabulary import (
    CAN_BATCH_PERIOD_NS,
    DEFAULT_CAN_BUS,
    FRAME_BEV,
    FRAME_TRACTOR,
    FRAME_TRAILER,
    FRAME_WORLD,
    NS_PER_S,
)
from hitchview.errors import DecodeError
from hitchview.msgs import codec
from hitchview.recording.mcap_writer import McapWriter
from hitchview.sim.motion import VehiclePose
from hitchview.sim.scenario import Scenario, SimFrame
from hitchview.transport import keys

MCAP_LIBRARY = "hitchview-sim"
JPEG_QUALITY = DEFAULT_JPEG_QUALITY
# Fast PNG compression: the truth BEV is large and written every frame.
PNG_COMPRESSION = 1
PROGRESS_WIDTH = 30
# The truth BEV's PNG: (h, w, BGR + alpha).
TRUTH_PNG_DIMS = 3
TRUTH_PNG_CHANNELS = 4
# Camera agents publish their calibration at 1 Hz (transport.keys); the simulator does the same.
CALIBRATION_PERIOD_NS = NS_PER_S


def truth_transforms(frame: SimFrame) -> codec.FrameTransforms:
    """world->bev, bev->tractor, tractor->trailer (the articulation with the hitch offset) at the frame."""
    return truth_transforms_at(frame.pose, frame.stamp_ns)


def truth_transforms_at(pose: VehiclePose, stamp_ns: int) -> codec.FrameTransforms:
    """`truth_transforms` of a pose at `stamp_ns` (the live simulator's, between rendered frames)."""
    T_tractor_from_trailer = np.linalg.inv(pose.T_world_from_tractor) @ pose.T_world_from_trailer
    msg = codec.FrameTransforms()
    msg.transforms.extend(
        [
            frame_transform(stamp_ns, FRAME_WORLD, FRAME_BEV, pose.T_world_from_bev),
            frame_transform(stamp_ns, FRAME_BEV, FRAME_TRACTOR, pose.T_bev_from(FRAME_TRACTOR)),
            frame_transform(stamp_ns, FRAME_TRACTOR, FRAME_TRAILER, T_tractor_from_trailer),
        ]
    )
    return msg


def pose_from_truth_transforms(msg: codec.FrameTransforms) -> tuple[int, VehiclePose]:
    """(stamp_ns, the true pose) of a `truth_transforms` message; DecodeError naming what it lacks."""
    found = transforms_by_frames(msg)
    chain = ((FRAME_WORLD, FRAME_BEV), (FRAME_BEV, FRAME_TRACTOR), (FRAME_TRACTOR, FRAME_TRAILER))
    missing = [f"{parent}->{child}" for parent, child in chain if (parent, child) not in found]
    if missing:
        raise DecodeError(f"truth transforms: no {', '.join(missing)}")
    (stamp_ns, T_world_from_bev), (_, T_bev_from_tractor), (_, T_tractor_from_trailer) = (
        found[link] for link in chain
    )
    T_world_from_tractor = T_world_from_bev @ T_bev_from_tractor
    return stamp_ns, VehiclePose(T_world_from_tractor, T_world_from_tractor @ T_tractor_from_trailer)


def encode_truth_png(image: NDArray[np.uint8], mask: NDArray[np.uint8]) -> bytes:
    """The truth BEV as PNG: BGR plus the ground mask as alpha (255 = ground)."""
    return encode_png(np.dstack([image, mask]), compression=PNG_COMPRESSION)


def decode_truth_png(data: bytes) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """(BGR image, ground mask) of `encode_truth_png`'s bytes; DecodeError unless a 4-channel PNG."""
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if decoded is None or decoded.ndim != TRUTH_PNG_DIMS or decoded.shape[2] != TRUTH_PNG_CHANNELS:
        raise DecodeError(f"truth BEV: expected a PNG with BGR and alpha ({len(data)} bytes)")
    return np.ascontiguousarray(decoded[..., :3]), np.ascontiguousarray(decoded[..., 3])


def can_batches(frames: list[can.Message], bus: str, start_ns: int) -> Iterator[codec.CanFrameBatch]:
    """Frames grouped into the gateway's 10 ms batches (stamp = the oldest frame's), empty ones skipped."""
    window: list[can.Message] = []
    window_index = None
    for frame in frames:
        index = (frame_stamp_ns(frame) - start_ns) // CAN_BATCH_PERIOD_NS
        if window and index != window_index:
            yield batch_from_messages(window, bus)
            window = []
        window.append(frame)
        window_index = index
    if window:
        yield batch_from_messages(window, bus)


def vehicle_yaml(scenario: Scenario) -> str:
    """The vehicle config as rendered (the cameras' size and intrinsics as in the images)."""
    data = scenario.vehicle.model_dump(mode="json", exclude_none=True)
    for cam_data, cam in zip(data["cameras"], scenario.raycaster.cameras, strict=True):
        cam_data["width"], cam_data["height"] = cam.config.width, cam.config.height
        cam_data["K"] = [list(row) for row in cam.config.K]
    return yaml.safe_dump(data, sort_keys=False)


@dataclass(frozen=True)
class WriteStats:
    frames: int
    messages: int
    seconds: float

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")


def _progress(done: int, total: int, stream: IO[str]) -> None:
    filled = PROGRESS_WIDTH * done // max(total, 1)
    stream.write(f"\r[{'#' * filled}{'.' * (PROGRESS_WIDTH - filled)}] {done}/{total} frames")
    if done == total:
        stream.write("\n")
    stream.flush()


def write_mcap(
    scenario: Scenario,
    path: str | Path,
    *,
    bus: str = DEFAULT_CAN_BUS,
    progress: bool | None = None,
) -> WriteStats:
    """Render the scenario into `path` (see the module docstring). progress None: only on a tty."""
    show = sys.stderr.isatty() if progress is None else progress
    vehicle = scenario.vehicle.name
    cfg = scenario.config
    started = time.perf_counter()
    with open(path, "wb") as stream, McapWriter(stream, library=MCAP_LIBRARY) as writer:
        writer.add_attachment(
            "vehicle.yaml", "application/yaml", vehicle_yaml(scenario).encode("utf-8"), cfg.start_stamp_ns
        )
        writer.add_metadata(
            "hitchview.sim",
            {
                "world": cfg.world,
                "manoeuvre": cfg.manoeuvre,
                "site": cfg.site,
                "seed": str(cfg.seed),
                "fps": repr(cfg.fps),
                "duration_s": repr(cfg.duration_s),
                "vehicle": vehicle,
            },
        )
        can_topic = keys.can_frames(vehicle, bus)
        # CAN batches interleave with the frames in stamp order.
        pending = list(can_batches(scenario.can_frames(), bus, cfg.start_stamp_ns))
        heapq.heapify(pending_keys := [(b.stamp_ns, i) for i, b in enumerate(pending)])
        total = scenario.frame_count
        # The cameras as rendered: their size and intrinsics are those of the images.
        cameras = {cam.config.id: cam.config for cam in scenario.raycaster.cameras}
        last_calibration_ns: int | None = None
        for frame in scenario.frames():
            while pending_keys and pending_keys[0][0] <= frame.stamp_ns:
                stamp_ns, i = heapq.heappop(pending_keys)
                writer.write(can_topic, pending[i], stamp_ns)
            if last_calibration_ns is None or frame.stamp_ns - last_calibration_ns >= CALIBRATION_PERIOD_NS:
                for cam_id, camera in cameras.items():
                    calibration = camera_calibration(camera, frame.stamp_ns)
                    writer.write(keys.camera_calibration(vehicle, cam_id), calibration, frame.stamp_ns)
                mounts = camera_transforms(list(cameras.values()), frame.stamp_ns)
                writer.write(keys.tf(vehicle), mounts, frame.stamp_ns)
                last_calibration_ns = frame.stamp_ns
            for cam_id, image in frame.images.items():
                frame_id = camera_frame_id(cameras[cam_id])
                msg = encode_compressed_image(image, "jpeg", frame.stamp_ns, frame_id, JPEG_QUALITY)
                writer.write(keys.camera_image(vehicle, cam_id), msg, frame.stamp_ns)
            writer.write(keys.truth_tf(vehicle), truth_transforms(frame), frame.stamp_ns)
            png = encode_truth_png(frame.truth_bev, frame.truth_mask)
            writer.write(
                keys.truth_bev_image(vehicle),
                compressed_image(png, "png", frame.stamp_ns, FRAME_BEV),
                frame.stamp_ns,
            )
            if show:
                _progress(frame.index + 1, total, sys.stderr)
        while pending_keys:
            stamp_ns, i = heapq.heappop(pending_keys)
            writer.write(can_topic, pending[i], stamp_ns)
        messages = writer.messages_written
    return WriteStats(scenario.frame_count, messages, time.perf_counter() - started)
