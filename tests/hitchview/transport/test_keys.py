"""The key layout: builders, one schema per key, and the README table."""

from __future__ import annotations

from pathlib import Path

import pytest

from hitchview.msgs import codec
from hitchview.transport import keys

VEHICLE = "truck1"
README = Path(__file__).resolve().parents[3] / "schemas" / "README.md"
TABLE_BEGIN = "<!-- keys:begin -->\n"
TABLE_END = "<!-- keys:end -->"


def test_builders() -> None:
    assert keys.camera_image(VEHICLE, "cam3") == "hitchview/truck1/camera/cam3/image"
    assert keys.camera_calibration(VEHICLE, "cam3") == "hitchview/truck1/camera/cam3/calibration"
    assert keys.can_frames(VEHICLE, "can0") == "hitchview/truck1/can/can0/frames"
    assert keys.imu_orientation(VEHICLE, "trailer") == "hitchview/truck1/imu/trailer/orientation"
    assert keys.articulation_visual(VEHICLE) == "hitchview/truck1/articulation/visual"
    assert keys.orientation_fused(VEHICLE) == "hitchview/truck1/orientation/fused"
    assert keys.bev_image(VEHICLE) == "hitchview/truck1/bev/image"
    assert keys.bev_metadata(VEHICLE) == "hitchview/truck1/bev/metadata"
    assert keys.tf(VEHICLE) == "hitchview/truck1/tf"
    assert keys.health(VEHICLE, "can-gateway") == "hitchview/truck1/health/can-gateway"
    assert keys.log(VEHICLE, "bev-renderer") == "hitchview/truck1/log/bev-renderer"
    assert keys.all_keys(VEHICLE) == "hitchview/truck1/**"


def test_schema_for_key() -> None:
    assert keys.schema_for_key(keys.imu_orientation(VEHICLE, "tractor")) is codec.ImuOrientation
    assert keys.schema_for_key(keys.camera_image(VEHICLE, "cam1")) is codec.CompressedImage
    assert keys.schema_for_key(keys.bev_image(VEHICLE)) is codec.CompressedImage
    assert keys.schema_for_key(keys.bev_metadata(VEHICLE)) is codec.BevFrameMetadata
    assert keys.schema_for_key(keys.tf(VEHICLE)) is codec.FrameTransforms
    # A wildcard in place of a parameter still names one schema.
    assert keys.schema_for_key(keys.camera_image("*", "*")) is codec.CompressedImage


def test_every_spec_names_a_registered_schema_and_round_trips() -> None:
    for spec in keys.KEY_SPECS:
        values = {name: ("tractor" if name == "body" else "x1") for name in spec.params}
        key = spec.key(**values)
        assert keys.is_concrete(key)
        assert keys.find_spec(key) is spec
        assert codec.schema_class(spec.schema).DESCRIPTOR.full_name == spec.schema


def test_patterns_are_distinct() -> None:
    patterns = [spec.pattern for spec in keys.KEY_SPECS]
    assert len(set(patterns)) == len(patterns)


@pytest.mark.parametrize(
    "key",
    [
        "hitchview/truck1/camera/cam1",
        "hitchview/truck1/camera/cam1/*",
        "hitchview/truck1/**",
        "hitchview/truck1/imu/hitch/orientation",
        "other/truck1/tf",
    ],
)
def test_keys_outside_the_layout(key: str) -> None:
    with pytest.raises(KeyError, match="not in the hitchview key layout"):
        keys.schema_for_key(key)


@pytest.mark.parametrize(
    "build",
    [
        lambda: keys.imu_orientation(VEHICLE, "hitch"),
        lambda: keys.camera_image(VEHICLE, "cam/1"),
        lambda: keys.camera_image("", "cam1"),
        lambda: keys.health(VEHICLE, "a$b"),
        lambda: keys.all_keys("a/b"),
    ],
)
def test_invalid_parameters(build: object) -> None:
    with pytest.raises(ValueError, match="invalid"):
        build()  # type: ignore[operator]


def test_is_concrete() -> None:
    assert keys.is_concrete(keys.tf(VEHICLE))
    assert not keys.is_concrete(keys.camera_image(VEHICLE, "*"))
    assert not keys.is_concrete(keys.all_keys(VEHICLE))


def test_readme_table_matches_layout() -> None:
    if not README.is_file():
        pytest.skip(f"{README} not found (not a source checkout)")
    text = README.read_text(encoding="utf-8")
    begin = text.index(TABLE_BEGIN) + len(TABLE_BEGIN)
    end = text.index(TABLE_END)
    assert text[begin:end] == keys.markdown_table(), "update schemas/README.md from keys.markdown_table()"


def test_alive_is_a_liveliness_token_without_schema() -> None:
    key = keys.alive(VEHICLE, "can-gateway")
    assert key == "hitchview/truck1/alive/can-gateway"
    assert keys.is_liveliness(key) and keys.is_liveliness(keys.alive(VEHICLE, "*"))
    assert not keys.is_liveliness(keys.health(VEHICLE, "can-gateway"))
    # Not a data key: no schema to publish or decode with, and it says why.
    with pytest.raises(KeyError, match="liveliness token"):
        keys.schema_for_key(key)
    with pytest.raises(ValueError, match="invalid"):
        keys.alive(VEHICLE, "a/b")
    all_patterns = [spec.pattern for spec in (*keys.KEY_SPECS, *keys.LIVELINESS_SPECS)]
    assert len(set(all_patterns)) == len(all_patterns)
    assert "`hitchview/<vehicle>/alive/<service>` | (no payload)" in keys.markdown_table()
