"""One-line descriptions of pydantic validation errors: the field's path and what was expected."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from hitchview.errors import ConfigError


def _location(loc: tuple[int | str, ...], data: Any) -> str:
    """'cameras[cam3].K' from pydantic's ('cameras', 2, 'K'), naming list items by their id."""
    parts: list[str] = []
    node = data
    for key in loc:
        if isinstance(key, int):
            item_id = None
            if isinstance(node, list) and 0 <= key < len(node) and isinstance(node[key], dict):
                item_id = node[key].get("id") or node[key].get("name")
            parts[-1:] = [f"{parts[-1] if parts else ''}[{item_id if item_id else key}]"]
            node = node[key] if isinstance(node, list) and 0 <= key < len(node) else None
        else:
            parts.append(str(key))
            node = node.get(key) if isinstance(node, dict) else None
    return ".".join(parts) or "(top level)"


def describe_validation_error(exc: ValidationError, data: Any = None) -> str:
    """'field.path: what was expected' for the first error pydantic found in `data`."""
    err = exc.errors(include_url=False)[0]
    loc = tuple(k for k in err["loc"] if not (isinstance(k, str) and k.startswith("function-")))
    message = err["msg"].removeprefix("Value error, ")
    if err["type"] == "missing":
        message = "missing: expected this field"
    elif err["type"] == "extra_forbidden":
        message = "unknown key: expected one of the documented fields"
    return f"{_location(loc, data)}: {message}"


def read_yaml(path: Path, kind: str, expected: str) -> Any:
    """The parsed YAML document of the file at `path` (None when it is empty).

    ConfigError naming the file for one that cannot be read, is not UTF-8 or is not YAML. kind: what
    the file is ("vehicle file"); expected: what its YAML should hold ("a mapping of settings").
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the {kind} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}): expected a YAML {kind}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: not valid YAML{where}: expected {expected}") from None
