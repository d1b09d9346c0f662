"""Message schemas (protobuf, `hitchview.v1` plus Foxglove's) and the codec every service uses.

    from hitchview.msgs import ImuOrientation, encode, decode, mcap_schema

Everything public is `hitchview.msgs.codec`'s, listed once in its `__all__`, and loaded on first use:
`hitchview.msgs.build` (`hitchview schemas`) must run even when the generated code it replaces does
not import.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hitchview.msgs.codec import *  # noqa: F403


def __getattr__(name: str) -> Any:
    import hitchview.msgs.codec as codec

    if name == "__all__" or name in codec.__all__:
        return getattr(codec, name)
    raise AttributeError(f"module 'hitchview.msgs' has no attribute {name!r}")
