"""`hitchview bench recorder`: the recorder's CPU per MB for each chunk compression, on real payloads.

The payloads are those of `bench e2e`: the wheel loader's six 1920x1080 cameras, JPEG quality 90, at
15 fps (the clip it caches; rendered once when missing), as `foxglove.CompressedImage` bytes. For
each compression (`zstd`, `lz4`, `none`) `seconds` of that traffic go through the recorder's writer
(`McapWriter`) into a temporary file, the chunk closed once per second of traffic as the recorder
does (`flush_period_s`), and the process CPU time is measured: CPU s per MB of payload, the cores
the stack's ~30 MB/s would take, and the file's size against the payloads (JPEG does not compress).
No fsync: it waits on the disk, it costs little CPU. The last line of --json is one JSON object.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Final, get_args

from hitchview.adapters.images import compressed_image
from hitchview.benchmarks.e2e import E2eBenchOptions, load_or_render_clip
from hitchview.config.vehicle import load_vehicle
from hitchview.core.vocabulary import NS_PER_S
from hitchview.msgs import codec
from hitchview.recording.mcap_writer import DEFAULT_CHUNK_SIZE_BYTES, Compression, McapWriter
from hitchview.transport import keys

__all__ = ["RecorderBenchOptions", "main", "measure"]

DEFAULT_SECONDS: Final = 8.0
BYTES_PER_MB: Final = 1e6
# The end-to-end stack's recorded traffic (six 1080p JPEG streams at 15 fps), MB/s.
STACK_MB_PER_S: Final = 30.0
T0_NS: Final = 1_700_000_000_000_000_000


@dataclass(frozen=True)
class RecorderBenchOptions:
    """seconds: of six-camera traffic written per compression; json: the last line one object."""

    seconds: float = DEFAULT_SECONDS
    json: bool = False

    def __post_init__(self) -> None:
        if self.seconds <= 0.0:
            raise ValueError(f"seconds {self.seconds}: expected > 0")


def measure(
    payloads: list[list[tuple[str, bytes]]],
    fps: float,
    seconds: float,
    compression: Compression,
    folder: Path,
) -> dict[str, float]:
    """Write `seconds` of frames (each a list of (key, payload)), looped, with one compression."""
    n_frames = round(seconds * fps)
    frames_per_flush = max(1, round(fps))
    path = folder / f"bench-{compression}.mcap"
    payload_bytes = 0
    with path.open("wb") as stream:
        writer = McapWriter(
            stream, library="bench", compression=compression, chunk_size_bytes=DEFAULT_CHUNK_SIZE_BYTES
        )
        started_cpu_s, started_s = time.process_time(), time.perf_counter()
        for index in range(n_frames):
            log_ns = T0_NS + round(index * NS_PER_S / fps)
            for key, payload in payloads[index % len(payloads)]:
                writer.write_encoded(key, "foxglove.CompressedImage", payload, log_ns)
                payload_bytes += len(payload)
            if (index + 1) % frames_per_flush == 0:
                writer.flush()
        writer.finish()
        stream.flush()
        cpu_s, wall_s = time.process_time() - started_cpu_s, time.perf_counter() - started_s
    file_bytes = path.stat().st_size
    path.unlink()
    mb = payload_bytes / BYTES_PER_MB
    return {
        "payload_mb": round(mb, 1),
        "cpu_ms_per_mb": round(1000.0 * cpu_s / mb, 2),
        "cores_at_30_mb_s": round(cpu_s / mb * STACK_MB_PER_S, 3),
        "mb_per_cpu_s": round(mb / cpu_s, 1) if cpu_s > 0 else float("inf"),
        "file_over_payload": round(file_bytes / payload_bytes, 4),
        "wall_s": round(wall_s, 2),
    }


def main(options: RecorderBenchOptions) -> int:
    e2e = E2eBenchOptions()
    clip, folder, cached = load_or_render_clip(e2e, load_vehicle(e2e.vehicle))
    print(f"bench recorder: clip {folder} ({'cached' if cached else 'rendered'})", file=sys.stderr)
    vehicle = e2e.vehicle
    payloads = [
        [
            (
                keys.camera_image(vehicle, cam),
                codec.encode(compressed_image(data, "jpeg", T0_NS + i, f"{cam}_optical")),
            )
            for cam, data in sorted(frame.items())
        ]
        for i, frame in enumerate(clip.frames)
    ]
    figures: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="hitchview-bench-recorder-") as tmp:
        for compression in get_args(Compression):
            figures[compression] = measure(payloads, clip.fps, options.seconds, compression, Path(tmp))
            f = figures[compression]
            print(
                f"{compression:>5}: {f['cpu_ms_per_mb']:7.2f} ms CPU per MB  "
                f"({f['cores_at_30_mb_s']:.3f} cores at {STACK_MB_PER_S:.0f} MB/s, "
                f"{f['mb_per_cpu_s']:.0f} MB per CPU s)  file/payload {f['file_over_payload']:.4f}  "
                f"[{f['payload_mb']:.0f} MB of 6 x 1080p JPEG]"
            )
    if options.json:
        print(json.dumps({"bench": "recorder", "seconds": options.seconds, "compression": figures}))
    return 0
