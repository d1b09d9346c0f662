"""The committed generated code equals a fresh protoc run, and imports as a package."""

from __future__ import annotations

import importlib

import pytest

from hitchview.msgs import build


def test_committed_code_is_fresh() -> None:
    pytest.importorskip("grpc_tools.protoc", reason="grpcio-tools (dev extra) not installed")
    if not (build.SCHEMAS_DIR / build.PROTO_PACKAGE_PATH).is_dir():
        pytest.skip(f"schemas not found at {build.SCHEMAS_DIR} (not a source checkout)")
    fresh = build.generate()
    assert fresh, "protoc generated nothing"
    assert build.stale_files(fresh, build.committed()) == [], "run `hitchview schemas`"


def test_one_module_pair_per_proto() -> None:
    if not (build.SCHEMAS_DIR / build.PROTO_PACKAGE_PATH).is_dir():
        pytest.skip("schemas not found (not a source checkout)")
    stems = {p.stem for p in build.proto_files()}
    expected = {f"{stem}{suffix}" for stem in stems for suffix in build.GENERATED_SUFFIXES}
    assert set(build.committed()) == expected


def test_generated_imports_are_package_imports() -> None:
    for name, text in build.committed().items():
        assert f"from {build.PROTO_IMPORT_PACKAGE} import" not in text, name
        if name.endswith(".py"):
            importlib.import_module(f"{build.PYTHON_PACKAGE}.{name.removesuffix('.py')}")


def test_postprocess_rewrites_cross_file_imports() -> None:
    source = "from hitchview.v1 import common_pb2 as hitchview_dot_v1_dot_common__pb2\n"
    assert build.postprocess(source) == (
        "from hitchview.msgs.v1 import common_pb2 as hitchview_dot_v1_dot_common__pb2\n"
    )
