"""Typed service settings: a YAML file, then one environment variable per field on top of it.

    settings = load_settings(CanGatewaySettings, Path("settings.yaml"), os.environ)

Precedence, lowest first: the field's default, the settings file, `HITCHVIEW_<FIELD>` (the field
name upper-cased, e.g. `HITCHVIEW_ROUTER`). A variable of a text field is taken as it is; any other
is read as one YAML value (`5`, `true`, `null`, `{kind: zenoh, bus: can0}`). Unknown keys in the
file are errors; variables that name no field are left alone (they may be another service's). A bad
setting is one `ConfigError` line naming the file or the variable, the field and what was expected.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from pydantic.fields import FieldInfo

from hitchview.config.validation import describe_validation_error, read_yaml
from hitchview.errors import ConfigError
from hitchview.transport import DEFAULT_ROUTER_ENDPOINT, client_config

__all__ = ["ENV_PREFIX", "ServiceSettings", "env_variable", "load_settings"]

ENV_PREFIX = "HITCHVIEW_"

S = TypeVar("S", bound="ServiceSettings")


class ServiceSettings(BaseModel):
    """The fields every service has; a service's settings class adds its own.

    vehicle: a shipped vehicle's name (e.g. sim-tractor-trailer) or the path of a vehicle file.
    router: the Zenoh router this service is a client of.
    connect_timeout_s: how long to keep trying to reach the router at start; None keeps trying
    until the service is stopped (a router that starts after the service is normal under compose),
    0 tries once.
    service_name: the name in `health/<service>` and `alive/<service>`; None = the service's own
    (several instances of one service, e.g. camera agents, set it).
    bus_credentials: the path of a credentials file (deploy/security/README.md) holding this
    service's password under its name (`services:`): the session authenticates to a router with
    access control on. None (or empty: compose's default) = no authentication.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    vehicle: str = Field(min_length=1)
    router: str = DEFAULT_ROUTER_ENDPOINT
    connect_timeout_s: float | None = Field(default=None, ge=0.0)
    service_name: str | None = Field(default=None, pattern=r"^[A-Za-z0-9_.\-]+$")
    bus_credentials: str | None = None

    @field_validator("bus_credentials")
    @classmethod
    def _empty_is_off(cls, path: str | None) -> str | None:
        # compose passes `${HITCHVIEW_ACCESS_CONTROL:+...}`: empty while access control is off.
        return path or None

    @field_validator("router")
    @classmethod
    def _router_is_an_endpoint(cls, router: str) -> str:
        try:
            client_config(router)
        except ValidationError as exc:
            raise ValueError(exc.errors(include_url=False)[0]["msg"].removeprefix("Value error, ")) from None
        return router


def env_variable(field: str) -> str:
    """`HITCHVIEW_<FIELD>`: the environment variable that overrides `field`."""
    return ENV_PREFIX + field.upper()


def load_settings(
    cls: type[S], path: Path | str | None = None, environ: Mapping[str, str] | None = None
) -> S:
    """`cls` from the YAML file at `path` (None: defaults only) with `environ`'s overrides on top.

    ConfigError (one line) names the file or the variable, the field and what was expected.
    """
    source = "settings" if path is None else str(path)
    data = {} if path is None else _read_file(Path(path))
    from_env: dict[str, str] = {}
    for name, info in cls.model_fields.items():
        variable = env_variable(name)
        if environ is not None and variable in environ:
            data[name] = _env_value(info, environ[variable], variable)
            from_env[name] = variable
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        loc = exc.errors(include_url=False)[0]["loc"]
        field = str(loc[0]) if loc else ""
        where = from_env.get(field, source)
        raise ConfigError(f"{where}: {describe_validation_error(exc, data)}") from None


def _read_file(path: Path) -> dict[str, Any]:
    loaded = read_yaml(path, "settings file", "a mapping of settings")
    if loaded is None:
        return {}
    if not isinstance(loaded, dict):
        raise ConfigError(f"{path}: expected a mapping of settings, got {type(loaded).__name__}")
    return {str(key): value for key, value in loaded.items()}


def _is_text(info: FieldInfo) -> bool:
    """Whether a field takes text (str, or str | None): its variable is used verbatim."""
    annotation = info.annotation
    if annotation is str:
        return True
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        members = set(typing.get_args(annotation)) - {type(None)}
        return members == {str}
    return False


def _env_value(info: FieldInfo, raw: str, variable: str) -> Any:
    if _is_text(info):
        return raw
    try:
        return yaml.safe_load(raw)
    except yaml.YAMLError:
        raise ConfigError(f"{variable}: {raw!r} is not one YAML value (e.g. 5, true, {{kind: x}})") from None
