"""`hitchview router` runs a real router that clients reach over 127.0.0.1."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh

from hitchview.msgs import ServiceHealth
from hitchview.service.catalog import load_service_list
from hitchview.transport import Publisher, QueueSubscriber, client_config, keys, open_session
from hitchview.transport.security import load_credentials_file
from hitchview.transport.testing import free_port, relays, write_credentials_file

STARTUP_TIMEOUT_S = 10.0
SERVICE_LIST = Path(__file__).resolve().parents[3] / "services" / "services.yaml"


@contextmanager
def _router(listen: str, environ: dict[str, str] | None = None) -> Iterator[str]:
    """`hitchview router --listen LISTEN` running (stopped after the block); its first line."""
    router = subprocess.Popen(
        [sys.executable, "-m", "hitchview.cli", "router", "--listen", listen],
        stdout=subprocess.PIPE,
        text=True,
        env=environ,
    )
    try:
        assert router.stdout is not None
        yield router.stdout.readline()
    finally:
        router.terminate()
        router.wait(timeout=STARTUP_TIMEOUT_S)


def test_router_command_relays_between_clients() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with _router(endpoint) as ready:
        assert "router listening on" in ready
        assert relays(endpoint, endpoint, keys.health("demo", "svc"), STARTUP_TIMEOUT_S)


def test_router_command_also_listens_on_the_endpoints_of_its_environment() -> None:
    own, extra = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    with _router(own, {**os.environ, "HITCHVIEW_ROUTER_LISTEN": f" {extra}, {own} "}) as ready:
        assert f"router listening on {own}, {extra}" in ready, ready  # each endpoint once
        # A client on either endpoint reaches one on the other: one router behind both.
        assert relays(own, extra, keys.health("demo", "svc"), STARTUP_TIMEOUT_S)


def test_router_command_names_its_environment_with_a_bad_endpoint_there() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "hitchview.cli", "router"],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "HITCHVIEW_ROUTER_LISTEN": "bogus"},
    )
    assert result.returncode != 0 and "bogus" in result.stderr and "$HITCHVIEW_ROUTER_LISTEN" in result.stderr


def test_router_command_rejects_a_bad_endpoint() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "hitchview.cli", "router", "--listen", "bogus"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode != 0 and "--listen" in result.stderr and "bogus" in result.stderr


def test_router_command_with_access_control_refuses_a_client_without_credentials(tmp_path: Path) -> None:
    names = [entry.name for entry in load_service_list(SERVICE_LIST)]
    path = write_credentials_file(tmp_path / "credentials.yaml", names, ["viewer"])
    users = load_credentials_file(path)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # The deployment's switch: HITCHVIEW_ACCESS_CONTROL names the credentials file.
    router = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hitchview.cli",
            "router",
            "--listen",
            endpoint,
            "--services",
            str(SERVICE_LIST),
        ],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "HITCHVIEW_ACCESS_CONTROL": str(path)},
    )
    try:
        assert router.stdout is not None
        assert f"(access control: {path})" in router.stdout.readline()
        with pytest.raises(zenoh.ZError):
            open_session(client_config(endpoint))
        key = keys.health("demo", "recorder")
        with (
            open_session(client_config(endpoint, credentials=users.credentials_for("viewer"))) as a,
            open_session(client_config(endpoint, credentials=users.credentials_for("recorder"))) as b,
            QueueSubscriber(a, key, ServiceHealth) as sub,
            Publisher(b, key, ServiceHealth) as pub,
        ):
            assert pub.wait_for_subscribers(STARTUP_TIMEOUT_S)
            pub.put(ServiceHealth(stamp_ns=1, frame_id="recorder"))
            received = sub.get(timeout_s=STARTUP_TIMEOUT_S)
            assert received is not None and received.msg.frame_id == "recorder"
    finally:
        router.terminate()
        router.wait(timeout=STARTUP_TIMEOUT_S)


def test_router_command_names_a_bad_credentials_file(tmp_path: Path) -> None:
    path = tmp_path / "credentials.yaml"
    path.write_text("services: {no-such-service: secret-pw}\n")
    listen = f"tcp/127.0.0.1:{free_port()}"
    options = ["--listen", listen, "--access-control", str(path), "--services", str(SERVICE_LIST)]
    result = subprocess.run(
        [sys.executable, "-m", "hitchview.cli", "router", *options],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode != 0 and "no-such-service: no such entry" in result.stderr
    assert "secret-pw" not in result.stderr and "Traceback" not in result.stderr
