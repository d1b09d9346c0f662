"""Message schemas (protobuf, `hitchview.v1` plus Foxglove's) and the codec every service uses.

    from hitchview.msgs import ImuOrientation, encode, decode, mcap_schema

The names below are re-exported lazily from `hitchview.msgs.codec`, so that importing
`hitchview.msgs.build` (which regenerates the code in `v1/`) never imports the generated code.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    # For type checkers only: at run time the names come lazily from codec.__all__ below.
    from hitchview.msgs.codec import *  # noqa: F403


def __getattr__(name: str) -> Any:
    # Everything public, `__all__` included, is the codec's: listed once, in codec.__all__.
    codec = importlib.import_module("hitchview.msgs.codec")
    if name == "__all__" or name in codec.__all__:
        return getattr(codec, name)
    raise AttributeError(f"module 'hitchview.msgs' has no attribute {name!r}")
