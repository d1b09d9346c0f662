"""Regenerate the committed protobuf code (`hitchview schemas [--check]`, `make schemas`).

Reads `schemas/hitchview/v1/*.proto` (repository root, found from this file's location, never the
cwd) and writes `*_pb2.py` / `*_pb2.pyi` into `shared/hitchview/msgs/v1/`.

protoc names a cross-file import after the .proto path (`from hitchview.v1 import common_pb2`), but
the generated modules live in the package `hitchview.msgs.v1`; `postprocess` rewrites those imports.
Keeping the .proto layout `hitchview/v1/` keeps the descriptor file names (and so the MCAP schema
data) independent of where the Python code lives.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

MSGS_DIR = Path(__file__).resolve().parent
# shared/hitchview/msgs -> repository root.
REPO_ROOT = MSGS_DIR.parents[2]
SCHEMAS_DIR = REPO_ROOT / "schemas"
# Proto package directory (relative to SCHEMAS_DIR) and the Python package its code goes into.
PROTO_PACKAGE_PATH = Path("hitchview") / "v1"
PROTO_IMPORT_PACKAGE = "hitchview.v1"
PYTHON_PACKAGE = "hitchview.msgs.v1"
OUTPUT_DIR = MSGS_DIR / "v1"
GENERATED_SUFFIXES = ("_pb2.py", "_pb2.pyi")


def proto_files(schemas_dir: Path = SCHEMAS_DIR) -> list[Path]:
    """The .proto files of the package, relative to `schemas_dir`, sorted (stable output)."""
    package_dir = schemas_dir / PROTO_PACKAGE_PATH
    return sorted(path.relative_to(schemas_dir) for path in package_dir.glob("*.proto"))


def postprocess(source: str) -> str:
    """Rewrite protoc's `from hitchview.v1 import x_pb2` into package imports of hitchview.msgs.v1."""
    return source.replace(f"from {PROTO_IMPORT_PACKAGE} import ", f"from {PYTHON_PACKAGE} import ")


def generate(schemas_dir: Path = SCHEMAS_DIR) -> dict[str, str]:
    """Run protoc on every schema; return {generated file name: post-processed text}.

    Raises RuntimeError with protoc's message when it fails (syntax error, missing import).
    """
    protos = proto_files(schemas_dir)
    if not protos:
        raise RuntimeError(f"no .proto files under {schemas_dir / PROTO_PACKAGE_PATH}")
    with tempfile.TemporaryDirectory(prefix="hitchview-protoc-") as tmp:
        command = [
            sys.executable,
            "-m",
            "grpc_tools.protoc",
            f"--proto_path={schemas_dir}",
            f"--python_out={tmp}",
            f"--pyi_out={tmp}",
            *(str(p) for p in protos),
        ]
        result = subprocess.run(command, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            raise RuntimeError(f"protoc failed ({result.returncode}): {result.stderr.strip()}")
        generated_dir = Path(tmp) / PROTO_PACKAGE_PATH
        return {
            path.name: postprocess(path.read_text(encoding="utf-8"))
            for path in sorted(generated_dir.iterdir())
            if path.name.endswith(GENERATED_SUFFIXES)
        }


def committed(output_dir: Path = OUTPUT_DIR) -> dict[str, str]:
    """The generated files currently in `output_dir`: {file name: text}."""
    return {
        path.name: path.read_text(encoding="utf-8")
        for path in sorted(output_dir.iterdir())
        if path.name.endswith(GENERATED_SUFFIXES)
    }


def stale_files(fresh: dict[str, str], current: dict[str, str]) -> list[str]:
    """Names of generated files that are missing, extra or different in `current`, sorted."""
    return sorted(name for name in set(fresh) | set(current) if fresh.get(name) != current.get(name))


def write(files: dict[str, str], output_dir: Path = OUTPUT_DIR) -> None:
    """Write `files` into `output_dir` and delete generated files whose .proto no longer exists."""
    output_dir.mkdir(parents=True, exist_ok=True)
    for name in set(committed(output_dir)) - set(files):
        (output_dir / name).unlink()
    for name, text in files.items():
        (output_dir / name).write_text(text, encoding="utf-8")
