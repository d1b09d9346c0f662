"""Message schemas (protobuf, `hitchview.v1` plus Foxglove's) and the codec every service uses.

    from hitchview.msgs import ImuOrientation, encode, decode, mcap_schema

Everything public is `hitchview.msgs.codec`'s, listed once in its `__all__`.
"""

from hitchview.msgs.codec import *  # noqa: F403
from hitchview.msgs.codec import __all__ as __all__
