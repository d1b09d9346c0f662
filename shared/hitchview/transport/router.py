"""The stack's router: a zenoh session in router mode, in-process (no zenohd binary needed).

    with open_router(router_config("tcp/127.0.0.1:7447")):
        ...                                  # clients connect to tcp/127.0.0.1:7447

`run_router` is the blocking form for the `hitchview router --listen ...` command.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import zenoh

from hitchview.transport.config import ZenohConfig, open_session

__all__ = ["open_router", "run_router"]

_log = logging.getLogger(__name__)

# How often run_router checks `stop` (and lets KeyboardInterrupt through), seconds.
_STOP_POLL_S = 0.5


@contextmanager
def open_router(config: ZenohConfig) -> Iterator[zenoh.Session]:
    """Open a router session listening on `config.listen`; closed on exit.

    ValueError if `config.mode` is not "router"; zenoh.ZError if an endpoint cannot be bound.
    """
    if config.mode != "router":
        raise ValueError(f"open_router needs mode 'router', got {config.mode!r}")
    session = open_session(config)
    try:
        yield session
    finally:
        session.close()  # type: ignore[no-untyped-call, unused-ignore]  # zenoh stub: close() unannotated (strict-only check)


def run_router(
    config: ZenohConfig,
    stop: threading.Event | None = None,
    on_ready: Callable[[zenoh.Session], None] | None = None,
) -> None:
    """Run a router until `stop` is set (or, without one, until KeyboardInterrupt).

    on_ready(session) is called once the router is listening (e.g. to print its endpoints).
    """
    stop = stop if stop is not None else threading.Event()
    with open_router(config) as session:
        _log.info("zenoh router %s listening on %s", session.zid(), ", ".join(config.listen))
        if on_ready is not None:
            on_ready(session)
        try:
            # Event.wait without a timeout is not interruptible by Ctrl-C on every platform.
            while not stop.wait(timeout=_STOP_POLL_S):
                pass
        except KeyboardInterrupt:
            _log.info("zenoh router interrupted, closing")
