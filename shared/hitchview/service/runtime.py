"""The service runtime: one shape for every service of the stack.

    class Echo(Service[EchoSettings]):
        name = "echo"
        settings_class = EchoSettings

        def setup(self, ctx: ServiceContext) -> None:
            self.out = ctx.publisher(keys.tf(ctx.vehicle_name), FrameTransforms)

        def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
            while not stop.wait(0.1):
                ...

    run_service(Echo, Path("settings.yaml"), os.environ)   # a process: SIGTERM / SIGINT stop it

What the runtime does, in order: settings (file < `HITCHVIEW_<FIELD>`), the vehicle file, the
service's constructor (checks that need no network: errors before anything connects), the Zenoh
session as a client of `settings.router` (multicast off; retried with backoff until
`connect_timeout_s`, by default until stopped, so a router may start after its services), the
liveliness token `alive/<service>`, health every second on `health/<service>` (STARTING first),
`setup(ctx)`, `run(ctx, stop)`. When `run` returns (stop set, input ended, or an error): the last
health (STOPPING), a short linger so that it and the last outputs reach the router, everything
undeclared, the session closed. `running_service` runs the same on a thread, for tests.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, ClassVar, Generic, Self, TypeVar

import zenoh
from google.protobuf.message import Message

from hitchview.closing import Closeable
from hitchview.config.vehicle import VehicleConfig, load_vehicle
from hitchview.errors import ConfigError, HitchviewError
from hitchview.service.health import Health, HealthStatus
from hitchview.service.latest import LatestSubscriber
from hitchview.service.settings import ServiceSettings, load_settings
from hitchview.transport import Publisher, QueueSubscriber, Received, Subscriber, client_config, keys
from hitchview.transport import open_session as open_zenoh_session
from hitchview.transport.pubsub import DEFAULT_QUEUE_DEPTH
from hitchview.transport.security import credentials_from_file

__all__ = [
    "CLOSE_LINGER_S",
    "RouterUnreachableError",
    "RunningService",
    "Service",
    "ServiceContext",
    "connect",
    "run_service",
    "running_service",
    "serve",
    "stop_on_signals",
]

_log = logging.getLogger(__name__)

M = TypeVar("M", bound=Message)
SettingsT = TypeVar("SettingsT", bound=ServiceSettings)
ServiceT = TypeVar("ServiceT", bound="Service[Any]")

# Pause between the last put and closing the session, so zenoh hands the last samples (final
# outputs, STOPPING health) to the router; well inside the 2 s a stop may take.
CLOSE_LINGER_S = 0.1
# Backoff between attempts to reach the router: first wait, growth factor, longest wait (s). Each
# attempt fails within milliseconds (zenoh's client default) and the waits are stop.wait, so a stop
# while connecting takes effect at once.
CONNECT_RETRY_FIRST_S = 0.1
CONNECT_RETRY_FACTOR = 2.0
CONNECT_RETRY_MAX_S = 2.0
# How long `running_service` waits for the service to be set up, s (a loaded CI machine).
READY_TIMEOUT_S = 10.0
# How long `running_service` waits for the service to stop, s (the requirement is 2 s).
STOP_TIMEOUT_S = 5.0


class RouterUnreachableError(HitchviewError):
    """The Zenoh router did not answer within the settings' connect timeout."""


