"""Every service, every input key: random bytes, a truncated message and another schema's message go
in, the service keeps running, counts each drop, and processes the next valid input.

Each service runs in-process (`running_service`) on a real zenoh session to a router on 127.0.0.1.
What it subscribes to is recorded from its sessions (`hitchview.testing.recording_subscriptions`):
every subscriber it declares, through its context or not. The table below names each service's
inputs; `test_the_table_names_every_subscription` fails when a service subscribes to a key the
table does not cover (or the table names one it no longer subscribes to), so a new input cannot
go untested. Services without a Zenoh input (sim, replay, camera-agent) must subscribe to nothing;
a camera-agent's input is its camera source, whose bad frames the camera-agent's tests cover.

What goes to each input, and what is asserted (counters read from the service's own health):
- random bytes declaring the key's schema: not protobuf (checked here first) -> `dropped_malformed` +1;
- a valid message cut in half, declaring the key's schema: does not parse -> `dropped_malformed` +1;
- a valid message of another schema declaring its own schema -> `dropped_wrong_schema` +1 exactly
  (the recorder's own name for it: `wrong_schema_dropped`);
- the same bytes declaring the key's schema (a lying publisher). Protobuf may parse one schema's
  bytes as another (unknown fields are accepted) and the result may even pass the schema's checks,
  so this is +1 only when `codec.decode` rejects them (decided here, per key), and then the total
  is asserted exactly; when they decode, the service's own checks may still drop them (or, for a
  CAN batch, several of its "frames"): then the total is a lower bound;
- per input, payloads that are valid protobuf but bad content for the service (a truncated JPEG in
  a CompressedImage, an IMU sample naming the other body, CAN frames with a DLC of 9 or too short
  for their group): +1 each. A CAN frame of a group the gateway does not decode is normal bus
  traffic: counted in `ignored`, not malformed.
Then a valid input still goes through (its `processed` counter rises), the service thread is
alive and raised nothing.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from google.protobuf.message import Message

from hitchview.adapters.can import batch_from_messages
from hitchview.adapters.images import compressed_image, encode_jpeg
from hitchview.can.j1939 import PGN_VDS, encode_identifier
from hitchview.config.vehicle import VehicleConfig, load_vehicle
from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import now_ns
from hitchview.errors import DecodeError
from hitchview.msgs import (
    ArticulationEstimate,
    CanFrameBatch,
    CompressedImage,
    FusedOrientation,
    ImuOrientation,
    Quaternion,
    Rotation,
    codec,
    encode,
)
from hitchview.nodes.bev_renderer.service import BevRendererService, BevRendererServiceSettings
from hitchview.nodes.camera_agent.service import CameraAgentService, CameraAgentSettings
from hitchview.nodes.can_gateway.service import CanGatewayService, CanGatewaySettings
from hitchview.nodes.orientation_fusion.service import (
    OrientationFusionService,
    OrientationFusionServiceSettings,
)
from hitchview.nodes.recorder.service import RecorderService, RecorderSettings
from hitchview.nodes.replay.service import ReplayService, ReplaySettings
from hitchview.nodes.sim.service import SimService, SimSettings
from hitchview.nodes.visual_estimator.service import VisualEstimatorService, VisualEstimatorServiceSettings
from hitchview.recording.mcap_writer import McapWriter
from hitchview.service import RunningService, Service, ServiceSettings, running_service
from hitchview.sim.imu import frames_for_sample
from hitchview.testing import SIM_VEHICLE, recording_subscriptions
from hitchview.transport import Publisher, client_config, encoding_for, keys, open_session
from hitchview.transport.testing import local_router, lossless_publisher, lossless_put, wait_until

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
BUS = "can0"
TRACTOR_SA = 0x80  # the sim vehicle's tractor IMU
WAIT_S = 10.0  # bound on each wait (a loaded 2-core machine; the first BEV render takes ~0.5 s)
RANDOM_BYTES = 200
RANDOM_SEED = 14
JPEG_QUALITY = 80
STAMP_STEP_NS = 10_000_000  # valid inputs 10 ms apart: within every service's gap and skew limits
# The sim vehicle's J1939 group (PGN 0xFEEE, engine temperature) the gateway does not decode.
UNDECODED_PGN = 0xFEEE
YAW_10 = Rotation(quaternion=Quaternion(z=0.08715574274765817, w=0.9961946980917455), yaw_deg=10.0)
IDENTITY = Rotation(quaternion=Quaternion(w=1.0))
FUSED_COVARIANCE = [0.01 if i % 8 == 0 else 0.0 for i in range(49)]  # 7x7, diagonal
VISUAL_COVARIANCE = [1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 4e-4]


class Stamps:
    """Increasing capture stamps near now (services drop inputs far from the clock)."""

    def __init__(self) -> None:
        self._next_ns = now_ns()
        self._lock = threading.Lock()

    def __call__(self) -> int:
        with self._lock:
            self._next_ns = max(self._next_ns + STAMP_STEP_NS, now_ns())
            return self._next_ns


# --- valid messages, and valid protobuf with bad content, per input ---------------------------------
def _jpeg(width: int, height: int) -> bytes:
    rng = np.random.default_rng(RANDOM_SEED)
    image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    return encode_jpeg(image, JPEG_QUALITY)


def _valid_image(vehicle: VehicleConfig, cam: str, stamp_ns: int) -> CompressedImage:
    camera = vehicle.camera(cam)
    return compressed_image(_jpeg(camera.width, camera.height), "jpeg", stamp_ns, f"{cam}_optical")


def _image_inputs(
    vehicle: VehicleConfig, camera_ids: list[str], processed: str, partners: Mapping[str, str] | None = None
) -> list[Input]:
    """One input per camera; with `partners`, each valid image goes with one of the partner camera at
    the same stamp (the visual estimator only takes frames that make a pair)."""
    out = []
    for cam in camera_ids:
        camera = vehicle.camera(cam)
        jpeg = _jpeg(camera.width, camera.height)

        def valid(stamp_ns: int, cam: str = cam, jpeg: bytes = jpeg) -> Message:
            return compressed_image(jpeg, "jpeg", stamp_ns, f"{cam}_optical")

        with_valid = None
        if partners is not None:
            partner = partners[cam]

            def with_valid(stamp_ns: int, partner: str = partner) -> list[tuple[str, Message]]:
                return [(keys.camera_image(VEHICLE, partner), _valid_image(vehicle, partner, stamp_ns))]

        def cut_jpeg(stamp_ns: int, cam: str = cam, jpeg: bytes = jpeg) -> Message:
            return compressed_image(jpeg[: len(jpeg) // 2], "jpeg", stamp_ns, f"{cam}_optical")

        out.append(
            Input(
                keys.camera_image(VEHICLE, cam),
                CompressedImage,
                valid,
                _counter(processed),
                bad_content=[(cut_jpeg, 1)],
                with_valid=with_valid,
            )
        )
    return out


def _imu(body: str, stamp_ns: int) -> ImuOrientation:
    valid = ImuOrientation.VALID_ROLL | ImuOrientation.VALID_PITCH | ImuOrientation.VALID_YAW
    return ImuOrientation(
        stamp_ns=stamp_ns, frame_id=body, roll_deg=1.0, pitch_deg=-0.5, yaw_deg=30.0, valid_mask=valid
    )


def _visual(stamp_ns: int, frame_id: str = "tractor") -> ArticulationEstimate:
    return ArticulationEstimate(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        child_frame_id="trailer",
        rotation=YAW_10,
        confidence=0.8,
        covariance=VISUAL_COVARIANCE,
    )


def _fused(stamp_ns: int, status: Any = FusedOrientation.STATUS_OK) -> FusedOrientation:
    return FusedOrientation(
        stamp_ns=stamp_ns,
        frame_id="tractor",
        child_frame_id="trailer",
        relative=YAW_10,
        covariance=FUSED_COVARIANCE,
        tractor_in_bev=IDENTITY,
        trailer_in_bev=YAW_10,
        status=status,
    )


def _imu_batch(stamp_ns: int) -> CanFrameBatch:
    sample = ImuSample(stamp_ns, "tractor", TRACTOR_SA, 1.0, 2.0, 30.0)
    return batch_from_messages(frames_for_sample(sample), BUS)


def _bad_frames(stamp_ns: int) -> CanFrameBatch:
    """Two malformed frames (a classic frame of 9 bytes; a VDS of 3 bytes, it needs 6) and one of a
    group the gateway does not decode (not malformed)."""
    batch = CanFrameBatch(stamp_ns=stamp_ns, frame_id=BUS)
    vds = encode_identifier(PGN_VDS, TRACTOR_SA)
    batch.frames.add(stamp_ns=stamp_ns, arbitration_id=vds, is_extended_id=True, data=bytes(9))
    batch.frames.add(stamp_ns=stamp_ns, arbitration_id=vds, is_extended_id=True, data=bytes(3))
    undecoded = encode_identifier(UNDECODED_PGN, TRACTOR_SA)
    batch.frames.add(stamp_ns=stamp_ns, arbitration_id=undecoded, is_extended_id=True, data=bytes(8))
    return batch


def _counter(*names: str, minus: str | None = None) -> Callable[[Mapping[str, int]], int]:
    def read(counters: Mapping[str, int]) -> int:
        return sum(counters[n] for n in names) - (counters[minus] if minus else 0)

    return read


# --- the table -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Input:
    """One subscription of a service and how to exercise it."""

    subscribed: str  # the key expression the service declares
    schema: type[Message]
    valid: Callable[[int], Message]  # a valid message at a capture stamp
    processed: Callable[[Mapping[str, int]], int]  # rises when a valid input went through
    send_key: str | None = None  # a concrete key under `subscribed` (default: `subscribed`)
    # Valid protobuf of the schema, bad for the service: (message at a stamp, malformed units in it).
    bad_content: list[tuple[Callable[[int], Message], int]] = field(default_factory=list)
    # What else goes out with each valid message, at its stamp: [(key, message)].
    with_valid: Callable[[int], list[tuple[str, Message]]] | None = None

    @property
    def key(self) -> str:
        return self.send_key or self.subscribed

    @property
    def id(self) -> str:
        return self.subscribed.removeprefix(f"hitchview/{VEHICLE}/")


@dataclass(frozen=True)
class Case:
    service: type[Service[Any]]
    settings: Callable[[str, Path], ServiceSettings]
    inputs: list[Input]
    wrong_schema_counter: str = "dropped_wrong_schema"


def _cases() -> dict[str, Case]:
    vehicle = load_vehicle(SIM_VEHICLE)
    all_cameras = [camera.id for camera in vehicle.cameras]
    partners = {p.tractor_camera: p.trailer_camera for p in vehicle.visual_pairs}
    partners.update({trailer: tractor for tractor, trailer in list(partners.items())})
    vehicle_file = str(SIM_VEHICLE)
    imu_key = keys.imu_orientation(VEHICLE, "tractor")
    return {
        "can-gateway": Case(
            CanGatewayService,
            lambda router, _: CanGatewaySettings.model_validate(
                {"vehicle": vehicle_file, "router": router, "input": {"kind": "remote", "bus": BUS}}
            ),
            [
                Input(
                    keys.can_frames(VEHICLE, BUS),
                    CanFrameBatch,
                    _imu_batch,
                    _counter("samples_published"),
                    bad_content=[(_bad_frames, 2)],
                )
            ],
        ),
        "orientation-fusion": Case(
            OrientationFusionService,
            lambda router, _: OrientationFusionServiceSettings(vehicle=vehicle_file, router=router),
            [
                *(
                    Input(
                        keys.imu_orientation(VEHICLE, body),
                        ImuOrientation,
                        lambda stamp_ns, body=body: _imu(body, stamp_ns),
                        _counter("imu_samples"),
                        bad_content=[(lambda stamp_ns, other=other: _imu(other, stamp_ns), 1)],
                    )
                    for body, other in (("tractor", "trailer"), ("trailer", "tractor"))
                ),
                Input(
                    keys.articulation_visual(VEHICLE),
                    ArticulationEstimate,
                    _visual,
                    _counter("visual_received", minus="visual_malformed"),
                    bad_content=[(lambda stamp_ns: _visual(stamp_ns, frame_id="trailer"), 1)],
                ),
            ],
        ),
        "visual-estimator": Case(
            VisualEstimatorService,
            lambda router, _: VisualEstimatorServiceSettings(vehicle=vehicle_file, router=router),
            _image_inputs(vehicle, sorted(partners), "images_decoded", partners),
        ),
        "bev-renderer": Case(
            BevRendererService,
            lambda router, _: BevRendererServiceSettings(vehicle=vehicle_file, router=router),
            [
                *_image_inputs(vehicle, all_cameras, "renders"),  # a valid image: a BEV goes out
                Input(
                    keys.orientation_fused(VEHICLE),
                    FusedOrientation,
                    _fused,
                    _counter("orientations_received"),
                    bad_content=[(lambda stamp_ns: _fused(stamp_ns, status=99), 1)],  # no such status
                ),
            ],
        ),
        "recorder": Case(
            RecorderService,
            # The IMU keys only: everything of the vehicle would include its own health (1 Hz),
            # and `messages_written` would rise without the valid input.
            lambda router, tmp: RecorderSettings(
                vehicle=vehicle_file,
                router=router,
                output=str(tmp / "rec.mcap"),
                keys=[keys.imu_orientation(VEHICLE, "*")],
            ),
            [
                Input(
                    keys.imu_orientation(VEHICLE, "*"),
                    ImuOrientation,
                    lambda stamp_ns: _imu("tractor", stamp_ns),
                    _counter("messages_written"),
                    send_key=imu_key,
                )
            ],
            wrong_schema_counter="wrong_schema_dropped",
        ),
    }


CASES = _cases()
INPUTS = [(name, inp) for name, case in CASES.items() for inp in case.inputs]


# --- the running services ----------------------------------------------------------------------------
@dataclass
class Running:
    service: RunningService
    subscribed: list[str]
    session: zenoh.Session
    stamps: Stamps


@pytest.fixture(scope="module")
def router() -> Iterator[str]:
    with local_router() as endpoint:
        yield endpoint


class Services:
    """The services of CASES, each started on first use and kept for the module's tests (a start
    builds a renderer's tables or an estimator: seconds); all stopped at the end."""

    def __init__(self, router: str, tmp: pytest.TempPathFactory) -> None:
        self._router = router
        self._tmp = tmp
        self._running: dict[str, Running] = {}
        self._sessions: list[zenoh.Session] = []

    def get(self, name: str) -> Running:
        if name not in self._running:
            case = CASES[name]
            settings = case.settings(self._router, self._tmp.mktemp(name))
            with recording_subscriptions() as subscribed:
                service = running_service(case.service, settings).start()
            session = open_session(client_config(self._router))
            self._sessions.append(session)
            self._running[name] = Running(service, list(subscribed), session, Stamps())
        return self._running[name]

    def close(self) -> None:
        for running in self._running.values():
            running.service.stop()
        for session in self._sessions:
            session.close()


