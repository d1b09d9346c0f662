"""Access control on the bus, over 127.0.0.1: the router's authentication and access-control list
come from the service list; a client without credentials is refused, a service cannot put on
another's keys, a read-only client subscribes and cannot publish; TLS links with test certificates.

A denied put is dropped at the router, silently to its publisher. So that "nothing arrived" means
"dropped" and not "not yet": a denied put is followed, on the same session, by something the
router surely forwards or answers (a permitted put, or a liveliness query), and a subscriber that
got what came after it would have got the denied one first (one link, one priority: in order).
"""

from __future__ import annotations

import shutil
import subprocess
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from hitchview.errors import ConfigError
from hitchview.service.catalog import PROFILES, ServiceEntry, load_service_list
from hitchview.testing import fuzzed_inputs
from hitchview.transport import client_config, keys, open_session, router_config
from hitchview.transport.router import open_router
from hitchview.transport.security import (
    BUS_PREFIX,
    AccessControl,
    BusCredentials,
    CredentialsFile,
    TlsFiles,
    load_credentials_file,
)
from hitchview.transport.testing import local_router, loopback_endpoint, wait_until, write_credentials_file

REPO = Path(__file__).resolve().parents[3]
SERVICE_LIST = REPO / "services" / "services.yaml"
MAKE_TEST_CERTS = REPO / "deploy" / "security" / "make-test-certs.sh"
CREDENTIALS_EXAMPLE = REPO / "deploy" / "security" / "credentials.example.yaml"
VEHICLE = "v1"
READER = "viewer"
WAIT_S = 5.0


def _entries() -> list[ServiceEntry]:
    return load_service_list(SERVICE_LIST)


@pytest.fixture
def users(tmp_path: Path) -> CredentialsFile:
    """Every service of the list and one read-only user, each with a random password."""
    names = [entry.name for entry in _entries()]
    return load_credentials_file(write_credentials_file(tmp_path / "credentials.yaml", names, [READER]))


@pytest.fixture
def endpoint(users: CredentialsFile) -> Iterator[str]:
    """A router with access control on, on a free loopback port."""
    with local_router(AccessControl(users, _entries(), source=str(SERVICE_LIST))) as endpoint:
        yield endpoint


@pytest.fixture
def connect_as(endpoint: str, users: CredentialsFile) -> Iterator[Callable[[str], zenoh.Session]]:
    """Client sessions authenticated as a user of the file; closed after the test."""
    sessions: list[zenoh.Session] = []

    def _connect(user: str) -> zenoh.Session:
        session = open_session(client_config(endpoint, credentials=users.credentials_for(user)))
        sessions.append(session)
        return session

    yield _connect
    for session in reversed(sessions):
        session.close()