class ServiceContext:
    """What a running service gets: its session, settings, vehicle, health, and declarations.

    Everything declared through the context (publishers, subscriptions) counts into health and is
    undeclared when the service ends.
    """

    def __init__(
        self,
        session: zenoh.Session,
        settings: ServiceSettings,
        vehicle: VehicleConfig,
        service: str,
        health: Health,
    ) -> None:
        self.session = session
        self.settings = settings
        self.vehicle = vehicle
        self.vehicle_name = vehicle.name
        self.service = service
        self.health = health
        self._declared: list[Closeable] = []

    # --- declarations -------------------------------------------------------------------------------
    def publisher(self, key: str, schema: type[M], **options: Any) -> Publisher[M]:
        """A typed publisher on `key` (options as `transport.Publisher`), its puts counted as outputs."""
        publisher: Publisher[M] = Publisher(self.session, key, schema, **options)
        self._declared.append(publisher)
        self.health.watch_publisher(publisher)
        return publisher

    def subscribe(
        self, key: str, schema: type[M], callback: Callable[[Received[M]], None] | None = None
    ) -> Subscriber[M]:
        """A typed subscription; `callback` runs on a zenoh thread. Malformed samples are counted."""
        subscriber: Subscriber[M] = Subscriber(self.session, key, schema, callback)
        self._declared.append(subscriber)
        self.health.watch(subscriber)
        return subscriber

    def queue(self, key: str, schema: type[M], depth: int = DEFAULT_QUEUE_DEPTH) -> QueueSubscriber[M]:
        """A typed subscription queued for the service's own thread (bounded: overflow is counted)."""
        subscriber: QueueSubscriber[M] = QueueSubscriber(self.session, key, schema, depth=depth)
        self._declared.append(subscriber)
        self.health.watch(subscriber)
        return subscriber

    def latest(self, key: str, schema: type[M]) -> LatestSubscriber[M]:
        """A latest-sample-wins subscription (images): `wait_newer(timeout_s)`, never a queue."""
        subscriber: LatestSubscriber[M] = LatestSubscriber(self.session, key, schema)
        self._declared.append(subscriber)
        self.health.watch(subscriber)
        return subscriber

    # --- health shortcuts ---------------------------------------------------------------------------
    def count_input(self, n: int = 1) -> None:
        self.health.count_input(n)

    def count_output(self, n: int = 1) -> None:
        self.health.count_output(n)

    def count_malformed(self, n: int = 1) -> None:
        self.health.count_malformed(n)

    def count_dropped(self, n: int = 1) -> None:
        self.health.count_dropped(n)

    def record_latency(self, stamp_ns: int) -> None:
        self.health.record_latency(stamp_ns)

    def record_error(self, text: str) -> None:
        self.health.record_error(text)

    def close(self) -> None:
        """Undeclare what was declared through the context, newest first (idempotent)."""
        while self._declared:
            declared = self._declared.pop()
            with contextlib.suppress(zenoh.ZError):
                declared.close()


class Service(ABC, Generic[SettingsT]):
    """A service: a name, a settings class, and hooks the runtime calls in order.

    `__init__(settings, vehicle)` runs before anything connects: check files and names there
    (raise ConfigError / HitchviewError). `setup(ctx)` declares publishers and subscriptions.
    `run(ctx, stop)` does the work until `stop` is set (check it at least every ~100 ms: a stop
    must finish within 2 s) or the input ends. `counters()` and `status()` feed health; `close()`
    frees what the service opened itself.
    """

    name: ClassVar[str]
    settings_class: ClassVar[type[ServiceSettings]]

    def __init__(self, settings: SettingsT, vehicle: VehicleConfig) -> None:
        self.settings = settings
        self.vehicle = vehicle

    def setup(self, ctx: ServiceContext) -> None:
        """Declare publishers and subscriptions (default: nothing)."""

    @abstractmethod
    def run(self, ctx: ServiceContext, stop: threading.Event) -> None:
        """The service's work, until `stop` is set or its input ends."""

    def counters(self) -> Mapping[str, int]:
        """The service's own counters for health (default: none)."""
        return {}

    def status(self) -> HealthStatus | None:
        """The service's status for health; None: STARTING until the first input or output, then OK."""
        return None

    def close(self) -> None:
        """Free what the service opened itself (default: nothing)."""


def load_service_vehicle(settings: ServiceSettings) -> VehicleConfig:
    """The vehicle `settings.vehicle` names (a shipped vehicle's name or a path to a vehicle file);
    ConfigError names it."""
    return load_vehicle(settings.vehicle)


