"""The can-gateway over real Zenoh sockets on 127.0.0.1: local bus, remote bus, garbage, the CLI."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest
import zenoh

from hitchview.adapters.can import batch_from_messages
from hitchview.can.inputs import bus_messages, open_bus
from hitchview.can.j1939 import (
    ANGLE_DEG_PER_BIT,
    PGN_ARI,
    PGN_VDS,
    ImuMount,
    encode_identifier,
    stamp_ns_from_timestamp,
)
from hitchview.core.samples import ImuSample
from hitchview.core.vocabulary import NS_PER_S
from hitchview.errors import ConfigError, HitchviewError
from hitchview.geometry.rotations import wrap_deg
from hitchview.msgs import CanFrameBatch, ImuOrientation, ServiceHealth
from hitchview.nodes.can_gateway.gateway import SERVICE_NAME, CanGateway, ZenohBus
from hitchview.service import CLOSE_LINGER_S
from hitchview.sim.imu import frames_for_sample
from hitchview.testing import SIM_VEHICLE, run_command, write_candump
from hitchview.transport import Publisher, QueueSubscriber, client_config, encoding_for, keys, open_session
from hitchview.transport.pubsub import ROUTE_SETTLE_S
from hitchview.transport.testing import free_port, local_router, lossless_publisher, wait_until

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
BUS = "can0"
TRACTOR_SA, TRAILER_SA = 0x80, 0x81
MOUNTS = {TRACTOR_SA: ImuMount("tractor"), TRAILER_SA: ImuMount("trailer")}
T0_NS = 1_700_000_000_000_000_000
CYCLE_NS = 50_000_000  # the CPAC's 20 Hz
VDS2_DELAY_NS = 2_000_000
N_CYCLES = 10
WAIT_S = 5.0  # bound on every wait for delivery
SETTLE_S = 0.3  # quiet time after which "nothing more arrives" is believed
# A CLI run's wall time is its parts: waiting for subscribers (each of its publishers, two IMU keys
# and the frames key, settles ROUTE_SETTLE_S once matched), --max-seconds of input and the close
# linger; the slack covers connecting, declaring and closing, which a loaded 2-core CI host stretches.
GATEWAY_PUBLISHERS = 3
START_STOP_SLACK_S = 1.5
RAW_RATE_S = 0.02  # probe period while waiting for a route
ANGLE_PATTERN_CYCLES = 20


def _samples(n_cycles: int = N_CYCLES, t0_ns: int = T0_NS) -> list[ImuSample]:
    out = []
    for i in range(n_cycles):
        k = i % ANGLE_PATTERN_CYCLES  # keeps roll / pitch within the J1939 range on long runs
        for body, sa, sign in (("tractor", TRACTOR_SA, 1.0), ("trailer", TRAILER_SA, -1.0)):
            roll_deg, pitch_deg, yaw_deg = sign * 0.7 * k, 2.0 - 0.3 * k, wrap_deg(sign * (17.0 * i - 80.0))
            out.append(ImuSample(t0_ns + i * CYCLE_NS, body, sa, roll_deg, pitch_deg, yaw_deg))
    return out


def _frames(samples: list[ImuSample]) -> list[can.Message]:
    out: list[can.Message] = []
    for sample in samples:
        out.extend(frames_for_sample(sample, vds2_delay_ns=VDS2_DELAY_NS))
        # A group the gateway ignores, but still forwards as a raw frame.
        out.append(
            can.Message(
                timestamp=(sample.stamp_ns + 1_000) / NS_PER_S,
                arbitration_id=0x0CF00400 | sample.source_address,
                data=bytes(8),
            )
        )
    return out


def _angle_diff_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


def _assert_samples_equal(got: list[ImuOrientation], want: list[ImuSample]) -> None:
    key = lambda m: (m.stamp_ns, m.frame_id)  # noqa: E731 - arrival order may differ between two keys
    got_sorted = sorted(got, key=key)
    want_sorted = sorted(want, key=key)
    assert [(m.stamp_ns, m.frame_id, m.source_address) for m in got_sorted] == [
        (s.stamp_ns, s.frame_id, s.source_address) for s in want_sorted
    ]
    for m, s in zip(got_sorted, want_sorted, strict=True):
        assert abs(m.roll_deg - s.roll_deg) <= ANGLE_DEG_PER_BIT
        assert abs(m.pitch_deg - s.pitch_deg) <= ANGLE_DEG_PER_BIT
        assert abs(_angle_diff_deg(m.yaw_deg, s.yaw_deg)) <= ANGLE_DEG_PER_BIT
        assert m.valid_mask & ImuOrientation.VALID_ROLL and m.valid_mask & ImuOrientation.VALID_YAW


@dataclass
class _Stack:
    """A router, an observer session and a gateway session, all on 127.0.0.1, closed after the test."""

    endpoint: str
    observer: zenoh.Session
    gateway_session: zenoh.Session
    imu: QueueSubscriber[ImuOrientation] = field(init=False)
    frames: QueueSubscriber[CanFrameBatch] = field(init=False)
    health: QueueSubscriber[ServiceHealth] = field(init=False)

    def __post_init__(self) -> None:
        self.imu = QueueSubscriber(
            self.observer, keys.imu_orientation(VEHICLE, "*"), ImuOrientation, depth=1000
        )
        self.frames = QueueSubscriber(self.observer, keys.can_frames(VEHICLE, BUS), CanFrameBatch, depth=1000)
        self.health = QueueSubscriber(
            self.observer, keys.health(VEHICLE, SERVICE_NAME), ServiceHealth, depth=100
        )


@pytest.fixture
def stack() -> Iterator[_Stack]:
    with (
        local_router() as endpoint,
        open_session(client_config(endpoint)) as observer,
        open_session(client_config(endpoint)) as gateway_session,
    ):
        yield _Stack(endpoint, observer, gateway_session)


class _Running:
    """gateway.run on a thread; `stop()` ends it and re-raises what it raised."""

    def __init__(self, target: Callable[[], dict[str, int]], stop: threading.Event) -> None:
        self._stop = stop
        self.result: dict[str, int] | None = None
        self.error: BaseException | None = None

        def body() -> None:
            try:
                self.result = target()
            except BaseException as exc:
                self.error = exc

        self._thread = threading.Thread(target=body, daemon=True)
        self._thread.start()

    def stop(self) -> dict[str, int]:
        self._stop.set()
        self._thread.join(timeout=WAIT_S)
        assert not self._thread.is_alive(), "gateway did not stop"
        if self.error is not None:
            raise self.error
        assert self.result is not None
        return self.result


def _drain_until(sub: QueueSubscriber, n: int) -> list:
    out: list = []
    deadline = time.monotonic() + WAIT_S
    while len(out) < n and time.monotonic() < deadline:
        received = sub.get(timeout_s=0.05)
        if received is not None:
            out.append(received.msg)
    return out


def _batches_until(sub: QueueSubscriber[CanFrameBatch], n_frames: int) -> list[CanFrameBatch]:
    """Batches received until they hold `n_frames` frames, or WAIT_S passes."""
    out: list[CanFrameBatch] = []
    deadline = time.monotonic() + WAIT_S
    while sum(len(b.frames) for b in out) < n_frames and time.monotonic() < deadline:
        received = sub.get(timeout_s=0.05)
        if received is not None:
            out.append(received.msg)
    return out


def _cli_bound_s(max_seconds: float) -> float:
    """The longest a CLI run with subscribers up and `--max-seconds` may take (see the constants)."""
    return GATEWAY_PUBLISHERS * ROUTE_SETTLE_S + max_seconds + CLOSE_LINGER_S + START_STOP_SLACK_S


def _stopping_health(sub: QueueSubscriber[ServiceHealth]) -> ServiceHealth:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        received = sub.get(timeout_s=0.05)
        if received is not None and received.msg.status == ServiceHealth.STATUS_STOPPING:
            return received.msg
    raise AssertionError("no STOPPING health")


# ---- (a) a local python-can bus ------------------------------------------------------------------------
def test_virtual_bus_to_zenoh(stack: _Stack) -> None:
    samples = _samples()
    sent = _frames(samples)
    channel = f"hitchview-gateway-{uuid.uuid4().hex[:8]}"
    # Every sample and frame is compared: block rather than drop (a live bus's default) under congestion.
    gateway = CanGateway(stack.gateway_session, VEHICLE, MOUNTS, bus=BUS, block_when_congested=True)
    assert gateway.wait_for_subscribers(WAIT_S)
    stop = threading.Event()
    with (
        open_bus("virtual", channel) as rx,
        can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as tx,
    ):
        running = _Running(lambda: gateway.run(bus_messages(rx, stop=stop), stop=stop), stop)
        for message in sent:
            tx.send(message)
        got = [m for m in _drain_until(stack.imu, len(samples))]
        assert wait_until(lambda: gateway.counters()["frames_published"] == len(sent), WAIT_S)
        counters = running.stop()

    _assert_samples_equal(got, samples)
    batches = [r.msg for r in stack.frames.drain()]
    while len(batches) < counters["batches_published"] and (r := stack.frames.get(timeout_s=WAIT_S)):
        batches.append(r.msg)
    frames = [f for b in batches for f in b.frames]
    assert [(f.stamp_ns, f.arbitration_id, f.is_extended_id, f.data) for f in frames] == [
        (stamp_ns_from_timestamp(m.timestamp), m.arbitration_id, True, bytes(m.data)) for m in sent
    ]
    # A batch's stamp is its oldest frame's: not always its first, when a loaded host closes a batch on
    # its wall-clock age between the tractor's frames and the trailer's VDS (stamped before them).
    assert all(b.frame_id == BUS and b.stamp_ns == min(f.stamp_ns for f in b.frames) for b in batches)
    # Batches follow the frames' own time: one 10 ms window holds the VDS, VDS2 and the other frame.
    assert all(b.frames[-1].stamp_ns - b.stamp_ns < 10_000_000 for b in batches)
    assert counters["samples_published"] == len(samples)
    assert counters["decoded"] == 2 * len(samples) and counters["ignored"] == len(samples)
    health = _stopping_health(stack.health)
    assert health.frame_id == SERVICE_NAME
    for name in ("decoded", "ignored", "rejected", "published"):
        assert health.counters[name] == counters[name], name


def test_rates_from_ari_fill_the_orientation(stack: _Stack) -> None:
    sample = ImuSample(T0_NS, "tractor", TRACTOR_SA, 1.0, 2.0, 3.0)
    # ARI before the pair: pitch rate raw 250 deg/s offset -> 0, roll rate +10, yaw rate +5 (J670 z down).
    raw = [round((v + 250.0) * 128) for v in (0.0, 10.0, 5.0)]
    ari = can.Message(
        timestamp=(T0_NS - 5 * VDS2_DELAY_NS) / NS_PER_S,
        arbitration_id=encode_identifier(PGN_ARI, TRACTOR_SA, priority=3),
        data=b"".join(r.to_bytes(2, "little") for r in raw) + b"\xff\xff",
    )
    gateway = CanGateway(
        stack.gateway_session, VEHICLE, MOUNTS, bus=BUS, publish_frames=False, block_when_congested=True
    )
    assert gateway.wait_for_subscribers(WAIT_S)
    gateway.run([ari, *frames_for_sample(sample, vds2_delay_ns=VDS2_DELAY_NS)])
    (got,) = _drain_until(stack.imu, 1)
    assert (got.rate_x_deg_s, got.rate_y_deg_s, got.rate_z_deg_s) == (10.0, 0.0, -5.0)
    assert got.valid_mask == 0b111111


# ---- (b) a remote bus: CanFrameBatch in over Zenoh ------------------------------------------------------
def _probe_batch(i: int) -> CanFrameBatch:
    """A batch with one frame the gateway ignores (a non-IMU group), for waiting on routes."""
    message = can.Message(timestamp=(T0_NS - NS_PER_S) / NS_PER_S + i * 1e-3, arbitration_id=0x0CF00400)
    return batch_from_messages([message], BUS)


def _is_probe(batch: CanFrameBatch) -> bool:
    """Probes are stamped from a second before T0 on; the test's own frames from VDS2_DELAY_NS before."""
    return batch.stamp_ns < T0_NS - CYCLE_NS


