"""Fixtures for the Zenoh tests: a router on a free loopback port and client sessions to it, always closed."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
import zenoh

from hitchview.transport import client_config, open_session
from hitchview.transport.testing import local_router


@pytest.fixture
def router_endpoint() -> Iterator[str]:
    """Endpoint of a running in-process router on a free loopback port."""
    with local_router() as endpoint:
        yield endpoint


@pytest.fixture
def connect(router_endpoint: str) -> Iterator[Callable[[], zenoh.Session]]:
    """Factory of client sessions to the router; every session is closed after the test."""
    sessions: list[zenoh.Session] = []

    def _connect() -> zenoh.Session:
        session = open_session(client_config(router_endpoint))
        sessions.append(session)
        return session

    yield _connect
    for session in sessions:
        session.close()
