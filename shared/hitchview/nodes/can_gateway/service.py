"""The can-gateway as a service of the runtime: settings, inputs, and the `CanGateway` loop.

    services/can-gateway/main.py --settings services/can-gateway/settings.example.yaml

Settings (`CanGatewaySettings`, each overridable by `HITCHVIEW_<FIELD>`): the base fields (vehicle,
router, connect_timeout_s, service_name) and
- `input`: one of `{kind: interface, interface: socketcan, channel: can0}` (python-can),
  `{kind: log, path: drive.log, realtime: false}` (candump .log / .asc / .blf),
  `{kind: remote, bus: can0}` (the CanFrameBatches of a bus on Zenoh, e.g. another gateway's);
- `bus`: the bus name in `can/<bus>/frames` (default: the channel; can0 for a log; a remote
  input's own bus);
- `max_seconds`: stop after this long (None: run until stopped or the input ends);
- `wait_subscribers_s`: before reading the input, wait this long for subscribers of the outputs
  (a replay into a recorder that must not lose its first samples).
`hitchview can gateway ...` builds the same settings from its options and runs the same service.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from hitchview.can.inputs import bus_messages, log_messages, open_bus
from hitchview.can.j1939 import imu_mounts
from hitchview.config.vehicle import VehicleConfig
from hitchview.core.vocabulary import DEFAULT_CAN_BUS
from hitchview.errors import CanInputError, ConfigError
from hitchview.nodes.can_gateway.gateway import SERVICE_NAME, CanGateway, ZenohBus
from hitchview.service import HealthStatus, Service, ServiceContext, ServiceSettings

__all__ = [
    "CanGatewayService",
    "CanGatewaySettings",
    "InterfaceInput",
    "LogInput",
    "RemoteBusInput",
]

_log = logging.getLogger(__name__)

# A key chunk (the bus name goes into `can/<bus>/frames`).
_CHUNK = r"^[A-Za-z0-9_.\-]+$"


class _Input(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class InterfaceInput(_Input):
    """A python-can bus, e.g. interface socketcan, channel can0."""

    kind: Literal["interface"]
    interface: str = Field(min_length=1)
    channel: str = Field(min_length=1)

    def describe(self) -> str:
        return f"{self.interface}:{self.channel}"


class LogInput(_Input):
    """A CAN log file (candump -L .log, .asc, .blf); `realtime` paces it like the recording."""

    kind: Literal["log"]
    path: str = Field(min_length=1)
    realtime: bool = False

    def describe(self) -> str:
        return self.path


class RemoteBusInput(_Input):
    """A remote bus: the CanFrameBatches on `hitchview/<vehicle>/can/<bus>/frames`."""

    kind: Literal["remote"]
    bus: str = Field(pattern=_CHUNK)

    def describe(self) -> str:
        return f"remote bus {self.bus}"


CanInput = Annotated[InterfaceInput | LogInput | RemoteBusInput, Field(discriminator="kind")]


class CanGatewaySettings(ServiceSettings):
    """The can-gateway's settings (see the module docstring)."""

    input: CanInput
    bus: str | None = Field(default=None, pattern=_CHUNK)
    max_seconds: float | None = Field(default=None, gt=0.0)
    wait_subscribers_s: float = Field(default=0.0, ge=0.0)

    @field_validator("bus")
    @classmethod
    def _bus_fits_input(cls, bus: str | None, info: ValidationInfo) -> str | None:
        # A field validator (input is validated before bus), so the error names the field `bus`.
        source = info.data.get("input")
        if isinstance(source, RemoteBusInput) and bus is not None and bus != source.bus:
            raise ValueError(f"{bus!r}: with a remote input the bus is input.bus ({source.bus!r})")
        return bus

    @property
    def bus_name(self) -> str:
        """The bus name of the frames key."""
        if isinstance(self.input, RemoteBusInput):
            return self.input.bus
        if self.bus is not None:
            return self.bus
        return self.input.channel if isinstance(self.input, InterfaceInput) else DEFAULT_CAN_BUS


class CanGatewayService(Service[CanGatewaySettings]):
    """Decodes the vehicle's J1939 IMUs from one input and publishes them (`.gateway.CanGateway`)."""

    name = SERVICE_NAME
    settings_class = CanGatewaySettings

    def __init__(self, settings: CanGatewaySettings, vehicle: VehicleConfig) -> None:
        super().__init__(settings, vehicle)
        if not vehicle.imus:
            raise ConfigError(f"{settings.vehicle}: imus: no IMU configured (expected at least one)")
        if isinstance(settings.input, LogInput) and not Path(settings.input.path).is_file():
            raise CanInputError(f"{settings.input.path}: no such CAN log file")  # before connecting
        self.mounts = imu_mounts(vehicle)
        self.final_counters: dict[str, int] = {}
        self._gateway: CanGateway | None = None
        self._remote: ZenohBus | None = None

    def setup(self, ctx: ServiceContext) -> None:
        settings = self.settings
        source = settings.input
        bus = settings.bus_name
        is_log = isinstance(source, LogInput)
        self._gateway = CanGateway(
            ctx.session,
            ctx.vehicle_name,
            self.mounts,
            bus=bus,
            publish_frames=not isinstance(source, RemoteBusInput),
            # A log replayed as fast as possible must not be thinned out by zenoh's DROP policy.
            block_when_congested=is_log and not (isinstance(source, LogInput) and source.realtime),
            service=ctx.service,
            health=ctx.health,
            measure_latency=not is_log,  # a log's stamps are the recording's, not capture times of now
        )
        if isinstance(source, RemoteBusInput):
            # Declared now, so that batches published from here on are received.
            self._remote = ZenohBus(ctx.session, ctx.vehicle_name, bus)
        _log.info(
            "%s: vehicle %s, input %s, publishing under hitchview/%s/",
            ctx.service,
            ctx.vehicle_name,
            source.describe(),
            ctx.vehicle_name,
        )

    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        gateway = self._gateway
        assert gateway is not None, "setup() runs before run()"
        settings = self.settings
        if settings.wait_subscribers_s > 0.0:
            gateway.wait_for_subscribers(settings.wait_subscribers_s)
        source = settings.input
        max_seconds = settings.max_seconds
        if self._remote is not None:
            self.final_counters = gateway.run(self._remote, stop=stop, max_seconds=max_seconds)
        elif isinstance(source, LogInput):
            frames = log_messages(source.path, realtime=source.realtime)
            self.final_counters = gateway.run(frames, stop=stop, max_seconds=max_seconds)
        elif isinstance(source, InterfaceInput):
            with open_bus(source.interface, source.channel) as can_bus:
                frames = bus_messages(can_bus, stop=stop)
                self.final_counters = gateway.run(frames, stop=stop, max_seconds=max_seconds)

    def status(self) -> HealthStatus | None:
        return None if self._gateway is None else self._gateway.status()

    def close(self) -> None:
        if self._remote is not None:
            self._remote.close()
            self._remote = None
        if self._gateway is not None:
            self._gateway.close()
            self._gateway = None