def _until_routed(publisher: Publisher[CanFrameBatch], done: Callable[[], bool]) -> int:
    """Publish probes until `done()`; returns how many were sent."""
    sent = 0
    deadline = time.monotonic() + WAIT_S
    while not done():
        assert time.monotonic() < deadline, "route never came up"
        publisher.put(_probe_batch(sent))
        sent += 1
        time.sleep(RAW_RATE_S)
    return sent


@pytest.fixture
def remote(stack: _Stack) -> Iterator[tuple[ZenohBus, CanGateway, Publisher[CanFrameBatch], _Running]]:
    """A gateway on a ZenohBus, a publisher of that bus in another session, routes up."""
    with (
        open_session(client_config(stack.endpoint)) as publisher_session,
        ZenohBus(stack.gateway_session, VEHICLE, BUS) as bus,
        lossless_publisher(publisher_session, keys.can_frames(VEHICLE, BUS), CanFrameBatch) as publisher,
    ):
        # publish_frames left on; the tests compare every orientation: block rather than drop.
        gateway = CanGateway(stack.gateway_session, VEHICLE, MOUNTS, bus=BUS, block_when_congested=True)
        assert gateway.wait_for_subscribers(WAIT_S)
        stop = threading.Event()
        running = _Running(lambda: gateway.run(bus, stop=stop), stop)
        sent = _until_routed(
            publisher, lambda: bus.counters()["batches_received"] > 0 and stack.frames.received > 0
        )
        # Probes put while the route came up may still be on their way (tests count from here on). A
        # last one: once the gateway's subscription has it, it has every earlier one that will come,
        # and the gateway has handled them all when it has handled a frame per batch received.
        last = _probe_batch(sent)
        publisher.put(last)
        sub = bus.subscription
        assert wait_until(
            lambda: sub.latest() == last and gateway.counters()["frames_received"] == sub.received, WAIT_S
        )
        yield bus, gateway, publisher, running
        running.stop()