@pytest.fixture(scope="module")
def services(router: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Services]:
    pool = Services(router, tmp_path_factory)
    try:
        yield pool
    finally:
        pool.close()


def _random_bytes(schema: type[Message]) -> bytes:
    payload = np.random.default_rng(RANDOM_SEED).integers(0, 256, RANDOM_BYTES, dtype=np.uint8).tobytes()
    with pytest.raises(DecodeError):  # the test's premise: these bytes are no message of the schema
        codec.decode(schema, payload)
    return payload


def _truncated(schema: type[Message], payload: bytes) -> bytes:
    cut = payload[: len(payload) // 2]
    with pytest.raises(DecodeError):  # cut inside a field: protobuf cannot parse it
        codec.decode(schema, cut)
    return cut


def _other_schema(schema: type[Message], stamp_ns: int) -> Message:
    """A valid message of a schema other than the key's."""
    if schema is ImuOrientation:
        return _visual(stamp_ns)
    return _imu("tractor", stamp_ns)


def _rejected(schema: type[Message], payload: bytes) -> bool:
    try:
        codec.decode(schema, payload)
    except DecodeError:
        return True
    return False


def _send_valid(
    publisher: Publisher[Any], session: zenoh.Session, inp: Input, svc: RunningService, stamps: Stamps
) -> None:
    """Put valid messages until one is processed (the first may race the routes); fail if none is."""
    health = svc.ctx.health
    before = inp.processed(health.counters())

    def went_through() -> bool:
        if inp.processed(health.counters()) > before:
            return True
        stamp_ns = stamps()
        publisher.put(inp.valid(stamp_ns))  # the table pairs key and schema
        for key, msg in inp.with_valid(stamp_ns) if inp.with_valid is not None else []:
            lossless_put(session, key, encode(msg), encoding_for(type(msg)))
        return wait_until(lambda: inp.processed(health.counters()) > before, 0.5)

    assert wait_until(went_through, WAIT_S), f"{inp.key}: a valid {inp.schema.__name__} was not processed"


@pytest.mark.parametrize(("name", "inp"), INPUTS, ids=[f"{name}:{inp.id}" for name, inp in INPUTS])
def test_malformed_input_is_dropped_and_counted_and_the_service_goes_on(
    services: Services, name: str, inp: Input
) -> None:
    running = services.get(name)
    svc, session, stamps = running.service, running.session, running.stamps
    health = svc.ctx.health
    case = CASES[name]
    with lossless_publisher(session, inp.key, inp.schema) as publisher:
        assert publisher.wait_for_subscribers(WAIT_S), inp.key
        _send_valid(publisher, session, inp, svc, stamps)  # routes up, the service takes this input
        before = health.counters()
        encoding = encoding_for(inp.schema)

        def put(payload: bytes, encoding: zenoh.Encoding = encoding) -> None:
            lossless_put(session, inp.key, payload, encoding)

        put(_random_bytes(inp.schema))
        put(_truncated(inp.schema, encode(inp.valid(stamps()))))
        other = _other_schema(inp.schema, stamps())
        put(encode(other), encoding_for(type(other)))  # says what it is
        put(encode(other))  # says it is the key's schema
        for bad, _units in inp.bad_content:
            put(encode(bad(stamps()), validate=False))
        lie_rejected = _rejected(inp.schema, encode(other))
        malformed = 2 + int(lie_rejected) + sum(units for _, units in inp.bad_content)

        def delta(name: str) -> int:
            return health.counters()[name] - before[name]

        assert wait_until(lambda: delta(case.wrong_schema_counter) >= 1, WAIT_S), "wrong schema not counted"
        assert wait_until(lambda: delta("dropped_malformed") >= malformed, WAIT_S), (
            f"{inp.key}: {delta('dropped_malformed')} malformed counted, expected {malformed}"
        )
        _send_valid(publisher, session, inp, svc, stamps)  # and the next valid input still goes through
        if lie_rejected:
            assert delta("dropped_malformed") == malformed
        else:  # the lie decoded: the service's own checks may count it, or more (a batch of bad frames)
            assert delta("dropped_malformed") >= malformed
        assert delta(case.wrong_schema_counter) == 1
        assert svc.running and svc.error is None


@pytest.mark.parametrize("name", list(CASES))
def test_the_table_names_every_subscription(services: Services, name: str) -> None:
    running = services.get(name)
    assert running.subscribed, f"{name}: no subscription recorded"
    assert sorted(running.subscribed) == sorted(inp.subscribed for inp in CASES[name].inputs)


# --- the services without a Zenoh input ------------------------------------------------------------
def _replay_settings(router: str, tmp: Path) -> ReplaySettings:
    path = tmp / "one.mcap"
    with path.open("wb") as stream:
        writer = McapWriter(stream, library="test")
        key = keys.imu_orientation(VEHICLE, "tractor")
        writer.write_encoded(
            key, ImuOrientation.DESCRIPTOR.full_name, encode(_imu("tractor", now_ns())), now_ns()
        )
        writer.finish()
    return ReplaySettings(vehicle=str(SIM_VEHICLE), router=router, path=str(path), loop=True)


def _camera_agent_settings(router: str, tmp: Path) -> CameraAgentSettings:
    vehicle = load_vehicle(SIM_VEHICLE)
    camera = vehicle.cameras[0]
    folder = tmp / camera.id
    folder.mkdir()
    (folder / "a.jpg").write_bytes(_jpeg(camera.width, camera.height))
    return CameraAgentSettings.model_validate(
        {
            "vehicle": str(SIM_VEHICLE),
            "router": router,
            "camera": camera.id,
            "source": {"kind": "folder", "path": str(folder), "loop": True},
        }
    )


WITHOUT_INPUTS: dict[str, tuple[type[Service[Any]], Callable[[str, Path], ServiceSettings]]] = {
    "sim": (
        SimService,
        lambda router, _: SimSettings(vehicle=str(SIM_VEHICLE), router=router, size=(48, 40)),
    ),
    "replay": (ReplayService, _replay_settings),
    "camera-agent": (CameraAgentService, _camera_agent_settings),
}


@pytest.mark.parametrize("name", list(WITHOUT_INPUTS))
def test_services_without_a_zenoh_input_subscribe_to_nothing(name: str, router: str, tmp_path: Path) -> None:
    service_cls, settings = WITHOUT_INPUTS[name]
    with (
        recording_subscriptions() as subscribed,
        running_service(service_cls, settings(router, tmp_path)) as svc,
    ):
        assert svc.running
    assert subscribed == [], f"{name} subscribes to {subscribed}: add its inputs to CASES"