class Inbox:
    """What a subscriber got: (key, payload) in arrival order."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self._lock = threading.Lock()
        self._got: list[tuple[str, bytes]] = []
        self.subscriber = session.declare_subscriber(key_expr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._got.append((str(sample.key_expr), sample.payload.to_bytes()))

    @property
    def got(self) -> list[tuple[str, bytes]]:
        with self._lock:
            return list(self._got)

    def wait_for(self, key: str, payload: bytes) -> bool:
        return wait_until(lambda: (key, payload) in self.got, WAIT_S)


def _declared(publisher_session: zenoh.Session, key: str) -> None:
    """Wait until the router has told `publisher_session` of a subscriber of `key` (routes are up)."""
    publisher = publisher_session.declare_publisher(key)
    try:
        assert wait_until(lambda: publisher.matching_status.matching, WAIT_S), key
    finally:
        publisher.undeclare()


def _round_trip(session: zenoh.Session) -> None:
    """A liveliness query and its end: the router has handled everything `session` sent before."""
    list(session.liveliness().get(keys.alive(keys.WILDCARD, keys.WILDCARD), timeout=WAIT_S))


# ==== Authentication ===================================================================================
def test_a_client_without_credentials_is_refused(endpoint: str, users: CredentialsFile) -> None:
    with pytest.raises(zenoh.ZError):
        open_session(client_config(endpoint))
    wrong = BusCredentials(user="can-gateway", password="not-its-password")
    with pytest.raises(zenoh.ZError):
        open_session(client_config(endpoint, credentials=wrong))
    stranger = BusCredentials(user="stranger", password="whatever")
    with pytest.raises(zenoh.ZError):
        open_session(client_config(endpoint, credentials=stranger))
    # ...while the service's own credentials open a session.
    with open_session(client_config(endpoint, credentials=users.credentials_for("can-gateway"))) as session:
        assert session.info.routers_zid()


# ==== Who may put what =================================================================================
def test_a_service_cannot_publish_another_service_s_keys(connect_as: Callable[[str], zenoh.Session]) -> None:
    watcher = Inbox(connect_as(READER), f"{keys.ROOT}/{VEHICLE}/**")
    visual = connect_as("visual-estimator")
    fusion = connect_as("orientation-fusion")
    gateway = connect_as("can-gateway")
    for session in (visual, fusion, gateway):
        _declared(session, keys.orientation_fused(VEHICLE))

    # The visual estimator tries the IMU, the fused orientation, the BEV and another's health...
    stolen = {
        keys.imu_orientation(VEHICLE, "tractor"),
        keys.can_frames(VEHICLE, "can0"),
        keys.orientation_fused(VEHICLE),
        keys.bev_image(VEHICLE),
        keys.health(VEHICLE, "orientation-fusion"),
    }
    for key in sorted(stolen):
        visual.put(key, b"forged")
    # ...then puts on its own key: the watcher gets that, and none of the forged ones before it.
    visual.put(keys.articulation_visual(VEHICLE), b"own")
    assert watcher.wait_for(keys.articulation_visual(VEHICLE), b"own")
    visual.put(keys.articulation_visual(VEHICLE), b"own2")
    assert watcher.wait_for(keys.articulation_visual(VEHICLE), b"own2")
    assert not [item for item in watcher.got if item[1] == b"forged"], watcher.got

    # The rightful publishers of those keys get through.
    fusion.put(keys.orientation_fused(VEHICLE), b"fused")
    gateway.put(keys.imu_orientation(VEHICLE, "tractor"), b"imu")
    gateway.put(keys.can_frames(VEHICLE, "can0"), b"frames")
    gateway.put(keys.health(VEHICLE, "can-gateway"), b"healthy")
    assert watcher.wait_for(keys.orientation_fused(VEHICLE), b"fused")
    assert watcher.wait_for(keys.health(VEHICLE, "can-gateway"), b"healthy")
    assert {
        (keys.imu_orientation(VEHICLE, "tractor"), b"imu"),
        (keys.can_frames(VEHICLE, "can0"), b"frames"),
    } <= set(watcher.got)
    # The gateway cannot put the fusion's orientation either (its own key after it arrives, not that).
    gateway.put(keys.orientation_fused(VEHICLE), b"forged")
    gateway.put(keys.imu_orientation(VEHICLE, "trailer"), b"imu2")
    assert watcher.wait_for(keys.imu_orientation(VEHICLE, "trailer"), b"imu2")
    assert not [item for item in watcher.got if item[1] == b"forged"], watcher.got


def test_a_service_declares_only_its_own_liveliness_token(connect_as: Callable[[str], zenoh.Session]) -> None:
    watcher = connect_as(READER)
    alive: list[str] = []
    subscriber = watcher.liveliness().declare_subscriber(
        keys.alive(VEHICLE, keys.WILDCARD), lambda sample: alive.append(str(sample.key_expr))
    )
    gateway = connect_as("can-gateway")
    forged = gateway.liveliness().declare_token(keys.alive(VEHICLE, "orientation-fusion"))
    own = gateway.liveliness().declare_token(keys.alive(VEHICLE, "can-gateway"))
    assert wait_until(lambda: keys.alive(VEHICLE, "can-gateway") in alive, WAIT_S)
    _round_trip(gateway)
    assert keys.alive(VEHICLE, "orientation-fusion") not in alive
    for declared in (own, forged, subscriber):
        declared.undeclare()


def test_a_reader_subscribes_to_bev_and_fused_orientation_and_cannot_publish(
    connect_as: Callable[[str], zenoh.Session],
) -> None:
    reader = connect_as(READER)
    bev = Inbox(reader, keys.bev_image(VEHICLE))
    fused = Inbox(reader, keys.orientation_fused(VEHICLE))
    renderer = connect_as("bev-renderer")
    fusion = connect_as("orientation-fusion")
    _declared(renderer, keys.bev_image(VEHICLE))
    _declared(fusion, keys.orientation_fused(VEHICLE))
    renderer.put(keys.bev_image(VEHICLE), b"bev")
    fusion.put(keys.orientation_fused(VEHICLE), b"fused")
    assert bev.wait_for(keys.bev_image(VEHICLE), b"bev")
    assert fused.wait_for(keys.orientation_fused(VEHICLE), b"fused")

    # Its puts reach nobody else (its own session's subscribers get them: zenoh delivers those locally).
    other_reader = connect_as(READER)
    watcher = Inbox(other_reader, f"{keys.ROOT}/{VEHICLE}/**")
    _declared(renderer, keys.bev_image(VEHICLE))
    for key in (keys.bev_image(VEHICLE), keys.orientation_fused(VEHICLE), keys.health(VEHICLE, READER)):
        reader.put(key, b"forged")
    _round_trip(reader)
    renderer.put(keys.bev_image(VEHICLE), b"bev2")
    assert watcher.wait_for(keys.bev_image(VEHICLE), b"bev2")
    assert not [item for item in watcher.got if item[1] == b"forged"], watcher.got


# ==== The list comes from the service list =============================================================
def test_generated_acl_matches_the_service_list(users: CredentialsFile) -> None:
    entries = _entries()
    access = AccessControl(users, entries)
    for entry in entries:
        assert access.puts_allowed(entry.name) == (
            *(f"{BUS_PREFIX}/{expr}" for expr in entry.publishes),
            keys.health(keys.WILDCARD, entry.name),
            keys.log(keys.WILDCARD, entry.name),
        ), entry.name
    assert access.puts_allowed(READER) == ()
    assert access.puts_allowed("stranger") == ()

    # zenoh's own form: deny by default, one subject and one policy per service, every user may read.
    acl = access.acl_json()
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {rule["id"]: rule for rule in acl["rules"]}
    for entry in entries:
        rule = rules[f"put-{entry.name}"]
        assert rule["flows"] == ["ingress"] and set(rule["messages"]) == {"put", "delete"}
        assert tuple(rule["key_exprs"]) == access.puts_allowed(entry.name)
        assert rules[f"alive-{entry.name}"]["key_exprs"] == [keys.alive(keys.WILDCARD, entry.name)]
    everyone = next(subject for subject in acl["subjects"] if subject["id"] == "everyone")
    assert set(everyone["usernames"]) == {entry.name for entry in entries} | {READER}


def _publishers(entries: list[ServiceEntry], key: str) -> set[str]:
    """The entries whose `publishes` covers `key` (a concrete key of vehicle VEHICLE)."""
    key_expr = zenoh.KeyExpr(key)
    return {
        entry.name
        for entry in entries
        if any(zenoh.KeyExpr(f"{BUS_PREFIX}/{expr}").includes(key_expr) for expr in entry.publishes)
    }


def test_the_service_list_grants_each_key_to_its_publisher_only() -> None:
    on_vehicle = [entry for entry in _entries() if entry.runs_in("vehicle")]
    # The examples: on a vehicle only the can-gateway puts imu/** and can/**, only the
    # orientation-fusion orientation/**, only the bev-renderer bev/**.
    assert _publishers(on_vehicle, keys.imu_orientation(VEHICLE, "trailer")) == {"can-gateway"}
    assert _publishers(on_vehicle, keys.can_frames(VEHICLE, "can0")) == {"can-gateway"}
    assert _publishers(on_vehicle, keys.orientation_fused(VEHICLE)) == {"orientation-fusion"}
    assert _publishers(on_vehicle, keys.bev_image(VEHICLE)) == {"bev-renderer"}
    assert _publishers(on_vehicle, keys.articulation_visual(VEHICLE)) == {"visual-estimator"}
    assert _publishers(on_vehicle, keys.camera_image(VEHICLE, "cam3")) == {"camera-agent-cam3"}
    assert _publishers(on_vehicle, keys.truth_tf(VEHICLE)) == set()  # no ground truth on a vehicle
    # The simulated vehicle stands in for the cameras and the CAN bus; a replay puts back what the
    # sensors sent (the services compute the rest again), never the services' outputs.
    everywhere = _entries()
    assert _publishers(everywhere, keys.can_frames(VEHICLE, "can0")) == {"can-gateway", "sim", "replay"}
    assert _publishers(everywhere, keys.imu_orientation(VEHICLE, "tractor")) == {"can-gateway"}
    for derived in (
        keys.orientation_fused(VEHICLE),
        keys.bev_image(VEHICLE),
        keys.articulation_visual(VEHICLE),
    ):
        assert not {"sim", "replay"} & _publishers(everywhere, derived), derived
    # In every profile each data key but the simulator's truth has a publisher.
    for profile in PROFILES:
        entries = [entry for entry in everywhere if entry.runs_in(profile)]
        for spec in keys.KEY_SPECS:
            values = {
                param: "cam1" if param == "cam_id" else "tractor" if param == "body" else "x"
                for param in spec.params
            }
            key = spec.key(**{**values, "vehicle": VEHICLE})
            if spec.pattern.startswith(f"{keys.ROOT}/{{vehicle}}/truth/") and profile == "vehicle":
                continue
            if spec in (keys.HEALTH, keys.LOG):
                continue  # each service's own, not in `publishes`
            assert _publishers(entries, key), (profile, key)


def test_a_profile_leaves_the_others_entries_without_rights(tmp_path: Path) -> None:
    path = tmp_path / "credentials.yaml"
    path.write_text("profile: vehicle\nservices: {can-gateway: pw-1}\nreaders: {viewer: pw-2}\n")
    access = AccessControl(load_credentials_file(path), _entries())
    assert access.puts_allowed("can-gateway")
    path.write_text("profile: vehicle\nservices: {can-gateway: pw-1, sim: pw-3}\n")
    with pytest.raises(ConfigError, match=r"sim: no such entry of profile vehicle"):
        AccessControl(load_credentials_file(path), _entries())


# ==== Bad input =========================================================================================
@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("services: [can-gateway]\n", "services"),
        ("services: {can-gateway: ''}\n", "password"),
        ("services: {'bad:name': pw}\n", "bad:name"),
        ("services: {can-gateway: pw}\nreaders: {can-gateway: pw2}\n", "more than one"),
        ("{}\n", "no users"),
        ("- a list\n", "expected a mapping"),
        ("services: {a: [\n", "not valid YAML"),
        ("service: {can-gateway: pw}\n", "service"),
    ],
)
def test_a_bad_credentials_file_is_one_clear_error(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "credentials.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as raised:
        load_credentials_file(path)
    assert str(path) in str(raised.value) and "pw2" not in str(raised.value)


def test_unknown_services_and_bad_publishes_are_errors(tmp_path: Path, users: CredentialsFile) -> None:
    path = tmp_path / "credentials.yaml"
    path.write_text("services: {can-gatway: secret-pw}\n")
    with pytest.raises(ConfigError, match="can-gatway: no such entry") as raised:
        AccessControl(load_credentials_file(path), _entries())
    assert "secret-pw" not in str(raised.value)
    typo = ServiceEntry(
        name="can-gateway",
        main="services/can-gateway/main.py",
        settings="services/can-gateway/settings.example.yaml",
        publishes=("imus/**",),
    )
    gateway_only = CredentialsFile.model_validate({"services": {"can-gateway": "pw-1"}})
    with pytest.raises(ConfigError, match=r"can-gateway: publishes 'imus/\*\*': no key of the layout"):
        AccessControl(gateway_only, [typo])
    with pytest.raises(ConfigError, match="link user"):
        AccessControl(users, _entries(), link_user=READER)


def test_the_example_credentials_file_loads_and_covers_the_service_list() -> None:
    users = load_credentials_file(CREDENTIALS_EXAMPLE)
    access = AccessControl(users, _entries())
    assert set(users.services) == {entry.name for entry in _entries()}
    assert users.readers and access.acl_json()["enabled"]


# ==== TLS ===============================================================================================
@pytest.fixture(scope="module")
def certificates(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A test CA and certificates for router-a, router-b and a viewer, made by the deployment's script."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make test certificates")
    out = tmp_path_factory.mktemp("certs")
    subprocess.run(
        ["bash", str(MAKE_TEST_CERTS), str(out), "router-a", "router-b", READER],
        check=True,
        capture_output=True,
    )
    return out


def _tls(certificates: Path, name: str | None = None, *, mutual: bool = False) -> TlsFiles:
    own = (
        {}
        if name is None
        else {
            "certificate": str(certificates / f"{name}.pem"),
            "private_key": str(certificates / f"{name}.key"),
        }
    )
    return TlsFiles(root_ca_certificate=str(certificates / "ca.pem"), mutual=mutual, **own)


def _tls_endpoint() -> str:
    return loopback_endpoint().replace("tcp/", "tls/", 1)


def test_a_client_talks_to_the_router_over_tls(certificates: Path, users: CredentialsFile) -> None:
    endpoint = _tls_endpoint()
    access = AccessControl(users, _entries())
    with (
        access.router_config(router_config(endpoint, tls=_tls(certificates, "router-a"))) as config,
        open_router(config),
    ):
        with pytest.raises(zenoh.ZError):  # no CA to trust the router's certificate with
            open_session(client_config(endpoint, credentials=users.credentials_for(READER)))
        tls = _tls(certificates)
        with (
            open_session(
                client_config(endpoint, credentials=users.credentials_for(READER), tls=tls)
            ) as reader,
            open_session(
                client_config(endpoint, credentials=users.credentials_for("bev-renderer"), tls=tls)
            ) as renderer,
        ):
            inbox = Inbox(reader, keys.bev_image(VEHICLE))
            _declared(renderer, keys.bev_image(VEHICLE))
            renderer.put(keys.bev_image(VEHICLE), b"bev over tls")
            assert inbox.wait_for(keys.bev_image(VEHICLE), b"bev over tls")


def test_two_ecus_link_over_mutual_tls_with_access_control(certificates: Path, tmp_path: Path) -> None:
    # One deployment's credentials on both ECUs: each router is a `routers` user of the other.
    names = [entry.name for entry in _entries()]
    path = write_credentials_file(tmp_path / "credentials.yaml", names, [READER], ["router-a", "router-b"])
    users = load_credentials_file(path)
    a_endpoint = _tls_endpoint()
    a = AccessControl(users, _entries())
    b = AccessControl(users, _entries(), link_user="router-b")
    a_config = router_config(a_endpoint, tls=_tls(certificates, "router-a", mutual=True))
    b_endpoint = loopback_endpoint()
    b_config = router_config(
        b_endpoint, connect=(a_endpoint,), tls=_tls(certificates, "router-b", mutual=True)
    )
    # Router a asks for certificates (mTLS): its clients over tls/ show their own, of the same CA (a
    # router's certificate is a router's: its common name is one of the `routers`).
    reader_credentials, reader_tls = users.credentials_for(READER), _tls(certificates, READER, mutual=True)
    gateway_credentials = users.credentials_for("can-gateway")
    with (
        a.router_config(a_config) as a_secured,
        open_router(a_secured),
        b.router_config(b_config) as b_secured,
        open_router(b_secured),
        open_session(client_config(a_endpoint, credentials=reader_credentials, tls=reader_tls)) as reader,
        open_session(client_config(b_endpoint, credentials=gateway_credentials)) as gateway,
    ):
        inbox = Inbox(reader, f"{keys.ROOT}/{VEHICLE}/**")
        _declared(gateway, keys.imu_orientation(VEHICLE, "tractor"))
        # Router b applies its list to its own client; router a trusts router b's link.
        gateway.put(keys.orientation_fused(VEHICLE), b"forged")
        gateway.put(keys.imu_orientation(VEHICLE, "tractor"), b"imu across ECUs")
        assert inbox.wait_for(keys.imu_orientation(VEHICLE, "tractor"), b"imu across ECUs")
        assert not [item for item in inbox.got if item[1] == b"forged"]


# --- damaged credentials files: a ConfigError naming the file, never a password or a traceback ---------

FUZZ_CASES = 45
FUZZ_SEED = 15


def test_a_damaged_credentials_file_is_a_config_error_naming_the_file(tmp_path: Path) -> None:
    valid = write_credentials_file(
        tmp_path / "valid.yaml", services=["can-gateway", "recorder"], readers=[READER]
    )
    passwords = [secret.get_secret_value() for secret in load_credentials_file(valid).all_users().values()]
    for i, (kind, data) in enumerate(fuzzed_inputs(valid.read_bytes(), FUZZ_CASES, FUZZ_SEED)):
        path = tmp_path / f"damaged{i}.yaml"
        path.write_bytes(data)
        try:
            load_credentials_file(path)
        except ConfigError as exc:
            message = str(exc)
            assert message.startswith(f"{path}: ") and "\n" not in message, (kind, message)
            assert not any(password in message for password in passwords), kind
        else:  # a cut or a flip inside a password leaves a valid file
            assert kind != "random bytes", kind
