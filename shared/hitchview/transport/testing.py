"""Helpers for tests of anything that talks Zenoh: loopback ports, a local router, bounded waits.

Everything stays on 127.0.0.1 with multicast scouting off (the transport conventions).

    with local_router() as endpoint, open_session(client_config(endpoint)) as session:
        ...
"""

from __future__ import annotations

import secrets
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import yaml
import zenoh

from hitchview.msgs import ServiceHealth
from hitchview.transport.config import client_config, open_session, router_config
from hitchview.transport.pubsub import M, Publisher, QueueSubscriber
from hitchview.transport.router import open_router
from hitchview.transport.security import AccessControl

__all__ = [
    "LOOPBACK",
    "free_port",
    "local_router",
    "loopback_endpoint",
    "lossless_publisher",
    "lossless_put",
    "relays",
    "wait_until",
    "write_credentials_file",
]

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
def local_router(access: AccessControl | None = None) -> Iterator[str]:
    """Run a router on a free loopback port (with `access`: authentication and its access-control
    list); yields its endpoint, closes the router on exit."""
    endpoint = loopback_endpoint()
    if access is None:
        with open_router(router_config(endpoint)):
            yield endpoint
        return
    with access.router_config(router_config(endpoint)) as config, open_router(config):
        yield endpoint


def write_credentials_file(
    path: Path, services: Sequence[str] = (), readers: Sequence[str] = (), routers: Sequence[str] = ()
) -> Path:
    """A credentials file (deploy/security/README.md) at `path`, a random password per user."""
    sections = {"services": services, "readers": readers, "routers": routers}
    data = {
        name: {user: secrets.token_urlsafe(16) for user in users} for name, users in sections.items() if users
    }
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def lossless_publisher(session: zenoh.Session, key: str, schema: type[M]) -> Publisher[M]:
    """A publisher that blocks rather than drops under congestion, for tests that count every
    message: zenoh drops a sample after 1 ms of a full queue, which a loaded 2-core host reaches
    (CI lost a burst of a replay and one camera frame of a set that way)."""
    return Publisher(session, key, schema, congestion_control=zenoh.CongestionControl.BLOCK)


def lossless_put(
    session: zenoh.Session, key: str, payload: bytes, encoding: zenoh.Encoding | None = None
) -> None:
    """One raw put (malformed bytes, another schema, a key without one) that blocks rather than
    drops under congestion, for the same tests as lossless_publisher."""
    session.put(key, payload, encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK)


def relays(from_endpoint: str, to_endpoint: str, key: str, timeout_s: float = DEFAULT_WAIT_S) -> bool:
    """Whether a ServiceHealth that a client of `from_endpoint` puts on `key` reaches a client of
    `to_endpoint` (through whatever routers stand behind the two), each wait bounded by timeout_s."""
    probe = ServiceHealth(stamp_ns=1, frame_id="probe")
    with (
        open_session(client_config(from_endpoint)) as sender,
        open_session(client_config(to_endpoint)) as receiver,
        QueueSubscriber(receiver, key, ServiceHealth) as sub,
        Publisher(sender, key, ServiceHealth) as pub,
    ):
        if not pub.wait_for_subscribers(timeout_s):
            return False
        pub.put(probe)
        received = sub.get(timeout_s=timeout_s)
        return received is not None and received.msg.frame_id == probe.frame_id


def wait_until(predicate: Callable[[], bool], timeout_s: float = DEFAULT_WAIT_S) -> bool:
    """Poll `predicate` until it is true or `timeout_s` seconds pass; return its last value."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() >= deadline:
            return predicate()
        time.sleep(_POLL_S)
    return True
