"""The live view with Rerun (`hitchview view`, `hitchview up --rerun`): the stack's keys as a Rerun
recording, saved as `.rrd` or served to the web viewer that ships in the rerun-sdk wheel.

rerun-sdk is the optional `view` extra: only `hitchview.view.viewer` imports it, and nothing of the
vehicle's services imports that module. `import_viewer()` gives it, or a one-line error that says
to install the extra. The settings, the rate limits and the entity layout need no rerun.
"""

from __future__ import annotations

from types import ModuleType

from hitchview.errors import HitchviewError
from hitchview.view.limits import StampRateLimiter
from hitchview.view.settings import ViewSettings

__all__ = ["RERUN_MISSING", "StampRateLimiter", "ViewSettings", "ViewerUnavailableError", "import_viewer"]

RERUN_MISSING = "the live view needs rerun-sdk, which is not installed: install hitchview[view]"


class ViewerUnavailableError(HitchviewError):
    """rerun-sdk (the `view` extra) is not installed."""


def import_viewer() -> ModuleType:
    """`hitchview.view.viewer`; ViewerUnavailableError when rerun cannot be imported."""
    try:
        from hitchview.view import viewer
    except ImportError as exc:
        if (exc.name or "").split(".")[0] in ("rerun", "rerun_bindings"):
            raise ViewerUnavailableError(RERUN_MISSING) from None
        raise
    return viewer
