"""The live view over a real Zenoh router on 127.0.0.1, written to `.rrd` files that rerun reads back."""

from __future__ import annotations

import json
import subprocess
import sys
import urllib.request
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from google.protobuf.message import Message

import hitchview
import hitchview.view
from hitchview.adapters.images import compressed_image
from hitchview.benchmarks.view import START_STAMP_NS, fused_message, synthetic_messages
from hitchview.cli import main
from hitchview.config.vehicle import SIM_VEHICLE_NAME
from hitchview.geometry.rotations import matrix_from_quaternion_xyzw, matrix_from_rpy_deg
from hitchview.msgs import CompressedImage
from hitchview.testing import load_shipped
from hitchview.transport import Publisher, keys
from hitchview.transport.pubsub import encoding_for
from hitchview.transport.testing import free_port, lossless_publisher, wait_until
from hitchview.view import RERUN_MISSING, ViewSettings, import_viewer

rr = pytest.importorskip("rerun")
viewer_module = import_viewer()

VEHICLE = load_shipped("sim")
DRIVE_S = 2.0
# Delivery of a few hundred messages through the router on a loaded machine.
DELIVERY_S = 10.0
RERUN_CLI = Path(sys.executable).with_name("rerun")


def _settings(**overrides: Any) -> ViewSettings:
    # A deep queue: the test checks the rate limits, not the drops of a slow logging thread.
    return ViewSettings(vehicle=SIM_VEHICLE_NAME, **{"queue_depth": 10_000, **overrides})


def _publish(session: zenoh.Session, messages: Iterable[tuple[int, str, Message]]) -> int:
    """Publish every message (blocking under congestion, so none is lost); the number sent."""
    publishers: dict[str, Publisher[Any]] = {}
    sent = 0
    for _stamp, key, msg in messages:
        publisher = publishers.get(key)
        if publisher is None:
            publisher = publishers[key] = lossless_publisher(session, key, type(msg))
            assert publisher.wait_for_subscribers(DELIVERY_S), key
        publisher.put(msg)
        sent += 1
    return sent


def _chunks(path: Path) -> list[Any]:
    return list(rr.chunk.RrdReader(path).stream())


def _view_names(path: Path) -> set[str]:
    reader = rr.chunk.RrdReader(path)
    (blueprint,) = reader.blueprints()
    names: set[str] = set()
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            names.update(
                name for row in batch.column("ViewBlueprint:display_name").to_pylist() for name in row
            )
    return names


def _temporal_rows(chunks: list[Any], entity: str, column: str) -> int:
    """Rows of `entity` on the timeline that carry `column` (e.g. 'EncodedImage:blob')."""
    return sum(
        chunk.num_rows
        for chunk in chunks
        if chunk.entity_path == f"/{entity}"
        and not chunk.is_static
        and column in chunk.to_record_batch().schema.names
    )


def _values(chunks: list[Any], entity: str, column: str) -> list[Any]:
    out: list[Any] = []
    for chunk in chunks:
        if chunk.entity_path == f"/{entity}" and not chunk.is_static:
            batch = chunk.to_record_batch()
            if column in batch.schema.names:
                out.extend(batch.column(column).to_pylist())
    return out