def test_remote_bus_to_orientations_without_echo(stack: _Stack, remote) -> None:
    _bus, _gateway, publisher, running = remote
    samples = _samples()
    sent = _frames(samples)
    batches = [batch_from_messages(sent[i : i + 3], BUS) for i in range(0, len(sent), 3)]
    seen: list[CanFrameBatch] = []

    def own_batches_seen() -> int:
        """Batches on the frames key so far, probes aside."""
        seen.extend(r.msg for r in stack.frames.drain())
        return sum(not _is_probe(b) for b in seen)

    for batch in batches:
        publisher.put(batch)
    got = _drain_until(stack.imu, len(samples))
    _assert_samples_equal(got, samples)
    assert wait_until(lambda: own_batches_seen() >= len(batches), WAIT_S)
    time.sleep(SETTLE_S)  # an echo would follow the batches it repeats
    # Only the test's own batches are on the frames key: the gateway did not publish them again.
    assert own_batches_seen() == len(batches)
    counters = running.stop()
    assert counters["batches_published"] == 0 and counters["frames_published"] == 0
    assert counters["samples_published"] == len(samples)
    assert counters["batches_malformed"] == 0


# ---- (c) garbage on the frames key ----------------------------------------------------------------------
def test_garbage_on_the_frames_key_is_counted(stack: _Stack, remote) -> None:
    bus, _gateway, publisher, running = remote
    key = keys.can_frames(VEHICLE, BUS)
    with open_session(client_config(stack.endpoint)) as raw:
        raw.put(key, b"\xff\x00 this is not a CanFrameBatch \x00\xff")  # no encoding declared
        raw.put(key, b"\x0a\x03abc", encoding=encoding_for(CanFrameBatch))  # parses, but no stamp
        raw.put(key, b"{}", encoding="application/json")  # another schema entirely
        bad_frames = CanFrameBatch(stamp_ns=T0_NS, frame_id=BUS)
        bad_frames.frames.add(stamp_ns=T0_NS, arbitration_id=1, is_extended_id=True, data=bytes(9))
        bad_frames.frames.add(
            stamp_ns=T0_NS, arbitration_id=1, is_extended_id=True, is_remote_frame=True, data=b"x"
        )
        publisher.put(bad_frames)
        assert wait_until(
            lambda: bus.counters()["batches_malformed"] >= 2 and bus.counters()["frames_malformed"] == 2,
            WAIT_S,
        )
    # Still decoding afterwards.
    samples = _samples(n_cycles=2)
    publisher.put(batch_from_messages(_frames(samples), BUS))
    _assert_samples_equal(_drain_until(stack.imu, len(samples)), samples)
    counters = running.stop()
    assert counters["batches_malformed"] >= 2 and counters["frames_malformed"] == 2


