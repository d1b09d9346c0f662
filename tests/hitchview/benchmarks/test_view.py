"""`hitchview bench view`'s parts: the generated drive, the RSS figures, the child's peak memory."""

from __future__ import annotations

import collections
import subprocess
import sys

import numpy as np
import pytest

from hitchview.adapters.images import decode_image
from hitchview.benchmarks.view import (
    START_STAMP_NS,
    DriveRates,
    by_quarter,
    stop_child,
    synthetic_messages,
)
from hitchview.core.vocabulary import NS_PER_S
from hitchview.geometry.rotations import matrix_from_quaternion_xyzw, rpy_deg_from_matrix
from hitchview.testing import load_shipped

VEHICLE = load_shipped("sim")


def test_the_drive_sends_each_key_at_its_rate_in_stamp_order() -> None:
    rates = DriveRates()
    seconds = 2.0
    counts: collections.Counter[str] = collections.Counter()
    stamps = []
    images = {}
    for stamp_ns, key, msg in synthetic_messages(VEHICLE, seconds, rates):
        counts[key.split("/", 2)[2]] += 1
        stamps.append(stamp_ns)
        if key.endswith("/image") and key not in images:
            images[key] = decode_image(msg.data)
        if key.endswith("orientation/fused"):
            last_fused = msg
    assert stamps == sorted(stamps) and stamps[0] == START_STAMP_NS
    assert stamps[-1] < START_STAMP_NS + seconds * NS_PER_S
    assert counts["imu/tractor/orientation"] == counts["imu/trailer/orientation"] == rates.imu_hz * seconds
    assert counts["orientation/fused"] == rates.fused_hz * seconds
    assert counts["articulation/visual"] == rates.visual_hz * seconds
    assert counts["bev/image"] == rates.bev_hz * seconds
    for cam in VEHICLE.cameras:
        assert counts[f"camera/{cam.id}/image"] == rates.camera_hz * seconds
        assert images[f"hitchview/{VEHICLE.name}/camera/{cam.id}/image"].shape == (cam.height, cam.width, 3)
    # The articulation follows the figure-8 sine; the fused message says so on SO(3).
    q = last_fused.relative.quaternion
    yaw_deg = rpy_deg_from_matrix(matrix_from_quaternion_xyzw(q.x, q.y, q.z, q.w))[2]
    t_s = (last_fused.stamp_ns - START_STAMP_NS) / NS_PER_S
    assert yaw_deg == pytest.approx(30.0 * np.sin(2 * np.pi * t_s / 40.0), abs=1e-6)


def test_the_quarters_hold_the_highest_sample_of_each() -> None:
    samples = [(0.5, 100.0), (1.0, 120.0), (3.0, 110.0), (5.5, 130.0), (7.9, 125.0), (9.0, 999.0)]
    assert by_quarter(samples, 0.0, 8.0) == [120.0, 110.0, 130.0, 125.0]
    assert by_quarter([], 0.0, 1.0) == [None, None, None, None]


def test_the_peak_memory_of_a_stopped_child_comes_from_wait4() -> None:
    # A child that holds 64 MB (touched, so resident) until it is told to stop.
    code = (
        "import time; b = bytearray(64 << 20); b[::4096] = b'x' * len(b[::4096]); "
        "print('ready', flush=True); time.sleep(60)"
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    try:
        assert child.stdout is not None and child.stdout.readline() == b"ready\n"
        status, peak_mb = stop_child(child, timeout_s=10.0)
    finally:
        if child.returncode is None:
            child.kill()
        if child.stdout is not None:
            child.stdout.close()
    assert status == -15  # SIGTERM
    assert peak_mb > 64.0
