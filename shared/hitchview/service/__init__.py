"""The service runtime every service of the stack runs on (see `hitchview.service.runtime`).

from hitchview.service import Service, ServiceContext, ServiceSettings, run_service
"""

from hitchview.service.catalog import ServiceEntry, load_service_list
from hitchview.service.health import ERROR_DEGRADES_S, HEALTH_PERIOD_S, CounterSource, Health, HealthStatus
from hitchview.service.latest import LatestSubscriber
from hitchview.service.runtime import (
    CLOSE_LINGER_S,
    RouterUnreachableError,
    RunningService,
    Service,
    ServiceContext,
    connect,
    run_service,
    running_service,
    serve,
    stop_on_signals,
)
from hitchview.service.settings import ENV_PREFIX, ServiceSettings, env_variable, load_settings

__all__ = [
    "CLOSE_LINGER_S",
    "ENV_PREFIX",
    "ERROR_DEGRADES_S",
    "HEALTH_PERIOD_S",
    "CounterSource",
    "Health",
    "HealthStatus",
    "LatestSubscriber",
    "RouterUnreachableError",
    "RunningService",
    "Service",
    "ServiceContext",
    "ServiceEntry",
    "ServiceSettings",
    "connect",
    "env_variable",
    "load_service_list",
    "load_settings",
    "run_service",
    "running_service",
    "serve",
    "stop_on_signals",
]
