"""The live view's settings: how often each kind of entity is logged, image sizes, the memory bound.

A `ViewSettings` is a `ServiceSettings` (vehicle, router, connect_timeout_s) so that `hitchview view`
connects as every service does, and a YAML file (`hitchview view --settings FILE`) sets the rest.
Rates are in the messages' own time (their capture stamps), not the wall clock: a replay at 10x
logs as many images per recorded second as a live run, so the `.rrd` of an hour is the same size
whatever the replay rate. A rate of None logs every message (the default for the time series).
"""

from __future__ import annotations

import re

from pydantic import Field, field_validator

from hitchview.config.vehicle import SIM_VEHICLE_NAME
from hitchview.service.settings import ServiceSettings

__all__ = ["MEMORY_LIMIT_RE", "ViewSettings"]

# What rerun takes as a memory limit: an absolute size ("512MiB", "2GB") or a share of the RAM ("25%").
MEMORY_LIMIT_RE = re.compile(r"^\d+(\.\d+)?\s*(B|kB|KB|MB|GB|TB|KiB|MiB|GiB|TiB|%)$")


class ViewSettings(ServiceSettings):
    """What the viewer logs and how much (see the module docstring).

    vehicle: as every service's, defaulting to the simulated tractor-trailer.

    camera_hz / bev_hz / pose_hz: the most images per camera, BEV images and body poses logged per
    second of stamp time. scalar_hz: the same for each time series; None logs every sample.
    camera_max_width_px / bev_max_width_px: images are decoded at the smallest of the JPEG decode
    scales (1/1, 1/2, 1/4, 1/8) that fits this width, then re-encoded as JPEG at jpeg_quality.
    queue_depth: images (and, in a queue of their own, poses) waiting for the logging thread; when
    full the oldest is dropped (counted). scalar_flush_s: wall time between the batched sends of
    the time series.
    server_memory_limit: what the gRPC server of `--serve` buffers for late viewers before it
    drops the oldest data (rerun's syntax: "512MiB", "25%").
    rrd_footer: write the `.rrd` footer (a chunk manifest for fast random access). rerun keeps the
    manifest in memory until the file closes, so it grows with the run; off keeps memory flat over
    hours, and the file stays valid (`rerun rrd optimize` adds a footer later).
    frustum_depth_m: how far the camera frustums reach in the 3D view.
    """

    vehicle: str = Field(default=SIM_VEHICLE_NAME, min_length=1)
    camera_hz: float | None = Field(default=2.0, gt=0.0)
    bev_hz: float | None = Field(default=4.0, gt=0.0)
    pose_hz: float | None = Field(default=10.0, gt=0.0)
    scalar_hz: float | None = Field(default=None, gt=0.0)
    camera_max_width_px: int = Field(default=480, gt=0)
    bev_max_width_px: int = Field(default=512, gt=0)
    jpeg_quality: int = Field(default=75, ge=1, le=100)
    queue_depth: int = Field(default=32, ge=1)
    scalar_flush_s: float = Field(default=0.5, gt=0.0)
    server_memory_limit: str = "512MiB"
    rrd_footer: bool = False
    frustum_depth_m: float = Field(default=0.6, gt=0.0)

    @field_validator("server_memory_limit")
    @classmethod
    def _memory_limit(cls, value: str) -> str:
        if not MEMORY_LIMIT_RE.match(value.strip()):
            raise ValueError(
                f"expected a size such as '512MiB', '2GB' or a share of the RAM such as '25%', got {value!r}"
            )
        return value.strip()
