"""Access control on the bus: who may connect, who may put on which keys, and TLS links.

    users = load_credentials_file("deploy/security/credentials.yaml")
    access = AccessControl(users, load_service_list("services/services.yaml"))
    with access.router_config(router_config("tcp/127.0.0.1:7447")) as config, open_router(config):
        ...
    client_config("tcp/127.0.0.1:7447", credentials=users.credentials_for("can-gateway"))

The deployment's credentials file (`CredentialsFile`, format in deploy/security/README.md) names
the bus's users and their passwords: the services of the service list (user = the entry's name),
read-only users (`readers`: third-party viewers, tools) and other ECUs' routers (`routers`) that
link to this one. The router requires a user and password of every session (zenoh's
`transport/auth/usrpwd`: a client without them, or with wrong ones, cannot open its session) and
applies an access-control list built from the service list (`AccessControl.acl_json`), with
everything not allowed denied:

- every user may subscribe (data and liveliness) under `hitchview/**` and receives what is put there;
- a service may put only on its entry's `publishes` keys and its own `health/<name>` and
  `log/<name>`, and declare only its own `alive/<name>` token;
- a reader puts nothing and declares no token;
- a linked router may do everything under `hitchview/**`: its own list guards its own clients. The
  one linking in shows its user; the one linked to is known by its certificate's common name
  (mutual TLS), so a link between two guarded routers runs over mutual TLS.

A denied put is not an error to the publisher: the router drops it, and no subscriber gets it.
Passwords travel as a challenge's HMAC, never in clear; the links themselves are encrypted only
over TLS (`TlsFiles`: `tls/<host>:<port>` endpoints, certificates from deploy/security/make-test-certs.sh
for tests).
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import zenoh
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SecretStr,
    ValidationError,
    field_validator,
    model_validator,
)

from hitchview.config.validation import describe_validation_error, read_yaml
from hitchview.errors import ConfigError
from hitchview.transport import keys

if TYPE_CHECKING:  # config.py builds on BusCredentials and TlsFiles
    from hitchview.transport.config import ZenohConfig

__all__ = [
    "BUS_PREFIX",
    "AccessControl",
    "BusCredentials",
    "CredentialsFile",
    "PublishingEntry",
    "ServiceGrant",
    "TlsFiles",
    "credentials_from_file",
    "load_credentials_file",
    "service_grant",
]

# Every key of the stack, whatever the vehicle: what the access-control list speaks about.
BUS_PREFIX = f"{keys.ROOT}/{keys.WILDCARD}"
_ALL_KEYS = f"{keys.ROOT}/**"
# A user name: what zenoh's dictionary file can hold (no ':'), and what a service name is.
_USER_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
# Zenoh's access-control message kinds the list uses (zenoh 1.x `access_control.rules.messages`).
_SUBSCRIBE_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
# What the router hands a subscriber: samples, deletions, others' subscriptions (publishers' matching
# status), liveliness tokens (and their replies to a liveliness query).
_DELIVER_MESSAGES = ("put", "delete", "declare_subscriber", "liveliness_token", "reply")
_PUBLISH_MESSAGES = ("put", "delete")
_ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
# The users file zenoh reads: only its owner may read it.
_USERS_FILE_MODE = 0o600


class BusCredentials(BaseModel):
    """The user and password a session presents to the router (zenoh `transport/auth/usrpwd`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    user: str = Field(pattern=_USER_RE.pattern)
    password: SecretStr

    def to_json(self) -> dict[str, Any]:
        return {"user": self.user, "password": self.password.get_secret_value()}


class CredentialsFile(BaseModel):
    """The deployment's users (deploy/security/credentials.example.yaml); passwords stay SecretStr.

    services: {entry name of the service list: password}. readers: read-only users. routers: other
    ECUs' routers that may link to this one. profile: only the list's entries of this profile
    (vehicle, sim, replay) get their rights, e.g. `vehicle` so that neither a sim nor a replay
    user may put CAN frames or camera images on a real vehicle's bus. The router's file holds every
    user; a service's may hold only its own entry.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    profile: str | None = None
    services: dict[str, SecretStr] = Field(default_factory=dict)
    readers: dict[str, SecretStr] = Field(default_factory=dict)
    routers: dict[str, SecretStr] = Field(default_factory=dict)

    @field_validator("services", "readers", "routers")
    @classmethod
    def _users(cls, users: dict[str, SecretStr]) -> dict[str, SecretStr]:
        for user, password in users.items():
            if not _USER_RE.match(user):
                raise ValueError(f"user {user!r}: expected letters, digits, _ . - (no ':')")
            text = password.get_secret_value()
            if not text or text != text.strip() or "\n" in text:
                raise ValueError(f"user {user!r}: expected a password on one line, no edge spaces")
        return users

    @model_validator(mode="after")
    def _each_user_once(self) -> CredentialsFile:
        sections = (self.services, self.readers, self.routers)
        names = [user for section in sections for user in section]
        twice = sorted({user for user in names if names.count(user) > 1})
        if twice:
            raise ValueError(f"users {', '.join(twice)} in more than one of services, readers, routers")
        if not names:
            raise ValueError("no users: expected services, readers or routers with passwords")
        return self

    def all_users(self) -> dict[str, SecretStr]:
        return {**self.services, **self.readers, **self.routers}

    def credentials_for(self, user: str) -> BusCredentials | None:
        """The user's credentials (in any section); None when the file does not list the user."""
        password = self.all_users().get(user)
        return None if password is None else BusCredentials(user=user, password=password)

    def dictionary_text(self) -> str:
        """Zenoh's user-password dictionary: one `user:password` line per user."""
        users = self.all_users().items()
        return "".join(f"{user}:{password.get_secret_value()}\n" for user, password in users)


def load_credentials_file(path: Path | str) -> CredentialsFile:
    """The credentials file at `path`; ConfigError names the file and the field (never a password)."""
    path = Path(path)
    data: Any = read_yaml(path, "credentials file", "services, readers, routers")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping with services, readers, routers ({{user: password}})")
    try:
        return CredentialsFile.model_validate(data)
    except ValidationError as exc:
        # Never echo an input value: it may be a password.
        raise ConfigError(f"{path}: {describe_validation_error(exc)}") from None


class TlsFiles(BaseModel):
    """PEM files for `tls/` endpoints (zenoh `transport/link/tls`); paths checked when loaded.

    root_ca_certificate: the CA that signed the other side's certificate. certificate, private_key:
    this node's (a listening router needs them; a connecting node only when the other side asks for
    its certificate, `mutual`). mutual: a listener asks every connecting node for a certificate of
    the CA, and a connecting node shows its own (mTLS). The certificate's name must match the
    endpoint's host (an IP address SAN for `tls/127.0.0.1:...`).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    root_ca_certificate: str
    certificate: str | None = None
    private_key: str | None = None
    mutual: bool = False

    @model_validator(mode="after")
    def _files(self) -> TlsFiles:
        if (self.certificate is None) != (self.private_key is None):
            raise ValueError("certificate and private_key go together")
        for name in ("root_ca_certificate", "certificate", "private_key"):
            value = getattr(self, name)
            if value is not None and not Path(value).is_file():
                raise ValueError(f"{name} {value!r}: no such file (a PEM file, e.g. from make-test-certs.sh)")
        return self

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"root_ca_certificate": self.root_ca_certificate, "enable_mtls": self.mutual}
        if self.certificate is not None and self.private_key is not None:
            # One certificate serves both sides: listening (a router) and connecting (a link, mTLS).
            out |= {
                "listen_certificate": self.certificate,
                "listen_private_key": self.private_key,
                "connect_certificate": self.certificate,
                "connect_private_key": self.private_key,
            }
        return out


class PublishingEntry(Protocol):
    """What the list needs of a service entry (hitchview.service.catalog.ServiceEntry)."""

    @property
    def name(self) -> str: ...
    @property
    def publishes(self) -> tuple[str, ...]: ...
    @property
    def profiles(self) -> tuple[str, ...]: ...


@dataclass(frozen=True)
class ServiceGrant:
    """What one service's user may put (full key expressions) and its liveliness token."""

    user: str
    puts: tuple[str, ...]
    alive: str


def service_grant(entry: PublishingEntry) -> ServiceGrant:
    """The entry's `publishes` under `hitchview/*/`, plus its own health and log keys."""
    puts = [f"{BUS_PREFIX}/{expr}" for expr in entry.publishes]
    puts += [keys.health(keys.WILDCARD, entry.name), keys.log(keys.WILDCARD, entry.name)]
    return ServiceGrant(entry.name, tuple(puts), keys.alive(keys.WILDCARD, entry.name))


def _layout_patterns() -> list[str]:
    """Every data key of the layout with `*` for its parameters."""
    return [re.sub(r"\{\w+\}", keys.WILDCARD, spec.pattern) for spec in keys.KEY_SPECS]


def _names_layout_keys(expr: str) -> bool:
    ke = zenoh.KeyExpr(expr)
    return any(ke.intersects(zenoh.KeyExpr(pattern)) for pattern in _layout_patterns())


class AccessControl:
    """The router's authentication and access-control list from the users and the service list.

    entries: the service list (load_service_list). source: the list's path, for errors. link_user:
    the user (under `routers`) this router presents when it links to another ECU's router.
    ConfigError when a service user names no entry (of the profile), an entry's `publishes`
    names no key of the layout, or link_user is not a router of the file.
    """

    def __init__(
        self,
        users: CredentialsFile,
        entries: Sequence[PublishingEntry],
        *,
        source: str = "services/services.yaml",
        link_user: str | None = None,
    ) -> None:
        self.users = users
        profiles = sorted({profile for entry in entries for profile in entry.profiles})
        if users.profile is not None and users.profile not in profiles:
            raise ConfigError(f"credentials profile {users.profile!r}: expected one of {', '.join(profiles)}")
        self.entries = [e for e in entries if users.profile is None or users.profile in e.profiles]
        by_name = {entry.name: entry for entry in self.entries}
        unknown = sorted(set(users.services) - set(by_name))
        if unknown:
            where = "" if users.profile is None else f" of profile {users.profile}"
            raise ConfigError(
                f"credentials services {', '.join(unknown)}: no such entry{where} in {source} "
                "(a service's user is its entry's name; read-only users go under readers)"
            )
        for entry in self.entries:
            for expr in entry.publishes:
                if not _names_layout_keys(f"{BUS_PREFIX}/{expr}"):
                    raise ConfigError(
                        f"{source}: {entry.name}: publishes {expr!r}: no key of the layout "
                        "(schemas/README.md) under hitchview/<vehicle>/"
                    )
        self.grants = [service_grant(by_name[user]) for user in users.services]
        if link_user is not None and link_user not in users.routers:
            raise ConfigError(f"link user {link_user!r}: expected one of the credentials file's routers")
        self.link_user = link_user

    def acl_json(self) -> dict[str, Any]:
        """Zenoh's `access_control` section: deny by default, the rights of the module docstring."""
        rules: list[dict[str, Any]] = [
            _rule("subscribe", _SUBSCRIBE_MESSAGES, "ingress", [_ALL_KEYS]),
            _rule("deliver", _DELIVER_MESSAGES, "egress", [_ALL_KEYS]),
        ]
        subjects: list[dict[str, Any]] = [{"id": "everyone", "usernames": sorted(self.users.all_users())}]
        policies: list[dict[str, Any]] = [
            {"id": "everyone", "rules": ["subscribe", "deliver"], "subjects": ["everyone"]}
        ]
        for grant in self.grants:
            rules.append(_rule(f"put-{grant.user}", _PUBLISH_MESSAGES, "ingress", list(grant.puts)))
            rules.append(_rule(f"alive-{grant.user}", ("liveliness_token",), "ingress", [grant.alive]))
            subjects.append({"id": f"service-{grant.user}", "usernames": [grant.user]})
            policies.append(
                {
                    "id": f"service-{grant.user}",
                    "rules": [f"put-{grant.user}", f"alive-{grant.user}"],
                    "subjects": [f"service-{grant.user}"],
                }
            )
        if self.users.routers:
            rules.append(_rule("link", _ALL_MESSAGES, ("ingress", "egress"), [_ALL_KEYS]))
            # A linking router shows its user; the one this router links to, only its certificate.
            subjects.append({"id": "routers", "usernames": sorted(self.users.routers)})
            subjects.append({"id": "router-certificates", "cert_common_names": sorted(self.users.routers)})
            policies.append(
                {"id": "routers", "rules": ["link"], "subjects": ["routers", "router-certificates"]}
            )
        return {
            "enabled": True,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        }

    def puts_allowed(self, user: str) -> tuple[str, ...]:
        """The key expressions `user` may put on (none for readers and unknown users)."""
        if user in self.users.routers:
            return (_ALL_KEYS,)
        return next((grant.puts for grant in self.grants if grant.user == user), ())

    @contextlib.contextmanager
    def router_config(self, config: ZenohConfig) -> Iterator[ZenohConfig]:
        """`config` with authentication and the list; the users file zenoh reads lives in a private
        temporary folder until exit (open the router inside)."""
        if config.mode != "router":
            raise ValueError(f"access control is the router's, got mode {config.mode!r}")
        link = None if self.link_user is None else self.users.credentials_for(self.link_user)
        with tempfile.TemporaryDirectory(prefix="hitchview-users-") as folder:
            users_file = Path(folder) / "users.txt"
            descriptor = os.open(users_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, _USERS_FILE_MODE)
            with os.fdopen(descriptor, "w", encoding="utf-8") as out:
                out.write(self.users.dictionary_text())
            yield config.model_copy(
                update={"users_file": str(users_file), "access_control": self.acl_json(), "credentials": link}
            )


def _rule(
    rule_id: str, messages: Sequence[str], flows: str | Sequence[str], key_exprs: Sequence[str]
) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": list(messages),
        "flows": [flows] if isinstance(flows, str) else list(flows),
        "permission": "allow",
        "key_exprs": list(key_exprs),
    }


def credentials_from_file(path: Path | str, user: str) -> BusCredentials:
    """`user`'s credentials from the credentials file at `path`; ConfigError when it lacks the user."""
    credentials = load_credentials_file(path).credentials_for(user)
    if credentials is None:
        raise ConfigError(f"{path}: no password for user {user!r} (services, readers or routers)")
    return credentials
