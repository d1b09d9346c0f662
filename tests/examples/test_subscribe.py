"""examples/subscribe.py: a third-party process reads the fused orientation and the BEV over Zenoh."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import zenoh

from hitchview.adapters.images import encode_compressed_image
from hitchview.adapters.transforms import rotation_message
from hitchview.core.vocabulary import FRAME_BEV, FRAME_TRACTOR, FRAME_TRAILER, now_ns
from hitchview.geometry.rotations import matrix_from_rpy_deg
from hitchview.msgs import codec
from hitchview.transport import keys
from hitchview.transport.pubsub import Publisher

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "subscribe.py"
VEHICLE = "sim-tractor-trailer"


def test_the_example_imports_only_zenoh_and_the_message_classes() -> None:
    tree = ast.parse(EXAMPLE.read_text())
    modules = {
        (node.module if isinstance(node, ast.ImportFrom) and node.module else alias.name).split(".")[0]
        for node in ast.walk(tree)
        if isinstance(node, ast.Import | ast.ImportFrom)
        for alias in node.names
    }
    third_party = modules - set(sys.stdlib_module_names) - {"__future__"}
    assert third_party <= {"zenoh", "foxglove_schemas_protobuf", "hitchview"}
    hitchview_imports = [
        node.module
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module.startswith("hitchview")
    ]
    assert all(module.startswith("hitchview.msgs.v1.") for module in hitchview_imports)


def test_the_example_prints_fused_orientations_and_bev_images(
    router_endpoint: str, connect: Callable[[], zenoh.Session]
) -> None:
    session = connect()
    fused_pub = Publisher(session, keys.orientation_fused(VEHICLE), codec.FusedOrientation)
    bev_pub = Publisher(session, keys.bev_image(VEHICLE), codec.CompressedImage)
    stop = threading.Event()

    def publish() -> None:
        image = np.full((64, 64, 3), 128, np.uint8)
        while not stop.is_set():
            stamp = now_ns()
            msg = codec.FusedOrientation(
                stamp_ns=stamp, frame_id=FRAME_TRACTOR, child_frame_id=FRAME_TRAILER,
                status=codec.FusedOrientation.STATUS_OK,
            )  # fmt: skip
            msg.relative.CopyFrom(rotation_message(matrix_from_rpy_deg(0.0, 0.0, 12.5)))
            msg.tractor_in_bev.CopyFrom(rotation_message(np.eye(3)))
            msg.trailer_in_bev.CopyFrom(rotation_message(matrix_from_rpy_deg(0.0, 0.0, 12.5)))
            fused_pub.put(msg)
            bev_pub.put(encode_compressed_image(image, "jpeg", stamp, FRAME_BEV))
            stop.wait(0.05)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        result = subprocess.run(
            [sys.executable, str(EXAMPLE), "--router", router_endpoint, "--vehicle", VEHICLE, "--count", "3",
             "--timeout", "30"],
            capture_output=True, text=True, timeout=60, env=dict(os.environ),
        )  # fmt: skip
    finally:
        stop.set()
        thread.join()
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert sum(line.startswith("bev ") and "jpeg" in line for line in lines) == 3
    assert any(line.startswith("fused ") and "12.50 deg, ok" in line for line in lines)