def connect(
    settings: ServiceSettings, stop: threading.Event, *, user: str | None = None
) -> zenoh.Session | None:
    """A client session to `settings.router`, multicast off; None if `stop` was set while waiting.

    With `settings.bus_credentials` the session authenticates as `user` (the service's name) with
    that file's password. Failed attempts (no router, or one that refused the user) are retried with
    backoff until `settings.connect_timeout_s` (None: until stopped; 0: one attempt); then
    RouterUnreachableError naming the endpoint, on one line.
    """
    credentials = None
    if settings.bus_credentials is not None:
        user = user or settings.service_name
        if user is None:
            raise ConfigError(f"{settings.bus_credentials}: bus credentials need the service's name")
        credentials = credentials_from_file(settings.bus_credentials, user)
    config = client_config(settings.router, credentials=credentials)
    refused = "" if credentials is None else f", or it refused user {credentials.user}"
    timeout_s = settings.connect_timeout_s
    deadline_s = None if timeout_s is None else time.monotonic() + timeout_s
    delay_s = CONNECT_RETRY_FIRST_S
    attempts = 0
    while not stop.is_set():
        try:
            return open_zenoh_session(config)
        except zenoh.ZError as exc:
            attempts += 1
            reason = _first_line(exc)
            if deadline_s is not None and time.monotonic() + delay_s > deadline_s:
                raise RouterUnreachableError(
                    f"router {settings.router}: cannot reach the Zenoh router{refused} ({reason})"
                ) from None
            if attempts & (attempts - 1) == 0:  # attempts 1, 2, 4, 8, ...: a quiet log while waiting
                _log.warning(
                    "router %s not reachable yet%s (attempt %d), retrying", settings.router, refused, attempts
                )
        if stop.wait(delay_s):
            break
        delay_s = min(delay_s * CONNECT_RETRY_FACTOR, CONNECT_RETRY_MAX_S)
    return None


def _service_name(service_cls: type[Service[Any]], settings: ServiceSettings) -> str:
    return settings.service_name or service_cls.name


def serve(
    service_cls: type[ServiceT],
    settings: ServiceSettings,
    stop: threading.Event,
    *,
    on_ready: Callable[[ServiceContext], None] | None = None,
) -> ServiceT:
    """Run one service until `stop` is set or its `run` returns (see the module docstring); returns
    the service object, closed (for what it kept, e.g. final counters).

    on_ready(ctx) is called after `setup`, before `run`. An exception of the service is raised
    here after the shutdown (its text in the STOPPING health's message).
    """
    vehicle = load_service_vehicle(settings)
    name = _service_name(service_cls, settings)
    try:
        keys.health(vehicle.name, name)
        keys.alive(vehicle.name, name)
    except ValueError:
        raise ConfigError(
            f"{settings.vehicle}: vehicle name {vehicle.name!r} / service {name!r}: "
            "not usable in a key (letters, digits, _ . -)"
        ) from None
    service = service_cls(settings, vehicle)
    try:
        session = connect(settings, stop, user=name)
    except BaseException:
        service.close()
        raise
    if session is None:  # stopped before the router answered
        service.close()
        return service
    with contextlib.closing(session):
        _serve_connected(service, session, settings, vehicle, name, stop, on_ready)
    return service


