"""One-line descriptions of pydantic validation errors: the field's path and what was expected."""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError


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
