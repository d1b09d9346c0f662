"""Helpers for tests of anything that talks Zenoh: loopback ports, a local router, bounded waits.

Everything stays on 127.0.0.1 with multicast scouting off (the transport conventions).

    with local_router() as endpoint, open_session(client_config(endpoint)) as session:
        ...
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from hitchview.transport.config import router_config
from hitchview.transport.router import open_router

__all__ = ["LOOPBACK", "free_port", "local_router", "loopback_endpoint", "wait_until"]

LOOPBACK = "127.0.0.1"
# Default bound on waits for routing and delivery, seconds: generous for a loaded CI machine,
# still short enough that a broken test fails quickly.
DEFAULT_WAIT_S = 3.0
_POLL_S = 0.005


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0, read it, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((LOOPBACK, 0))
        return int(sock.getsockname()[1])


def loopback_endpoint() -> str:
    """`tcp/127.0.0.1:<free port>`."""
    return f"tcp/{LOOPBACK}:{free_port()}"


@contextmanager
def local_router() -> Iterator[str]:
    """Run a router on a free loopback port; yields its endpoint, closes the router on exit."""
    endpoint = loopback_endpoint()
    with open_router(router_config(endpoint)):
        yield endpoint


def wait_until(predicate: Callable[[], bool], timeout_s: float = DEFAULT_WAIT_S) -> bool:
    """Poll `predicate` until it is true or `timeout_s` seconds pass; return its last value."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() >= deadline:
            return predicate()
        time.sleep(_POLL_S)
    return True
