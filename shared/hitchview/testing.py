"""Synthetic scenes and fixtures for tests and benchmarks, in one place.

Everything here is ground truth made independently of the BEV code: images are ray-cast (each
pixel's ray intersected with a plane), never produced through the BEV projection or its tables.
"""

from __future__ import annotations

import contextlib
import math
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cv2
import numpy as np
from numpy.typing import NDArray

from hitchview.config.vehicle import (
    SIM_VEHICLE_NAME,
    WHEEL_LOADER_NAME,
    VehicleConfig,
    load_vehicle,
    resolve_vehicle,
    shipped_vehicles_dir,
)
from hitchview.geometry.camera import make_camera

# Re-exported: the tests' reference poses, and the simulator's plane scenes the benchmarks share.
from hitchview.seed import SEED_ORIENTATIONS_DEG as SEED_ORIENTATIONS_DEG
from hitchview.sim.plane_scenes import BACKGROUND_GREY as BACKGROUND_GREY
from hitchview.sim.plane_scenes import MARKER_GREY as MARKER_GREY
from hitchview.sim.plane_scenes import MarkerScene as MarkerScene
from hitchview.sim.plane_scenes import RaycastImage as RaycastImage
from hitchview.sim.plane_scenes import marker_grid as marker_grid
from hitchview.sim.plane_scenes import raycast_plane_image as raycast_plane_image
from hitchview.sim.plane_scenes import true_body_transforms as true_body_transforms

# The shipped vehicles' files, resolved on first use (module __getattr__) as the CLI resolves them.
_SHIPPED_FILES = {"SIM_VEHICLE": SIM_VEHICLE_NAME, "WHEEL_LOADER": WHEEL_LOADER_NAME}
SIM_VEHICLE: Path
WHEEL_LOADER: Path
VEHICLES_DIR: Path


def __getattr__(name: str) -> Path:
    if name in _SHIPPED_FILES:
        return resolve_vehicle(_SHIPPED_FILES[name])
    if name == "VEHICLES_DIR":
        return shipped_vehicles_dir()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load_shipped(name: str) -> VehicleConfig:
    """'sim' (the sim tractor-trailer) or a shipped vehicle's name, e.g. 'wheel-loader'."""
    return load_vehicle(SIM_VEHICLE_NAME if name == "sim" else name)


def find_marker_centroids(
    bev_image: NDArray[np.uint8], threshold: int = (BACKGROUND_GREY + MARKER_GREY) // 2
) -> NDArray[np.float64]:
    """(M, 2) intensity-weighted centroids (column, row) of bright blobs in a BEV image."""
    grey = cv2.cvtColor(bev_image, cv2.COLOR_BGR2GRAY)
    count, labels, stats, _ = cv2.connectedComponentsWithStats((grey > threshold).astype(np.uint8))
    weights = np.clip(grey.astype(np.float64) - BACKGROUND_GREY, 0.0, None)
    centroids = []
    for k in range(1, count):
        x, y, w, h, _ = stats[k]
        pad = 2
        x0, y0 = max(x - pad, 0), max(y - pad, 0)
        x1, y1 = min(x + w + pad, grey.shape[1]), min(y + h + pad, grey.shape[0])
        wk = weights[y0:y1, x0:x1] * (cv2.dilate((labels[y0:y1, x0:x1] == k).astype(np.uint8), None) > 0)  # type: ignore[call-overload]  # cv2 takes kernel=None (3x3), its stubs do not
        total = wk.sum()
        if total <= 0:
            continue
        rr, cc = np.mgrid[y0:y1, x0:x1]
        centroids.append(((wk * cc).sum() / total, (wk * rr).sum() / total))
    return np.array(centroids).reshape(-1, 2)


