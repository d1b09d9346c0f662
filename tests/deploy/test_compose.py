"""compose.yaml: its shape always; the running stack when compose-test.sh has brought it up.

compose-test.sh runs `docker compose --profile sim up -d --wait` and then these tests from the host
over 127.0.0.1: the router relays, every service of the sim profile answers `hitchview health`, and
the simulated drive comes out of the stack as BEV images and fused orientations."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
import yaml

from hitchview.commands import health
from hitchview.msgs import ServiceHealth
from hitchview.service import load_service_list
from hitchview.transport import QueueSubscriber, client_config, keys, open_session
from hitchview.transport.testing import relays

REPO = Path(__file__).resolve().parents[2]
# Set by deploy/docker/compose-test.sh once `docker compose up` has started the stack.
RUNNING_ROUTER = os.environ.get("HITCHVIEW_COMPOSE_ROUTER")
WAIT_S = 10.0
# The sim ray-casts six cameras on the host's cores (2 in CI): the first BEV may take a while, and
# then comes at a few frames per second. Bounded, so that CI stays short.
FIRST_BEV_WAIT_S = float(os.environ.get("HITCHVIEW_COMPOSE_FIRST_BEV_S", "120"))
VEHICLE = "sim-tractor-trailer"  # the default HITCHVIEW_VEHICLE_FILE: the sim's vehicle
needs_stack = pytest.mark.skipif(
    RUNNING_ROUTER is None, reason="needs the stack up: deploy/docker/compose-test.sh"
)


def compose() -> dict:
    return yaml.safe_load((REPO / "compose.yaml").read_text())


def test_every_service_uses_the_host_network_and_the_project_image() -> None:
    services = compose()["services"]
    assert "router" in services
    for name, service in services.items():
        assert service["network_mode"] == "host", name
        assert service["image"].startswith("hitchview:"), name


# The one switch of access control (deploy/security/README.md) and where the file goes in a container.
ACCESS_CONTROL_SWITCH = "${HITCHVIEW_ACCESS_CONTROL:+/etc/hitchview/credentials.yaml}"
CREDENTIALS_IN_CONTAINER = "/etc/hitchview/credentials.yaml"


def test_access_control_is_off_by_default_and_one_variable_turns_it_on() -> None:
    # `${VAR:+path}` is empty while HITCHVIEW_ACCESS_CONTROL is unset: the router's switch and
    # every service's bus_credentials are then off; set, every one of them names the mounted file.
    services = compose()["services"]
    assert services["router"]["environment"]["HITCHVIEW_ACCESS_CONTROL"] == ACCESS_CONTROL_SWITCH
    assert services["router"]["command"][3:] == ["--services", "services/services.yaml"]
    for name, service in services.items():
        mounts = [
            volume for volume in service["volumes"] if volume.endswith(f":{CREDENTIALS_IN_CONTAINER}:ro")
        ]
        assert len(mounts) == 1 and mounts[0].startswith("${HITCHVIEW_ACCESS_CONTROL:-./"), name
        # Unset, the example file is mounted (and unused): a path that exists, not an empty folder.
        default = mounts[0].removeprefix("${HITCHVIEW_ACCESS_CONTROL:-").split("}", 1)[0]
        assert (REPO / default).is_file(), name
        if name != "router":
            assert service["environment"]["HITCHVIEW_BUS_CREDENTIALS"] == ACCESS_CONTROL_SWITCH, name


def test_router_listens_on_loopback_by_default() -> None:
    command = compose()["services"]["router"]["command"]
    assert command[:2] == ["router", "--listen"]
    default = re.fullmatch(r"\$\{HITCHVIEW_ROUTER:-(.+)\}", command[2])
    assert default is not None and default.group(1).startswith("tcp/127.0.0.1:")


@needs_stack
def test_running_router_relays_between_host_clients() -> None:
    assert RUNNING_ROUTER is not None
    assert relays(RUNNING_ROUTER, RUNNING_ROUTER, keys.health("compose-test", "probe"), WAIT_S)


@needs_stack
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


@needs_stack
def test_every_service_of_the_sim_profile_answers_hitchview_health(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert RUNNING_ROUTER is not None
    names = [e.name for e in load_service_list(REPO / "services" / "services.yaml") if e.runs_in("sim")]
    codes = {name: health.main([name, "--router", RUNNING_ROUTER, "--vehicle", VEHICLE]) for name in names}
    assert codes == dict.fromkeys(names, 0), capsys.readouterr().out


@needs_stack
def test_the_sim_drive_comes_out_as_bev_images_and_fused_orientations() -> None:
    assert RUNNING_ROUTER is not None
    bev_key, fused_key = keys.bev_image(VEHICLE), keys.orientation_fused(VEHICLE)
    with (
        open_session(client_config(RUNNING_ROUTER)) as session,
        QueueSubscriber(session, bev_key, keys.schema_for_key(bev_key)) as bev,
        QueueSubscriber(session, fused_key, keys.schema_for_key(fused_key)) as fused,
    ):
        first = bev.get(timeout_s=FIRST_BEV_WAIT_S)
        assert first is not None, f"no BEV image on {bev_key} within {FIRST_BEV_WAIT_S:g} s"
        assert first.msg.frame_id == "bev" and first.msg.format in ("jpeg", "png") and first.msg.data
        # The fused orientation comes at the IMUs' rate (tens of Hz) once the can-gateway decodes the
        # sim's frames; by the first BEV it flows.
        orientation = fused.get(timeout_s=WAIT_S)
        assert orientation is not None, f"no fused orientation on {fused_key} within {WAIT_S:g} s"
        assert orientation.msg.stamp_ns > 0
        # Not a single frame: the BEV keeps coming (a few per second on 2 cores).
        assert bev.get(timeout_s=30.0) is not None, "only one BEV image"
