"""`hitchview render` given damaged images: exit status 2, one error line naming the file, no traceback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hitchview.adapters.images import encode_jpeg, encode_png
from hitchview.testing import SIM_VEHICLE, assert_one_line_error, fuzzed_inputs, load_shipped, run_cli

CAMERA = "cam1"
JPEG_QUALITY = 90
FUZZ_CASES = 12
FUZZ_SEED = 15
POSES = ["--tractor-rpy", "0", "0", "0", "--trailer-rpy", "0", "0", "0"]


def camera_image(camera_id: str) -> np.ndarray:
    """A random BGR image of the sim vehicle's camera size."""
    cam = load_shipped("sim-tractor-trailer").camera(camera_id)
    return np.random.default_rng(FUZZ_SEED).integers(0, 256, (cam.height, cam.width, 3), np.uint8)


@pytest.mark.parametrize("encoding", ["jpeg", "png"])
def test_damaged_image_is_one_error_line(tmp_path: Path, encoding: str) -> None:
    image = camera_image(CAMERA)
    valid = encode_jpeg(image, JPEG_QUALITY) if encoding == "jpeg" else encode_png(image)
    for i, (kind, data) in enumerate(fuzzed_inputs(valid, FUZZ_CASES, FUZZ_SEED)):
        if kind == "byte flips":  # flipped pixel data may decode: then it renders
            continue
        path = tmp_path / f"damaged{i}.{encoding}"
        path.write_bytes(data)
        argv = [
            "render",
            str(SIM_VEHICLE),
            "--image",
            f"{CAMERA}={path}",
            *POSES,
            "--out",
            str(tmp_path / "o.png"),
        ]
        assert_one_line_error(run_cli(argv), f"--image {CAMERA}={path}: ")