def match_markers(
    expected_px: NDArray[np.float64], found_px: NDArray[np.float64], max_distance_px: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Distance (px) from each expected marker to its nearest found centroid, and whether it matched."""
    if found_px.shape[0] == 0:
        return np.full(expected_px.shape[0], math.inf), np.zeros(expected_px.shape[0], bool)
    d = np.linalg.norm(expected_px[:, None, :] - found_px[None, :, :], axis=-1).min(axis=1)
    return d, d <= max_distance_px


@dataclass(frozen=True)
class MarkerScore:
    """Per visible marker: distance (cm) to the nearest found centroid, matched or not, owner label."""

    error_cm: NDArray[np.float64]
    matched: NDArray[np.bool_]
    owner_labels: NDArray[np.uint8]


def score_markers(
    frame: Any,
    scene: MarkerScene,
    m_per_px: float,
    match_radius_m: float,
    marker_pixels: dict[str, NDArray[np.int64]] | None = None,
    min_marker_pixels: int = 0,
) -> MarkerScore:
    """Compare a rendered BevFrame's bright blobs with where the scene's markers must land.

    A marker is scored where the BEV is valid at its expected pixel and, given `marker_pixels`
    (camera id -> RaycastImage.marker_pixels), where the camera owning that pixel shows it on at
    least `min_marker_pixels` pixels (blend-zone pixels have no single owner and are skipped then).
    """
    xy1 = np.c_[scene.markers_xy, np.ones(len(scene.markers_xy))]
    expected_px = (frame.T_pix_from_bev @ xy1.T).T[:, :2]
    height, width = frame.valid.shape
    rows = np.clip(np.rint(expected_px[:, 1]).astype(int), 0, height - 1)
    cols = np.clip(np.rint(expected_px[:, 0]).astype(int), 0, width - 1)
    owner = frame.labels[rows, cols]
    visible = frame.valid[rows, cols] > 0
    if marker_pixels is not None:
        n_cams = len(frame.camera_ids)
        seen_px = np.zeros(len(owner), np.int64)
        for index, cam_id in enumerate(frame.camera_ids):
            mine = owner == index + 1
            seen_px[mine] = marker_pixels[cam_id][mine]
        visible &= (owner >= 1) & (owner <= n_cams) & (seen_px >= min_marker_pixels)
    found = find_marker_centroids(frame.image)
    distance_px, matched = match_markers(expected_px[visible], found, match_radius_m / m_per_px)
    return MarkerScore(distance_px * m_per_px * 100.0, matched, owner[visible])


# --- command-line and CAN log helpers ----------------------------------------------------------------


def run_command(argv: list[str]) -> int:
    """A `hitchview` command run as `hitchview.cli.main` runs it, but with its errors raised rather
    than printed, for tests that assert on them."""
    # Imported here: the CLI imports modules that import this one.
    from hitchview.cli import build_parser

    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def write_candump(path: Path, messages: list[can.Message], channel: str) -> None:
    """CAN frames as a `candump -L` log: `(stamp) channel ID#DATA` per line."""
    lines = [
        f"({m.timestamp:.6f}) {channel} {m.arbitration_id:08X}#{bytes(m.data).hex().upper()}\n"
        for m in messages
    ]
    path.write_text("".join(lines))


# --- ground-truth visibility -------------------------------------------------------------------------


def ground_seen_by(
    vehicle: VehicleConfig,
    camera_ids: tuple[str, ...] | list[str],
    bodies: dict[str, NDArray[np.float64]],
    edge_margin_px: float = 0.0,
) -> NDArray[np.bool_]:
    """(H, W) bool over the vehicle's BEV grid: where one of the cameras sees the ground.

    Each BEV pixel's point on each camera's own body plane (z_body = 0, straight below/above the
    pixel's bev x, y) is projected through the camera's lens model (independently of the BEV
    code): seen where it lies within the field of view (for a pinhole, in front) and at least
    `edge_margin_px` inside the image. bodies: T_bev_from_body by body, as true_body_transforms.
    """
    grid = vehicle.bev
    T_bev_from_pix = np.linalg.inv(grid.T_pix_from_bev)
    rows, cols = np.mgrid[0 : grid.height, 0 : grid.width].astype(np.float64)
    x = T_bev_from_pix[0, 0] * cols + T_bev_from_pix[0, 1] * rows + T_bev_from_pix[0, 2]
    y = T_bev_from_pix[1, 0] * cols + T_bev_from_pix[1, 1] * rows + T_bev_from_pix[1, 2]
    seen = np.zeros((grid.height, grid.width), bool)
    for camera_id in camera_ids:
        cam = vehicle.camera(camera_id)
        model = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height, cam.fov_deg)
        T_bev_from_body = bodies[cam.body]
        n, o = T_bev_from_body[:3, 2], T_bev_from_body[:3, 3]
        z = o[2] - (n[0] * (x - o[0]) + n[1] * (y - o[1])) / n[2]
        T_camera_from_bev = np.linalg.inv(T_bev_from_body @ cam.T_body_from_camera)
        points = np.stack([x, y, z], axis=-1) @ T_camera_from_bev[:3, :3].T + T_camera_from_bev[:3, 3]
        pixels, valid = model.project(points)
        m = edge_margin_px
        with np.errstate(invalid="ignore"):
            inside = (
                (pixels[..., 0] >= m)
                & (pixels[..., 0] <= cam.width - 1 - m)
                & (pixels[..., 1] >= m)
                & (pixels[..., 1] <= cam.height - 1 - m)
            )
        seen |= valid & inside
    return seen


# ---- visual estimator fixtures ------------------------------------------------------------------


def T_tractor_from_trailer_at(
    vehicle: VehicleConfig, R_tractor_from_trailer: NDArray[np.float64]
) -> NDArray[np.float64]:
    """4x4 trailer pose in the tractor for an articulation (the hitch: p = h + R (o + p_trailer))."""
    h = np.array(vehicle.hitch.position_in_tractor_m)
    o = np.array(vehicle.hitch.trailer_origin_in_hitch_m)
    T = np.eye(4)
    T[:3, :3] = R_tractor_from_trailer
    T[:3, 3] = h + R_tractor_from_trailer @ o
    return T


def projected_pair_points(
    vehicle: VehicleConfig,
    tractor_camera: str,
    trailer_camera: str,
    R_tractor_from_trailer: NDArray[np.float64],
    points_in_tractor: NDArray[np.float64],
    image_factor: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact pixels (N', 2) of tractor-frame points (N, 3) in both cameras (kept: seen by both).

    Independent of the estimator: the points go through each camera's lens model directly.
    """
    T_trailer = T_tractor_from_trailer_at(vehicle, R_tractor_from_trailer)
    pixels, seen = [], np.ones(len(points_in_tractor), bool)
    for cam_id, T_tractor_from_body in ((tractor_camera, np.eye(4)), (trailer_camera, T_trailer)):
        cam = vehicle.camera(cam_id)
        model = make_camera(cam.model, cam.K_matrix, cam.D_vector, cam.width, cam.height, cam.fov_deg)
        if image_factor != 1.0:
            model = model.scaled(image_factor)
        T_camera_from_tractor = np.linalg.inv(T_tractor_from_body @ cam.T_body_from_camera)
        points = points_in_tractor @ T_camera_from_tractor[:3, :3].T + T_camera_from_tractor[:3, 3]
        px, valid = model.project(points, inside_image_only=True)
        pixels.append(px)
        seen &= valid
    return pixels[0][seen], pixels[1][seen]


# --- a small disk -------------------------------------------------------------------------------------


@contextlib.contextmanager
def mounted_tmpfs(mount_point: Path, size: str) -> Iterator[str | None]:
    """A tmpfs of `size` (e.g. "2m") mounted on the existing folder `mount_point`, for tests of a
    full disk; yields None, or why it could not be mounted (not root: the caller skips). Unmounted
    (lazily, should a file still be open) on leaving."""
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount_point)],
        capture_output=True,
        text=True,
        check=False,
    )
    if mounted.returncode != 0:
        yield f"cannot mount a tmpfs on {mount_point} (needs root): {mounted.stderr.strip()}"
        return
    try:
        yield None
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], capture_output=True, check=False)
