"""compose.yaml: its shape always; the running stack when compose-test.sh has brought it up."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
import yaml

from hitchview.msgs import ServiceHealth
from hitchview.transport import Publisher, QueueSubscriber, client_config, keys, open_session

REPO = Path(__file__).resolve().parents[2]
# Set by deploy/docker/compose-test.sh once `docker compose up` has started the stack.
RUNNING_ROUTER = os.environ.get("HITCHVIEW_COMPOSE_ROUTER")
WAIT_S = 10.0


def compose() -> dict:
    return yaml.safe_load((REPO / "compose.yaml").read_text())


def test_every_service_uses_the_host_network_and_the_project_image() -> None:
    services = compose()["services"]
    assert "router" in services
    for name, service in services.items():
        assert service["network_mode"] == "host", name
        assert service["image"].startswith("hitchview:"), name


def test_router_listens_on_loopback_by_default() -> None:
    command = compose()["services"]["router"]["command"]
    assert command[:2] == ["router", "--listen"]
    default = re.fullmatch(r"\$\{HITCHVIEW_ROUTER:-(.+)\}", command[2])
    assert default is not None and default.group(1).startswith("tcp/127.0.0.1:")


@pytest.mark.skipif(RUNNING_ROUTER is None, reason="needs the stack up: deploy/docker/compose-test.sh")
def test_running_router_relays_between_host_clients() -> None:
    assert RUNNING_ROUTER is not None
    key = keys.health("compose-test", "probe")
    with (
        open_session(client_config(RUNNING_ROUTER)) as a,
        open_session(client_config(RUNNING_ROUTER)) as b,
        QueueSubscriber(b, key, ServiceHealth) as sub,
        Publisher(a, key, ServiceHealth) as pub,
    ):
        assert pub.wait_for_subscribers(WAIT_S)
        pub.put(ServiceHealth(stamp_ns=1, frame_id="probe"))
        received = sub.get(timeout_s=WAIT_S)
        assert received is not None and received.msg.frame_id == "probe"


@pytest.mark.skipif(RUNNING_ROUTER is None, reason="needs the stack up: deploy/docker/compose-test.sh")
def test_running_can_gateway_is_alive_and_reports_health() -> None:
    assert RUNNING_ROUTER is not None
    vehicle, service = "sim-tractor-trailer", "can-gateway"  # services/can-gateway/settings.example.yaml
    with (
        open_session(client_config(RUNNING_ROUTER)) as session,
        QueueSubscriber(session, keys.health(vehicle, service), ServiceHealth) as sub,
    ):
        replies = session.liveliness().get(keys.alive(vehicle, service), timeout=WAIT_S)
        assert [str(r.ok.key_expr) for r in replies if r.ok is not None] == [keys.alive(vehicle, service)]
        received = sub.get(timeout_s=WAIT_S)  # 1 Hz
        assert received is not None and received.msg.frame_id == service