def test_invalid_and_short_frames_count_as_malformed_unknown_groups_do_not(stack: _Stack, remote) -> None:
    bus, gateway, publisher, _running = remote
    before = gateway.counters()
    ignored_before = before["ignored"]
    batch = CanFrameBatch(stamp_ns=T0_NS, frame_id=BUS)
    # DLC 9: more than a classic CAN frame carries.
    batch.frames.add(stamp_ns=T0_NS, arbitration_id=1, is_extended_id=True, data=bytes(9))
    vds = encode_identifier(PGN_VDS, TRACTOR_SA)
    batch.frames.add(stamp_ns=T0_NS, arbitration_id=vds, is_extended_id=True, data=bytes(3))  # VDS needs 6+
    unknown = encode_identifier(0xFEEE, TRACTOR_SA)  # a PGN the gateway does not decode: normal traffic
    batch.frames.add(stamp_ns=T0_NS, arbitration_id=unknown, is_extended_id=True, data=bytes(8))
    publisher.put(batch)
    assert wait_until(lambda: gateway.counters()["ignored"] == ignored_before + 1, WAIT_S)
    counters = gateway.counters()
    assert counters["frames_malformed"] - before["frames_malformed"] == 1
    assert counters["rejected_short"] - before["rejected_short"] == 1
    assert counters["dropped_malformed"] - before["dropped_malformed"] == 2  # not the unknown group
    assert bus.counters()["frames_malformed"] == counters["frames_malformed"]


