"""Zenoh transport: explicit configuration, the key layout, typed publishers/subscribers, the router.

from hitchview.transport import client_config, open_session, Publisher, keys
"""

from hitchview.transport import keys
from hitchview.transport.config import (
    DEFAULT_ROUTER_ENDPOINT,
    ZenohConfig,
    client_config,
    open_session,
    router_config,
)
from hitchview.transport.pubsub import (
    Publisher,
    QueueSubscriber,
    Received,
    Subscriber,
    encoding_for,
    schema_from_encoding,
)
from hitchview.transport.router import open_router, run_router

__all__ = [
    "DEFAULT_ROUTER_ENDPOINT",
    "Publisher",
    "QueueSubscriber",
    "Received",
    "Subscriber",
    "ZenohConfig",
    "client_config",
    "encoding_for",
    "keys",
    "open_router",
    "open_session",
    "router_config",
    "run_router",
    "schema_from_encoding",
]
