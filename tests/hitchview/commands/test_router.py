"""`hitchview router` runs a real router that clients reach over 127.0.0.1."""

from __future__ import annotations

import subprocess
import sys

from hitchview.msgs import ServiceHealth
from hitchview.transport import Publisher, QueueSubscriber, client_config, keys, open_session
from hitchview.transport.testing import free_port

STARTUP_TIMEOUT_S = 10.0


def test_router_command_relays_between_clients() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen(
        [sys.executable, "-m", "hitchview.cli", "router", "--listen", endpoint],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert router.stdout is not None
        assert "router listening on" in router.stdout.readline()
        key = keys.health("demo", "svc")
        with (
            open_session(client_config(endpoint)) as a,
            open_session(client_config(endpoint)) as b,
            QueueSubscriber(b, key, ServiceHealth) as sub,
            Publisher(a, key, ServiceHealth) as pub,
        ):
            assert pub.wait_for_subscribers(STARTUP_TIMEOUT_S)
            pub.put(ServiceHealth(stamp_ns=1, frame_id="svc"))
            received = sub.get(timeout_s=STARTUP_TIMEOUT_S)
            assert received is not None and received.msg.frame_id == "svc"
    finally:
        router.terminate()
        router.wait(timeout=STARTUP_TIMEOUT_S)


def test_router_command_rejects_a_bad_endpoint() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "hitchview.cli", "router", "--listen", "bogus"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode != 0 and "--listen" in result.stderr and "bogus" in result.stderr
