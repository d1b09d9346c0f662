"""ZenohConfig: explicit endpoints, multicast and gossip scouting off by default, strict fields."""

from __future__ import annotations

import json

import pytest
import zenoh
from pydantic import ValidationError

from hitchview.transport import DEFAULT_ROUTER_ENDPOINT, ZenohConfig, client_config, router_config


def _get(config: zenoh.Config, key: str) -> object:
    """A value of the zenoh config as zenoh itself reads it (get_json returns JSON text)."""
    return json.loads(config.get_json(key))


def test_default_config_disables_multicast_and_names_endpoints() -> None:
    config = ZenohConfig()
    as_json = config.to_json()
    assert as_json["scouting"]["multicast"]["enabled"] is False
    assert as_json["scouting"]["gossip"]["enabled"] is False
    assert as_json["mode"] == "client"
    assert as_json["connect"]["endpoints"] == [DEFAULT_ROUTER_ENDPOINT]
    assert as_json["listen"]["endpoints"] == []
    assert DEFAULT_ROUTER_ENDPOINT.startswith("tcp/127.0.0.1:")

    # ...and zenoh reads it that way.
    zconfig = config.to_zenoh()
    assert _get(zconfig, "scouting/multicast/enabled") is False
    assert _get(zconfig, "scouting/gossip/enabled") is False
    assert _get(zconfig, "mode") == "client"
    assert _get(zconfig, "connect/endpoints") == [DEFAULT_ROUTER_ENDPOINT]
    assert json.loads(str(zconfig))["scouting"]["multicast"]["enabled"] is False


def test_every_mode_sets_listen_explicitly() -> None:
    # zenoh's own defaults listen on every interface; ours never leave listen unset.
    peer = ZenohConfig(mode="peer", connect=[], listen=[])
    assert _get(peer.to_zenoh(), "listen/endpoints") == []
    router = router_config("tcp/127.0.0.1:17447")
    assert _get(router.to_zenoh(), "listen/endpoints") == ["tcp/127.0.0.1:17447"]
    assert _get(router.to_zenoh(), "scouting/multicast/enabled") is False


def test_connect_timeout_is_passed_through() -> None:
    config = client_config("tcp/127.0.0.1:17447", connect_timeout_ms=-1)
    assert config.to_json()["connect"]["timeout_ms"] == -1
    assert "timeout_ms" not in ZenohConfig().to_json()["connect"]


def test_a_lost_router_is_tried_again_within_a_second() -> None:
    # zenoh's default waits up to 4 s between attempts; a vehicle wants its BEV back sooner.
    retry = _get(client_config().to_zenoh(), "connect/retry")
    assert retry == {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2.0}
    config = ZenohConfig(reconnect_min_ms=100, reconnect_max_ms=500)
    assert _get(config.to_zenoh(), "connect/retry") == {
        "period_init_ms": 100,
        "period_max_ms": 500,
        "period_increase_factor": 2.0,
    }


def test_opt_in_scouting() -> None:
    config = ZenohConfig(mode="peer", connect=[], multicast_scouting=True, gossip_scouting=True)
    assert _get(config.to_zenoh(), "scouting/multicast/enabled") is True
    assert _get(config.to_zenoh(), "scouting/gossip/enabled") is True


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"multicast": True}, "Extra inputs are not permitted"),
        ({"mode": "bridge"}, "mode"),
        ({"mode": "client", "connect": []}, "needs at least one connect endpoint"),
        ({"mode": "client", "listen": ["tcp/127.0.0.1:1"]}, "cannot listen"),
        ({"mode": "router", "listen": []}, "needs at least one listen endpoint"),
        ({"connect": ["127.0.0.1:7447"]}, "is not '<protocol>/<address>'"),
        ({"connect_timeout_ms": -2}, "greater than or equal to -1"),
        ({"reconnect_min_ms": 0}, "greater than 0"),
        ({"reconnect_min_ms": 500, "reconnect_max_ms": 100}, "at least reconnect_min_ms"),
    ],
)
def test_invalid_configs_are_rejected(fields: dict[str, object], message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        ZenohConfig.model_validate(fields)


def test_config_is_immutable() -> None:
    config = ZenohConfig()
    with pytest.raises(ValidationError):
        config.mode = "peer"  # type: ignore[misc]


def test_zenoh_accepts_generated_config() -> None:
    assert isinstance(client_config().to_zenoh(), zenoh.Config)