def test_the_view_of_a_drive_has_every_entity_at_its_rate_and_counts_what_it_dropped(
    connect: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    rrd = tmp_path / "drive.rrd"
    viewer = viewer_module.Viewer(connect(), VEHICLE, _settings(), viewer_module.SaveTarget(rrd))
    try:
        sent = _publish(connect(), synthetic_messages(VEHICLE, DRIVE_S))
        assert wait_until(lambda: viewer.counters()["received"] == sent, DELIVERY_S)
    finally:
        viewer.close()
    counters = viewer.counters()
    chunks = _chunks(rrd)
    entities = {chunk.entity_path for chunk in chunks}
    cam1 = VEHICLE.camera("cam1")
    for entity in (
        "world",
        "world/tractor/box",
        "world/trailer/box",
        "world/tractor",
        "world/trailer",
        "world/tractor/cam1",
        "world/trailer/cam4/image",
        "bev/image",
        "plots/tractor/roll",
        "plots/trailer/yaw",
        "plots/articulation/yaw/fused",
        "plots/articulation/yaw/visual",
        "plots/articulation/yaw/imu",
        "plots/fusion/yaw_bias",
        "log/fusion",
    ):
        assert f"/{entity}" in entities, entity

    # 2 s of 15 Hz frames at 2 Hz per camera and 4 Hz for the BEV; the rest dropped and counted.
    assert _temporal_rows(chunks, f"world/{cam1.body}/cam1/image", "EncodedImage:blob") == 4
    assert counters["cam1_rate_dropped"] == 30 - 4
    assert counters["camera_logged"] == 4 * len(VEHICLE.cameras)
    assert _temporal_rows(chunks, "bev/image", "EncodedImage:blob") == 8
    assert counters["bev_rate_dropped"] == 30 - 8
    # Poses at 10 Hz of the 50 Hz fused orientation; the series at full rate.
    assert _temporal_rows(chunks, "world/trailer", "Transform3D:translation") == 20
    assert counters["pose_rate_dropped"] == 100 - 20
    assert _temporal_rows(chunks, "plots/tractor/yaw", "Scalars:scalars") == 200
    assert _temporal_rows(chunks, "plots/articulation/yaw/fused", "Scalars:scalars") == 100
    assert _temporal_rows(chunks, "plots/articulation/yaw/visual", "Scalars:scalars") == 10
    assert _temporal_rows(chunks, "plots/articulation/yaw/imu", "Scalars:scalars") == 200
    assert counters["dropped_malformed"] == 0
    assert not any(name.endswith("_dropped_queue") for name in counters)
    # The default layout travels in the file: the 3D bodies, the BEV, each camera, the seed's plots.
    assert {"bodies", "BEV", "cam1", "articulation yaw (Fig. 4.7)", "yaw and bias (Fig. 4.1)"} <= _view_names(
        rrd
    )
    # The rerun CLI reads it, too (`verify` wants the footer that the view leaves out by default).
    if RERUN_CLI.exists():
        result = subprocess.run([str(RERUN_CLI), "rrd", "stats", str(rrd)], capture_output=True, text=True)
        assert result.returncode == 0, result.stderr
        assert "num_chunks" in result.stdout


def test_the_boxes_stand_where_the_articulation_puts_the_bodies(
    connect: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    rrd = tmp_path / "pose.rrd"
    R_bev_from_tractor = matrix_from_rpy_deg(5.0, 0.0, 0.0)
    # The conventions' example articulation: 10 deg roll, 30 deg yaw (ZYX, on SO(3)).
    R_tractor_from_trailer = matrix_from_rpy_deg(10.0, 0.0, 30.0)
    msg = fused_message(START_STAMP_NS, R_tractor_from_trailer, R_bev_from_tractor, yaw_bias_deg=1.5)
    # With the footer: rerun's own verification passes.
    viewer = viewer_module.Viewer(
        connect(), VEHICLE, _settings(rrd_footer=True), viewer_module.SaveTarget(rrd)
    )
    try:
        _publish(connect(), [(START_STAMP_NS, f"hitchview/{VEHICLE.name}/orientation/fused", msg)])
        assert wait_until(lambda: viewer.counters().get("pose_logged", 0) == 1, DELIVERY_S)
    finally:
        viewer.close()
    if RERUN_CLI.exists():
        result = subprocess.run([str(RERUN_CLI), "rrd", "verify", str(rrd)], capture_output=True, text=True)
        assert result.returncode == 0, result.stderr
    chunks = _chunks(rrd)

    def pose(body: str) -> tuple[np.ndarray, np.ndarray]:
        # One row, one instance each.
        ((translation,),) = _values(chunks, f"world/{body}", "Transform3D:translation")
        ((quaternion,),) = _values(chunks, f"world/{body}", "Transform3D:quaternion")
        return np.array(translation), matrix_from_quaternion_xyzw(*quaternion)

    # Worked out by hand from the vehicle file: the trailer's origin sits trailer_origin_in_hitch_m
    # behind the hitch, turned by the articulation about the hitch, all tilted by the tractor's roll.
    hitch = np.array(VEHICLE.hitch.position_in_tractor_m)
    trailer_origin_in_hitch = np.array(VEHICLE.hitch.trailer_origin_in_hitch_m)
    expected_trailer = R_bev_from_tractor @ (hitch + R_tractor_from_trailer @ trailer_origin_in_hitch)
    translation, R = pose("trailer")
    assert np.allclose(translation, expected_trailer, atol=1e-5)
    assert np.allclose(R, R_bev_from_tractor @ R_tractor_from_trailer, atol=1e-6)
    # A positive (leftward) articulation yaw swings the trailer's rear body to the right (-y).
    assert translation[1] < -1.0
    translation, R = pose("tractor")
    assert np.allclose(translation, 0.0, atol=1e-9)
    assert np.allclose(R, R_bev_from_tractor, atol=1e-6)
    # The plots carry the same articulation, and the bias.
    (yaw_deg,) = _values(chunks, "plots/articulation/yaw/fused", "Scalars:scalars")
    assert yaw_deg == pytest.approx([30.0])
    (roll_deg,) = _values(chunks, "plots/articulation/roll/fused", "Scalars:scalars")
    assert roll_deg == pytest.approx([10.0])
    (bias_deg,) = _values(chunks, "plots/fusion/yaw_bias", "Scalars:scalars")
    assert bias_deg == pytest.approx([1.5])


def test_hitchview_view_saves_for_its_duration_and_prints_its_counters(
    router_endpoint: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rrd = tmp_path / "out" / "view.rrd"
    argv = ["view", "--connect", router_endpoint, "--vehicle", SIM_VEHICLE_NAME, "--save", str(rrd)]
    assert main([*argv, "--duration", "1"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    counters = json.loads(line)
    assert counters["view"] == rrd.as_posix()
    assert counters["received"] == 0
    entities = {chunk.entity_path for chunk in _chunks(rrd)}
    assert {"/world/tractor/box", "/world/trailer/cam4/image"} <= entities
    # Again with --keep-existing (what `hitchview up --rerun` passes): the first file stays as it was.
    first = rrd.read_bytes()
    assert main([*argv, "--keep-existing", "--duration", "0.2"]) == 0
    assert (
        json.loads(capsys.readouterr().out.strip().splitlines()[-1])["view"]
        == (rrd.parent / "view-1.rrd").as_posix()
    )
    assert rrd.read_bytes() == first and (rrd.parent / "view-1.rrd").stat().st_size > 0


def test_serving_answers_with_the_web_viewer_from_the_wheel(connect: Callable[[], zenoh.Session]) -> None:
    web_port = free_port()
    target = viewer_module.ServeTarget(grpc_port=free_port(), web_port=web_port)
    viewer = viewer_module.Viewer(connect(), VEHICLE, _settings(), target)
    try:
        assert viewer.server_uri is not None and viewer.server_uri.startswith("rerun+http://")
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=DELIVERY_S) as response:
            page = response.read().decode("utf-8", errors="replace")
        assert "web viewer" in page.lower()
    finally:
        viewer.close()


def test_a_bad_save_name_and_a_bad_memory_limit_are_one_line_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["view", "--save", str(tmp_path / "view.mcap")]) == 2
    assert "expected a file name ending in .rrd" in capsys.readouterr().err
    settings = tmp_path / "view.yaml"
    settings.write_text("vehicle: sim-tractor-trailer\nserver_memory_limit: lots\n", encoding="utf-8")
    assert main(["view", "--save", str(tmp_path / "v.rrd"), "--settings", str(settings)]) == 2
    err = capsys.readouterr().err
    assert "server_memory_limit" in err and str(settings) in err and "Traceback" not in err


def test_without_rerun_the_command_says_to_install_the_extra(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` raises ImportError
    monkeypatch.delitem(sys.modules, "hitchview.view.viewer", raising=False)
    monkeypatch.delattr(hitchview.view, "viewer", raising=False)
    # An endpoint nobody listens on: the error must come before any connection is tried.
    argv = ["view", "--connect", f"tcp/127.0.0.1:{free_port()}", "--save", str(tmp_path / "v.rrd")]
    assert main([*argv, "--duration", "0"]) == 2
    err = capsys.readouterr().err
    assert RERUN_MISSING in err and "install hitchview[view]" in err


def test_malformed_messages_and_undecodable_images_are_dropped_and_counted(
    connect: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    viewer = viewer_module.Viewer(
        connect(), VEHICLE, _settings(), viewer_module.SaveTarget(tmp_path / "bad.rrd")
    )
    try:
        session = connect()
        fused_key = keys.orientation_fused(VEHICLE.name)
        garbage = session.declare_publisher(fused_key, encoding=encoding_for("hitchview.v1.FusedOrientation"))
        image = Publisher(session, keys.camera_image(VEHICLE.name, "cam1"), CompressedImage)
        assert image.wait_for_subscribers(DELIVERY_S)
        garbage.put(b"\xff\x00 not protobuf")
        image.put(compressed_image(b"\xff\xd8\xff not really a JPEG", "jpeg", START_STAMP_NS, "cam1_optical"))
        assert wait_until(
            lambda: (
                viewer.counters()["dropped_malformed"] == 1
                and viewer.counters().get("camera_undecodable") == 1
            ),
            DELIVERY_S,
        )
    finally:
        viewer.close()
    assert viewer.counters().get("camera_logged", 0) == 0
