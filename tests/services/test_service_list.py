"""services/services.yaml: every entry is a complete service folder, and compose.yaml runs exactly these."""

from __future__ import annotations

from pathlib import Path

import yaml

from hitchview.config.vehicle import load_vehicle
from hitchview.service import load_service_list, load_settings
from hitchview.service.catalog import PROFILES, SERVICE_FILES
from hitchview.service.runtime import Service

REPO = Path(__file__).resolve().parents[2]
SERVICE_LIST = REPO / "services" / "services.yaml"
# compose services that are not services of the list (infrastructure).
COMPOSE_INFRASTRUCTURE = {"router"}
# Where compose mounts the stack's one vehicle file (HITCHVIEW_VEHICLE_FILE on the host), read-only.
VEHICLE_IN_CONTAINER = "/etc/hitchview/vehicle.yaml"


def _compose_services() -> dict[str, dict]:
    return yaml.safe_load((REPO / "compose.yaml").read_text())["services"]


def test_every_entry_is_a_complete_service_folder() -> None:
    entries = load_service_list(SERVICE_LIST)
    assert [e.name for e in entries][:1] == ["can-gateway"]
    for entry in entries:
        folder = REPO / entry.folder
        for name in SERVICE_FILES:
            assert (folder / name).is_file(), f"{entry.folder}/{name} missing"
        assert (REPO / entry.main).is_file() and (REPO / entry.settings).is_file()


def test_every_example_settings_file_loads() -> None:
    # The entry point names its service class; the settings file must load with that class's settings.
    # With the entry's own environment: what sets apart several entries of one folder applies.
    from hitchview.nodes.bev_renderer.service import BevRendererService
    from hitchview.nodes.camera_agent.service import CameraAgentService
    from hitchview.nodes.can_gateway.service import CanGatewayService
    from hitchview.nodes.orientation_fusion.service import OrientationFusionService
    from hitchview.nodes.recorder.service import RecorderService
    from hitchview.nodes.replay.service import ReplayService
    from hitchview.nodes.sim.service import SimService
    from hitchview.nodes.visual_estimator.service import VisualEstimatorService

    classes: dict[str, type[Service]] = {
        f"services/{service.name}": service
        for service in (
            CanGatewayService,
            VisualEstimatorService,
            OrientationFusionService,
            CameraAgentService,
            BevRendererService,
            SimService,
            RecorderService,
            ReplayService,
        )
    }
    for entry in load_service_list(SERVICE_LIST):
        assert entry.folder in classes, f"add {entry.folder}'s service class to this test"
        service_cls = classes[entry.folder]
        assert f"import {service_cls.__name__}" in (REPO / entry.main).read_text()
        settings = load_settings(service_cls.settings_class, REPO / entry.settings, entry.environment)
        assert load_vehicle(settings.vehicle).imus  # a shipped name: found from any directory
        # Its health / alive name is the entry's: several entries of one service never share one.
        assert (settings.service_name or service_cls.name) == entry.name


def test_one_camera_agent_per_camera_of_the_vehicle() -> None:
    agents = [e for e in load_service_list(SERVICE_LIST) if e.folder == "services/camera-agent"]
    vehicle = load_vehicle("sim-tractor-trailer")  # the example settings' vehicle
    assert [e.environment["HITCHVIEW_CAMERA"] for e in agents] == [cam.id for cam in vehicle.cameras]


def test_compose_runs_exactly_the_listed_services() -> None:
    compose = _compose_services()
    entries = {e.name: e for e in load_service_list(SERVICE_LIST)}
    in_compose = set(compose) - COMPOSE_INFRASTRUCTURE
    assert in_compose == set(entries), (
        f"only in compose: {in_compose - set(entries)}, only in services.yaml: {set(entries) - in_compose}"
    )
    for name in in_compose:
        service = compose[name]
        assert [*service["entrypoint"], *service["command"]] == entries[name].command(), name
        # The compose stack's router, not the settings file's, and only after the router is up; the
        # entry's own variables, and beyond them only the deployment's (`${VARIABLE:-default}`).
        router = compose["router"]["command"][2]
        expected = {
            "HITCHVIEW_ROUTER": router,
            "HITCHVIEW_VEHICLE": VEHICLE_IN_CONTAINER,
            **entries[name].environment,
        }
        environment = service["environment"]
        assert {key: environment.get(key) for key in expected} == expected, name
        extra = {key: value for key, value in environment.items() if key not in expected}
        assert all(str(value).startswith("${") for value in extra.values()), (name, extra)
        assert service["depends_on"]["router"]["condition"] == "service_healthy", name


def test_compose_profiles_are_the_list_s() -> None:
    # An entry of every profile runs in each (no `profiles:`); the others only in theirs.
    compose = _compose_services()
    for entry in load_service_list(SERVICE_LIST):
        service = compose[entry.name]
        if set(entry.profiles) == set(PROFILES):
            assert "profiles" not in service, entry.name
        else:
            assert service["profiles"] == list(entry.profiles), entry.name
    for name in COMPOSE_INFRASTRUCTURE:
        assert "profiles" not in compose[name], name
    by_profile = {p: {e.name for e in load_service_list(SERVICE_LIST) if e.runs_in(p)} for p in PROFILES}
    assert {name for name in by_profile["vehicle"] if name.startswith("camera-agent-")} == {
        f"camera-agent-cam{i}" for i in range(1, 7)
    }
    assert "sim" in by_profile["sim"] and "sim" not in by_profile["vehicle"] | by_profile["replay"]
    assert "replay" in by_profile["replay"] and "replay" not in by_profile["vehicle"] | by_profile["sim"]


def test_compose_mounts_the_vehicle_file_and_checks_each_service_s_health() -> None:
    compose = _compose_services()
    router = compose["router"]["command"][2]
    for entry in load_service_list(SERVICE_LIST):
        service = compose[entry.name]
        mounts = [volume for volume in service["volumes"] if volume.endswith(f":{VEHICLE_IN_CONTAINER}:ro")]
        assert len(mounts) == 1 and mounts[0].startswith("${HITCHVIEW_VEHICLE_FILE:-./"), entry.name
        default = mounts[0].removeprefix("${HITCHVIEW_VEHICLE_FILE:-").split("}", 1)[0]
        assert load_vehicle(REPO / default).name == "sim-tractor-trailer"  # the sim's vehicle
        # `hitchview health NAME` (as its module: it starts faster) on the entry's health name.
        check = service["healthcheck"]["test"]
        assert check[:4] == ["CMD", "python3", "-m", "hitchview.commands.health"], entry.name
        assert check[4:9] == [entry.name, "--router", router, "--vehicle", VEHICLE_IN_CONTAINER], entry.name
        # What a replay is done with stays down; everything else comes back.
        assert service["restart"] == ("no" if entry.name == "replay" else "unless-stopped"), entry.name


def test_the_image_holds_the_services() -> None:
    dockerfile = (REPO / "deploy" / "docker" / "Dockerfile").read_text()
    assert "COPY services /opt/hitchview/services" in dockerfile
    assert "WORKDIR /opt/hitchview" in dockerfile  # the entries' paths are relative to it
    ignore = (REPO / ".dockerignore").read_text().splitlines()
    assert "!services" in ignore
