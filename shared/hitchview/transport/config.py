"""Zenoh session configuration: explicit endpoints, no multicast, one place that builds zenoh.Config.

Every session of the stack comes from `open_session(ZenohConfig(...))`. Defaults follow the
transport conventions: multicast scouting off (never relied on), gossip scouting off, and the
endpoints always named: a service is a client of the stack's router at `DEFAULT_ROUTER_ENDPOINT`,
the router listens there, and a peer listens only where told (zenoh's own peer default would be
every interface).
"""

from __future__ import annotations

import json
import re
from typing import Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from hitchview.transport.security import BusCredentials, TlsFiles

__all__ = [
    "DEFAULT_ROUTER_ENDPOINT",
    "ZenohConfig",
    "client_config",
    "open_session",
    "router_config",
]

# The stack's router; loopback so that a default configuration never reaches off the machine.
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"

Mode = Literal["peer", "client", "router"]

# A session that lost its router (a cut cable, a restarted router ECU) tries its connect endpoints
# again after this, doubling up to the longest wait, ms. zenoh's own default (1 s up to 4 s) would
# leave the BEV blank for up to 4 s after the link is back; an attempt costs one TCP connect.
DEFAULT_RECONNECT_MIN_MS = 250
DEFAULT_RECONNECT_MAX_MS = 1000
RECONNECT_FACTOR = 2.0

# "<protocol>/<address>[#<metadata>]", e.g. tcp/127.0.0.1:7447, udp/[::1]:7447, unixsock-stream/path.
_ENDPOINT_RE = re.compile(r"^[a-z][a-z0-9-]*/\S+$")


class ZenohConfig(BaseModel):
    """Typed subset of the zenoh configuration that the stack sets; everything else stays zenoh's.

    connect_timeout_ms: how long opening a session keeps trying its connect endpoints, ms; -1 retries
    forever, None keeps zenoh's default (a client fails at once when no endpoint answers).
    reconnect_min_ms, reconnect_max_ms: after a session lost its router, the first and the longest
    wait between attempts to connect again (zenoh's connect retry), ms.
    credentials: the user and password this session presents (a router: when it links to another).
    users_file: a router's zenoh user-password dictionary (`user:password` lines); with it, every
    session must authenticate. access_control: a router's zenoh `access_control` section. Both come
    from hitchview.transport.security.AccessControl. tls: the PEM files for tls/ endpoints.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    mode: Mode = "client"
    connect: list[str] = Field(default_factory=lambda: [DEFAULT_ROUTER_ENDPOINT])
    listen: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    gossip_scouting: bool = False
    connect_timeout_ms: int | None = Field(default=None, ge=-1)
    reconnect_min_ms: int = Field(default=DEFAULT_RECONNECT_MIN_MS, gt=0)
    reconnect_max_ms: int = Field(default=DEFAULT_RECONNECT_MAX_MS, gt=0)
    credentials: BusCredentials | None = None
    users_file: str | None = None
    access_control: dict[str, Any] | None = None
    tls: TlsFiles | None = None

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints_well_formed(cls, endpoints: list[str]) -> list[str]:
        for endpoint in endpoints:
            if not _ENDPOINT_RE.match(endpoint):
                raise ValueError(
                    f"endpoint {endpoint!r} is not '<protocol>/<address>', e.g. {DEFAULT_ROUTER_ENDPOINT}"
                )
        return endpoints

    @model_validator(mode="after")
    def _endpoints_fit_mode(self) -> ZenohConfig:
        if self.mode == "client" and not self.connect:
            raise ValueError("mode 'client' needs at least one connect endpoint (scouting is not relied on)")
        if self.mode == "client" and self.listen:
            raise ValueError("mode 'client' cannot listen; use mode 'peer' or 'router'")
        if self.mode == "router" and not self.listen:
            raise ValueError("mode 'router' needs at least one listen endpoint")
        if self.reconnect_max_ms < self.reconnect_min_ms:
            raise ValueError("reconnect_max_ms must be at least reconnect_min_ms")
        return self

    def to_json(self) -> dict[str, Any]:
        """The zenoh configuration (JSON object) this model stands for."""
        connect: dict[str, Any] = {
            "endpoints": list(self.connect),
            "retry": {
                "period_init_ms": self.reconnect_min_ms,
                "period_max_ms": self.reconnect_max_ms,
                "period_increase_factor": RECONNECT_FACTOR,
            },
        }
        if self.connect_timeout_ms is not None:
            connect["timeout_ms"] = self.connect_timeout_ms
        out: dict[str, Any] = {
            "mode": self.mode,
            "connect": connect,
            # Always explicit, even when empty: zenoh's defaults listen on every interface.
            "listen": {"endpoints": list(self.listen)},
            "scouting": {
                "multicast": {"enabled": self.multicast_scouting},
                "gossip": {"enabled": self.gossip_scouting},
            },
        }
        usrpwd: dict[str, Any] = {}
        if self.credentials is not None:
            usrpwd |= self.credentials.to_json()
        if self.users_file is not None:
            usrpwd["dictionary_file"] = self.users_file
        transport: dict[str, Any] = {}
        if usrpwd:
            transport["auth"] = {"usrpwd": usrpwd}
        if self.tls is not None:
            transport["link"] = {"tls": self.tls.to_json()}
        if transport:
            out["transport"] = transport
        if self.access_control is not None:
            out["access_control"] = self.access_control
        return out

    def to_zenoh(self) -> zenoh.Config:
        """A zenoh.Config built from `to_json()` (JSON is valid JSON5)."""
        return zenoh.Config.from_json5(json.dumps(self.to_json()))


def client_config(
    *connect: str,
    connect_timeout_ms: int | None = None,
    credentials: BusCredentials | None = None,
    tls: TlsFiles | None = None,
) -> ZenohConfig:
    """Client of the router(s) at `connect` (default: the stack's router), optionally authenticated."""
    return ZenohConfig(
        mode="client",
        connect=list(connect) or [DEFAULT_ROUTER_ENDPOINT],
        connect_timeout_ms=connect_timeout_ms,
        credentials=credentials,
        tls=tls,
    )


def router_config(*listen: str, connect: tuple[str, ...] = (), tls: TlsFiles | None = None) -> ZenohConfig:
    """Router listening on `listen` (default: the stack's endpoint), optionally linked to other routers."""
    return ZenohConfig(
        mode="router", listen=list(listen) or [DEFAULT_ROUTER_ENDPOINT], connect=list(connect), tls=tls
    )


def open_session(config: ZenohConfig) -> zenoh.Session:
    """Open a zenoh session; the caller closes it (`with open_session(cfg) as session:`).

    Raises zenoh.ZError when it cannot connect (e.g. a client whose router is not up).
    """
    return zenoh.open(config.to_zenoh())