# ---- (d) the CLI ----------------------------------------------------------------------------------------
def test_cli_replays_a_log(stack: _Stack, tmp_path: Path) -> None:
    samples = _samples()
    log = tmp_path / "imu.log"
    write_candump(log, _frames(samples), BUS)
    argv = ["can", "gateway", "--vehicle", str(SIM_VEHICLE), "--log", str(log), "--connect", stack.endpoint]
    started = time.monotonic()
    assert run_command([*argv, "--max-seconds", "5", "--wait-subscribers", str(WAIT_S)]) == 0
    assert time.monotonic() - started < WAIT_S + 2.0
    _assert_samples_equal(_drain_until(stack.imu, len(samples)), samples)
    # The last batch goes out as the run ends: it may still be on its way.
    frames = len(_frames(samples))
    assert sum(len(b.frames) for b in _batches_until(stack.frames, frames)) == frames
    assert _stopping_health(stack.health).counters["samples_published"] == len(samples)


def test_cli_max_seconds_bounds_a_realtime_replay(stack: _Stack, tmp_path: Path) -> None:
    # 30 s of recording, replayed at its own pace: --max-seconds ends it early.
    samples = _samples(n_cycles=600)
    log = tmp_path / "long.log"
    write_candump(log, _frames(samples), BUS)
    argv = ["can", "gateway", "--vehicle", str(SIM_VEHICLE), "--log", str(log), "--realtime"]
    max_seconds = 0.8
    argv += ["--connect", stack.endpoint, "--max-seconds", str(max_seconds), "--wait-subscribers", "3"]
    started = time.monotonic()
    assert run_command(argv) == 0
    assert time.monotonic() - started < _cli_bound_s(max_seconds)
    received = [r.msg for r in stack.imu.drain()]
    assert 0 < len(received) < len(samples)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--interface", "virtual"], "--channel"),
        (["--log", "x.log", "--channel", "can0"], "--channel"),
        (["--zenoh-bus", BUS, "--realtime"], "--realtime"),
        (["--zenoh-bus", BUS, "--max-seconds", "0"], "--max-seconds"),
        (["--zenoh-bus", "bad/bus"], "bus"),
        (["--log", "missing.log"], r"missing\.log"),
    ],
)
def test_cli_argument_errors(extra: list[str], match: str, tmp_path: Path) -> None:
    extra = [str(tmp_path / a) if a.endswith(".log") else a for a in extra]
    with pytest.raises(ConfigError if "missing" not in match else HitchviewError, match=match):
        run_command(
            [
                "can",
                "gateway",
                "--vehicle",
                str(SIM_VEHICLE),
                *extra,
                "--connect",
                f"tcp/127.0.0.1:{free_port()}",
            ]
        )


def test_cli_without_router_is_one_line_error() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    with pytest.raises(HitchviewError, match="router") as info:
        run_command(
            ["can", "gateway", "--vehicle", str(SIM_VEHICLE), "--zenoh-bus", BUS, "--connect", endpoint]
        )
    assert "\n" not in str(info.value)


def test_cli_reads_a_python_can_interface(stack: _Stack) -> None:
    channel = f"hitchview-cli-{uuid.uuid4().hex[:8]}"
    done = threading.Event()

    def send() -> None:
        # The CLI opens its bus only after connecting: keep sending until it stops.
        with can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as tx:
            while not done.is_set():
                for message in _frames(_samples(n_cycles=1, t0_ns=time.time_ns())):
                    tx.send(message)
                done.wait(RAW_RATE_S)

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        argv = [
            "can",
            "gateway",
            "--vehicle",
            str(SIM_VEHICLE),
            "--interface",
            "virtual",
            "--channel",
            channel,
        ]
        max_seconds = 1.0
        argv += ["--bus", BUS, "--connect", stack.endpoint, "--max-seconds", str(max_seconds)]
        argv += ["--wait-subscribers", "3"]
        started = time.monotonic()
        assert run_command(argv) == 0
        assert time.monotonic() - started < _cli_bound_s(max_seconds)
    finally:
        done.set()
        sender.join(timeout=WAIT_S)
    assert len(stack.imu.drain()) > 0
    batches = stack.frames.drain()
    assert batches and all(r.msg.frame_id == BUS for r in batches)
    health = _stopping_health(stack.health)
    assert health.counters["samples_published"] > 0
