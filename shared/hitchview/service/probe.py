"""Is a service healthy? Its next ServiceHealth report, asked over Zenoh (compose's health checks).

    report = next_health(session, "sim-tractor-trailer", "can-gateway", timeout_s=5.0)
    if is_healthy(report): ...

A service reports every HEALTH_PERIOD_S on hitchview/<vehicle>/health/<service>
(`hitchview.service.health`); a subscriber sees only reports put after it was declared, so whatever
arrives is recent. Healthy: a report arrived within the timeout and says STARTING, OK or DEGRADED
(alive and reporting; DEGRADED says what is missing). Not healthy: no report (the service is not
running, or not connected to this router), or ERROR / STOPPING (and UNSPECIFIED, which no service
of the stack sends). `hitchview health NAME` is the command line of it.
"""

from __future__ import annotations

import zenoh

from hitchview.msgs import ServiceHealth
from hitchview.transport import QueueSubscriber, keys

__all__ = ["HEALTHY_STATUSES", "describe_health", "is_healthy", "next_health"]

HEALTHY_STATUSES: frozenset[ServiceHealth.Status] = frozenset(
    {ServiceHealth.STATUS_STARTING, ServiceHealth.STATUS_OK, ServiceHealth.STATUS_DEGRADED}
)


def next_health(session: zenoh.Session, vehicle: str, service: str, timeout_s: float) -> ServiceHealth | None:
    """The first ServiceHealth of `service` put within `timeout_s` seconds; None if none came."""
    if not timeout_s > 0.0:
        raise ValueError(f"timeout must be > 0 s, got {timeout_s}")
    with QueueSubscriber(session, keys.health(vehicle, service), ServiceHealth, depth=1) as subscriber:
        received = subscriber.get(timeout_s=timeout_s)
    return None if received is None else received.msg


def is_healthy(report: ServiceHealth | None) -> bool:
    """A report came and says STARTING, OK or DEGRADED."""
    return report is not None and report.status in HEALTHY_STATUSES


def describe_health(service: str, report: ServiceHealth | None, timeout_s: float) -> str:
    """One line: `can-gateway: OK`, `...: DEGRADED (no images from cam3)`, `...: no health report in 5 s`."""
    if report is None:
        return f"{service}: no health report in {timeout_s:g} s"
    status = ServiceHealth.Status.Name(report.status).removeprefix("STATUS_")
    return f"{service}: {status}" + (f" ({report.message})" if report.message else "")
