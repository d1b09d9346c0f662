"""The list of the stack's services (`services/services.yaml`): what compose and the launcher run.

    entries = load_service_list(root / "services" / "services.yaml")
    entries[0].command()   # ["python3", "services/can-gateway/main.py", "--settings", "services/..."]

Each entry: `name` (its health / alive name and compose service), `main` (the entry point) and
`settings` (its settings file), paths relative to the project root (the folder above `services/`;
the image's working directory), inside the entry's folder `services/<service>/`. `service` (default:
the name) lets several entries run one service folder, and `environment` (HITCHVIEW_<FIELD>
variables) sets what differs between them: the six camera agents are entries camera-agent-cam1..6
of `services/camera-agent/`, each with its HITCHVIEW_CAMERA. `profiles` says where the entry runs
(PROFILES: on a vehicle, with the simulated vehicle, replaying a recording; default all): compose's
profiles and the launcher's modes are these. `publishes`: the key expressions, under
`hitchview/<vehicle>/`, that the entry may put on (beyond its own health/, log/ and alive/ keys,
which every entry has): the router's access-control list comes from them
(hitchview.transport.security). A bad list is one ConfigError line naming the file and the field.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hitchview.config.validation import describe_validation_error, read_yaml
from hitchview.errors import ConfigError

__all__ = [
    "PROFILES",
    "PYTHON",
    "SERVICE_FILES",
    "Profile",
    "ServiceEntry",
    "ServiceList",
    "load_service_list",
]

Profile = Literal["vehicle", "sim", "replay"]
PROFILES: tuple[Profile, ...] = ("vehicle", "sim", "replay")

# The interpreter a service's command starts (the image's venv puts its own first on PATH).
PYTHON = "python3"
# What every service folder holds.
SERVICE_FILES = ("main.py", "README.md", "settings.example.yaml")
_NAME = r"^[a-z0-9][a-z0-9\-]*$"
# An entry's environment overrides its settings only (hitchview.service.settings: HITCHVIEW_<FIELD>).
_SETTING_VARIABLE = re.compile(r"^HITCHVIEW_[A-Z0-9_]+$")
# A key expression under hitchview/<vehicle>/: chunks of the key layout's characters, or * and **.
_PUBLISHES_CHUNK = re.compile(r"^(\*\*|\*|[A-Za-z0-9_.\-]+)$")


class ServiceEntry(BaseModel):
    """One service: its name, entry point and settings file (paths relative to the project root)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(pattern=_NAME)
    main: str = Field(min_length=1)
    settings: str = Field(min_length=1)
    service: str | None = Field(default=None, pattern=_NAME)
    environment: dict[str, str] = Field(default_factory=dict)
    profiles: tuple[Profile, ...] = PROFILES
    publishes: tuple[str, ...] = ()

    def runs_in(self, profile: Profile) -> bool:
        return profile in self.profiles

    @property
    def folder(self) -> str:
        """`services/<service>` (default `services/<name>`), relative to the project root."""
        return f"services/{self.service or self.name}"

    @field_validator("environment")
    @classmethod
    def _settings_variables(cls, environment: dict[str, str]) -> dict[str, str]:
        for variable in environment:
            if not _SETTING_VARIABLE.match(variable):
                raise ValueError(f"{variable!r}: expected a settings variable HITCHVIEW_<FIELD>")
        return environment

    @field_validator("publishes")
    @classmethod
    def _relative_key_expressions(cls, publishes: tuple[str, ...]) -> tuple[str, ...]:
        for expr in publishes:
            if not all(_PUBLISHES_CHUNK.match(chunk) for chunk in expr.split("/")):
                raise ValueError(
                    f"{expr!r}: expected a key expression under hitchview/<vehicle>/, e.g. imu/** or tf"
                )
        return publishes

    @model_validator(mode="after")
    def _inside_its_folder(self) -> ServiceEntry:
        for field, value in (("main", self.main), ("settings", self.settings)):
            if Path(value).is_absolute() or not value.startswith(f"{self.folder}/"):
                raise ValueError(f"{field} {value!r}: expected a path inside {self.folder}/")
        return self

    def command(self) -> list[str]:
        """The argv that runs it from the project root (with `environment` added to its environment)."""
        return [PYTHON, self.main, "--settings", self.settings]


class ServiceList(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    services: list[ServiceEntry] = Field(min_length=1)

    @model_validator(mode="after")
    def _names_unique(self) -> ServiceList:
        names = [entry.name for entry in self.services]
        duplicates = sorted({name for name in names if names.count(name) > 1})
        if duplicates:
            raise ValueError(f"service names must be unique, got {', '.join(duplicates)} twice")
        return self


def load_service_list(path: Path | str) -> list[ServiceEntry]:
    """The entries of the service list at `path`; ConfigError names the file and the field."""
    path = Path(path)
    data: Any = read_yaml(path, "service list", "'services:' and a list of entries")
    try:
        return list(ServiceList.model_validate(data).services)
    except ValidationError as exc:
        raise ConfigError(f"{path}: {describe_validation_error(exc, data)}") from None