def _serve_connected(
    service: Service[Any],
    session: zenoh.Session,
    settings: ServiceSettings,
    vehicle: VehicleConfig,
    name: str,
    stop: threading.Event,
    on_ready: Callable[[ServiceContext], None] | None,
) -> None:
    # The token lives as long as this block: "alive" means set up or running, until the session goes.
    # The cleanup stack closes, last first, whatever was made, even when one step of it raises.
    with (
        session.liveliness().declare_token(keys.alive(vehicle.name, name)),
        contextlib.ExitStack() as cleanup,
    ):
        health = Health(session, vehicle.name, name)
        cleanup.callback(health.close)
        ctx = ServiceContext(session, settings, vehicle, name, health)
        cleanup.callback(ctx.close)
        cleanup.callback(service.close)
        # The last outputs and the STOPPING health must reach the router before the session goes.
        cleanup.callback(time.sleep, CLOSE_LINGER_S)
        health.add_counters(service.counters)
        health.set_status_hook(service.status)
        failure = ""
        try:
            health.start()
            service.setup(ctx)
            if on_ready is not None:
                on_ready(ctx)
            service.run(ctx, stop)
        except BaseException as exc:
            failure = f"stopped by an error: {_first_line(exc)}"
            raise
        finally:
            health.stop(failure)


def _first_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


@contextlib.contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGTERM (docker stop) and SIGINT (Ctrl-C) set `stop` while inside; previous handlers restored.

    Only the main thread can install handlers; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: FrameType | None) -> None:
        _log.info("%s: stopping", signal.Signals(signum).name)
        stop.set()

    previous = {signum: signal.signal(signum, handler) for signum in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def run_service(
    service_cls: type[Service[Any]],
    settings_path: Path | None,
    environ: Mapping[str, str] | None = None,
) -> int:
    """A service as a process: settings from `settings_path` and `environ`, stopped by SIGTERM or
    SIGINT; returns 0 once it stopped cleanly. HitchviewError (one line) on a bad setting, an
    unreachable router or a failed input."""
    settings = load_settings(service_cls.settings_class, settings_path, environ)
    stop = threading.Event()
    with stop_on_signals(stop):
        serve(service_cls, settings, stop)
    return 0


class RunningService:
    """A service on a thread of this process (`running_service`): its context, and a stop."""

    def __init__(self, service_cls: type[Service[SettingsT]], settings: SettingsT) -> None:
        self.stop_event = threading.Event()
        self._ready = threading.Event()
        self._ctx: ServiceContext | None = None
        self.error: BaseException | None = None
        self.name = _service_name(service_cls, settings)

        def body() -> None:
            try:
                serve(service_cls, settings, self.stop_event, on_ready=self._set_ready)
            except BaseException as exc:
                self.error = exc
            finally:
                self._ready.set()

        self._thread = threading.Thread(target=body, name=f"service-{self.name}", daemon=True)

    def _set_ready(self, ctx: ServiceContext) -> None:
        self._ctx = ctx
        self._ready.set()

    @property
    def ctx(self) -> ServiceContext:
        """The running service's context (after `start`)."""
        if self._ctx is None:
            raise RuntimeError(f"service {self.name} is not set up")
        return self._ctx

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def start(self, timeout_s: float = READY_TIMEOUT_S) -> Self:
        """Start the thread and wait until the service is set up; raises what the service raised."""
        self._thread.start()
        if not self._ready.wait(timeout_s):
            self.stop()
            raise TimeoutError(f"service {self.name} not set up within {timeout_s} s")
        if self.error is not None:
            raise self.error
        return self

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Set the stop event and wait for the service to end; raises what the service raised."""
        self.stop_event.set()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise TimeoutError(f"service {self.name} still running {timeout_s} s after stop")
        if self.error is not None:
            error, self.error = self.error, None
            raise error

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the service to end by itself (its input ended); whether it did."""
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()


def running_service(service_cls: type[Service[SettingsT]], settings: SettingsT) -> RunningService:
    """Run a service in this process on a thread, for tests:

    settings = EchoSettings(vehicle=str(SIM_VEHICLE), router=endpoint)
    with running_service(Echo, settings) as svc:   # returns once `setup` is done
        ...                                        # svc.ctx.health, svc.ctx.session
    # leaving the block stops it (within STOP_TIMEOUT_S) and raises what it raised
    """
    return RunningService(service_cls, settings)
