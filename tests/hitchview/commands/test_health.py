"""`hitchview health NAME`: 0 while the service reports over 127.0.0.1, 1 for a name nobody reports."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hitchview import cli
from hitchview.commands import health
from hitchview.msgs import ServiceHealth
from hitchview.nodes.can_gateway.service import CanGatewayService, CanGatewaySettings
from hitchview.service import running_service
from hitchview.service.catalog import load_service_list
from hitchview.service.probe import describe_health, is_healthy
from hitchview.testing import SIM_VEHICLE
from hitchview.transport.security import AccessControl, load_credentials_file
from hitchview.transport.testing import free_port, local_router, write_credentials_file

TIMEOUT = "5"  # reports come every second
SERVICE_LIST = Path(__file__).resolve().parents[3] / "services" / "services.yaml"


def _gateway(router_endpoint: str) -> CanGatewaySettings:
    # A remote bus that nobody publishes: no CAN hardware, and it reports (STARTING) all the same.
    return CanGatewaySettings(
        vehicle=str(SIM_VEHICLE), router=router_endpoint, input={"kind": "remote", "bus": "can0"}
    )


def test_a_running_service_is_healthy_and_an_unknown_name_is_not(
    router_endpoint: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with running_service(CanGatewayService, _gateway(router_endpoint)):
        argv = ["--router", router_endpoint, "--vehicle", str(SIM_VEHICLE), "--timeout"]
        assert cli.main(["health", "can-gateway", *argv, TIMEOUT]) == 0
        assert capsys.readouterr().out.startswith("can-gateway: STARTING (")
        assert cli.main(["health", "no-such-service", *argv, "1"]) == 1
        assert capsys.readouterr().out == "no-such-service: no health report in 1 s\n"
        # compose's form: the module on its own, the vehicle's name instead of its file.
        result = subprocess.run(
            [sys.executable, "-m", "hitchview.commands.health", "can-gateway"],
            env={"HITCHVIEW_ROUTER": router_endpoint, "HITCHVIEW_VEHICLE": "sim-tractor-trailer"}
            | _python_env(),
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert (result.returncode, result.stdout.split(":")[0]) == (0, "can-gateway"), result.stderr


def test_no_router_is_unhealthy_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    assert health.main(["can-gateway", "--router", endpoint, "--timeout", "1"]) == 1
    out = capsys.readouterr().out
    assert out.startswith(f"can-gateway: cannot reach the router {endpoint}") and out.count("\n") == 1


def test_bad_options_are_unhealthy_never_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert health.main(["can-gateway", "--router", "bogus"]) == 1
    assert health.main(["can-gateway", "--timeout", "0"]) == 1
    assert "--router" in capsys.readouterr().err


def test_failed_and_stopping_reports_are_unhealthy() -> None:
    def report(status: ServiceHealth.Status, message: str = "") -> ServiceHealth:
        return ServiceHealth(stamp_ns=1, frame_id="svc", status=status, message=message)

    healthy = [ServiceHealth.STATUS_STARTING, ServiceHealth.STATUS_OK, ServiceHealth.STATUS_DEGRADED]
    unhealthy = [ServiceHealth.STATUS_ERROR, ServiceHealth.STATUS_STOPPING, ServiceHealth.STATUS_UNSPECIFIED]
    assert [is_healthy(report(s)) for s in healthy] == [True] * 3
    assert [is_healthy(report(s)) for s in unhealthy] == [False] * 3
    assert not is_healthy(None)
    degraded = report(ServiceHealth.STATUS_DEGRADED, "no cam3")
    assert describe_health("svc", degraded, 5) == "svc: DEGRADED (no cam3)"
    assert describe_health("svc", report(ServiceHealth.STATUS_OK), 5) == "svc: OK"


def _python_env() -> dict[str, str]:
    keep = ("PATH", "PYTHONPATH", "HOME", "LANG")
    return {name: os.environ[name] for name in keep if name in os.environ}


def test_with_access_control_the_check_authenticates_as_the_service(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    names = [entry.name for entry in load_service_list(SERVICE_LIST)]
    path = write_credentials_file(tmp_path / "credentials.yaml", names)
    access = AccessControl(load_credentials_file(path), load_service_list(SERVICE_LIST))
    with local_router(access) as endpoint:
        settings = _gateway(endpoint).model_copy(update={"bus_credentials": str(path)})
        with running_service(CanGatewayService, settings):
            argv = ["--router", endpoint, "--vehicle", str(SIM_VEHICLE), "--timeout", TIMEOUT]
            assert health.main(["can-gateway", *argv, "--credentials", str(path)]) == 0
            assert capsys.readouterr().out.startswith("can-gateway: STARTING (")
            # Without credentials the router refuses the check: unhealthy, one line.
            assert health.main(["can-gateway", *argv]) == 1
            assert capsys.readouterr().out.startswith(f"can-gateway: cannot reach the router {endpoint}")
