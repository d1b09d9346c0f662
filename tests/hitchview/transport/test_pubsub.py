"""Typed pub/sub over real loopback sockets: router + two clients."""

from __future__ import annotations

import threading
from collections.abc import Callable

import pytest
import zenoh

from hitchview.msgs import codec
from hitchview.msgs.codec import CompressedImage, ImuOrientation, ServiceHealth
from hitchview.transport import (
    Publisher,
    QueueSubscriber,
    Received,
    Subscriber,
    client_config,
    encoding_for,
    keys,
    open_session,
    router_config,
    run_router,
    schema_from_encoding,
)
from hitchview.transport.testing import DEFAULT_WAIT_S as WAIT_S
from hitchview.transport.testing import free_port, lossless_publisher, wait_until

VEHICLE = "test"
Connect = Callable[[], zenoh.Session]


def _imu(stamp_ns: int = 1_000, roll_deg: float = 1.0) -> ImuOrientation:
    return ImuOrientation(
        stamp_ns=stamp_ns, frame_id="tractor", source_address=0x80, roll_deg=roll_deg, valid_mask=1
    )


def test_typed_message_crosses_the_router(connect: Connect) -> None:
    sender, receiver = connect(), connect()
    key = keys.imu_orientation(VEHICLE, "tractor")
    with (
        QueueSubscriber(receiver, key, ImuOrientation) as sub,
        Publisher(sender, key, ImuOrientation) as pub,
    ):
        assert pub.wait_for_subscribers(WAIT_S)
        sent = [_imu(stamp_ns=1_000 + i, roll_deg=0.5 * i) for i in range(3)]
        for msg in sent:
            pub.put(msg)
        got = [sub.get(timeout_s=WAIT_S) for _ in sent]
        assert all(isinstance(r, Received) for r in got)
        assert [r.msg for r in got if r] == sent
        assert all(r.key == key for r in got if r)
        assert sub.latest() == sent[-1]
        assert sub.received == len(sent)
        assert sub.dropped_malformed == 0
        assert pub.published == len(sent)
        assert sub.get(timeout_s=0.01) is None


def test_encoding_names_the_schema(connect: Connect) -> None:
    sender, receiver = connect(), connect()
    key = keys.health(VEHICLE, "svc")
    encodings: list[str] = []
    raw = receiver.declare_subscriber(key, lambda sample: encodings.append(str(sample.encoding)))
    try:
        with Publisher(sender, key, ServiceHealth) as pub:
            assert pub.wait_for_subscribers(WAIT_S)
            pub.put(ServiceHealth(stamp_ns=1, frame_id="svc", status=ServiceHealth.STATUS_OK))
            assert wait_until(lambda: bool(encodings))
    finally:
        raw.undeclare()
    assert encodings == ["application/protobuf;hitchview.v1.ServiceHealth"]
    assert schema_from_encoding(encodings[0]) == "hitchview.v1.ServiceHealth"
    assert schema_from_encoding("zenoh/bytes") is None
    assert str(encoding_for(ImuOrientation)) == "application/protobuf;hitchview.v1.ImuOrientation"


def test_wildcard_subscriber_with_callback(connect: Connect) -> None:
    sender, receiver = connect(), connect()
    got: list[Received[CompressedImage]] = []
    lock = threading.Lock()

    def on_image(received: Received[CompressedImage]) -> None:
        with lock:
            got.append(received)

    with Subscriber(receiver, keys.camera_image(VEHICLE, "*"), CompressedImage, on_image) as sub:
        for cam in ("cam1", "cam2"):
            with Publisher(sender, keys.camera_image(VEHICLE, cam), CompressedImage) as pub:
                assert pub.wait_for_subscribers(WAIT_S)
                pub.put(
                    CompressedImage(
                        timestamp=codec.timestamp_from_ns(5),
                        frame_id=f"{cam}_optical",
                        data=b"x",
                        format="jpeg",
                    )
                )
        assert wait_until(lambda: sub.received == 2)
    with lock:
        assert sorted(r.key for r in got) == [keys.camera_image(VEHICLE, c) for c in ("cam1", "cam2")]
        assert {r.msg.frame_id for r in got} == {"cam1_optical", "cam2_optical"}


def test_malformed_payload_is_counted_not_raised(connect: Connect) -> None:
    sender, receiver = connect(), connect()
    key = keys.imu_orientation(VEHICLE, "trailer")
    with (
        QueueSubscriber(receiver, key, ImuOrientation) as sub,
        Publisher(sender, key, ImuOrientation) as pub,
    ):
        assert pub.wait_for_subscribers(WAIT_S)
        sender.put(key, b"\xff\xfe not protobuf")  # third party, no encoding
        sender.put(key, b"")  # parses, but no stamp / frame_id
        assert wait_until(lambda: sub.dropped_malformed == 2)
        # A sample declaring another schema is dropped before decoding.
        sender.put(key, codec.encode(_imu()), encoding=encoding_for(ServiceHealth))
        assert wait_until(lambda: sub.dropped_wrong_schema == 1)
        # The subscriber still works afterwards.
        good = ImuOrientation(stamp_ns=7, frame_id="trailer", valid_mask=0)
        pub.put(good)
        received = sub.get(timeout_s=WAIT_S)
        assert received is not None and received.msg == good
        assert sub.counters() == {
            "received": 1,
            "dropped_malformed": 2,
            "dropped_wrong_schema": 1,
            "ignored_delete": 0,
            "callback_errors": 0,
            "dropped_overflow": 0,
        }


def test_callback_errors_are_counted_not_raised(connect: Connect) -> None:
    sender, receiver = connect(), connect()
    key = keys.health(VEHICLE, "svc")

    def broken(_: Received[ServiceHealth]) -> None:
        raise RuntimeError("bug in a service callback")

    with (
        Subscriber(receiver, key, ServiceHealth, broken) as sub,
        Publisher(sender, key, ServiceHealth) as pub,
    ):
        assert pub.wait_for_subscribers(WAIT_S)
        pub.put(ServiceHealth(stamp_ns=1, frame_id="svc"))
        pub.put(ServiceHealth(stamp_ns=2, frame_id="svc"))
        assert wait_until(lambda: sub.callback_errors == 2)
        assert sub.latest() == ServiceHealth(stamp_ns=2, frame_id="svc")


def test_queue_overflow_drops_oldest(connect: Connect) -> None:
    sender, receiver = connect(), connect()
    key = keys.imu_orientation(VEHICLE, "tractor")
    depth = 2
    with (
        QueueSubscriber(receiver, key, ImuOrientation, depth=depth) as sub,
        lossless_publisher(sender, key, ImuOrientation) as pub,
    ):
        assert pub.wait_for_subscribers(WAIT_S)
        for i in range(1, 5):
            pub.put(_imu(stamp_ns=i))
        # `received` counts a sample before its delivery counts the overflow and queues it; once
        # dropped_overflow is 2 the 4th is queued (drain waits for the queue lock it holds meanwhile).
        assert wait_until(lambda: sub.received == 4 and sub.dropped_overflow == 2)
        assert [r.msg.stamp_ns for r in sub.drain()] == [3, 4]


def test_publisher_enforces_the_layout(connect: Connect) -> None:
    session = connect()
    with pytest.raises(ValueError, match=r"carries hitchview\.v1\.ImuOrientation"):
        Publisher(session, keys.imu_orientation(VEHICLE, "tractor"), ServiceHealth)
    with pytest.raises(KeyError, match="not in the hitchview key layout"):
        Publisher(session, "somewhere/else", ServiceHealth)
    with pytest.raises(ValueError, match="wildcard"):
        Publisher(session, keys.camera_image(VEHICLE, "*"), CompressedImage)
    with pytest.raises(ValueError, match="carries"):
        Subscriber(session, keys.tf(VEHICLE), ServiceHealth)
    with Publisher(session, "somewhere/else", ServiceHealth, check_key=False) as pub:
        with pytest.raises(TypeError, match=r"takes hitchview\.v1\.ServiceHealth"):
            pub.put(_imu())  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="stamp_ns must be > 0"):
            pub.put(ServiceHealth(frame_id="svc"))


def test_run_router_until_stopped() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    ready = threading.Event()
    errors: list[BaseException] = []

    def target() -> None:
        try:
            run_router(router_config(endpoint), stop=stop, on_ready=lambda _: ready.set())
        except BaseException as exc:  # reported by the main thread
            errors.append(exc)
            ready.set()

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    try:
        assert ready.wait(WAIT_S) and not errors
        with open_session(client_config(endpoint)) as session:
            assert session.info.routers_zid()  # connected to our router
    finally:
        stop.set()
        thread.join(WAIT_S)
    assert not thread.is_alive()
    assert not errors


def test_client_without_router_fails_fast() -> None:
    with pytest.raises(zenoh.ZError):
        open_session(client_config(f"tcp/127.0.0.1:{free_port()}"))


def test_close_is_idempotent_and_safe_after_session_close(connect: Connect) -> None:
    session = connect()
    key = keys.health(VEHICLE, "svc")
    pub = Publisher(session, key, ServiceHealth)
    sub = QueueSubscriber(session, key, ServiceHealth)
    pub.close()
    pub.close()
    sub.close()
    sub.close()
    late_pub, late_sub = Publisher(session, key, ServiceHealth), Subscriber(session, key, ServiceHealth)
    session.close()
    late_pub.close()
    late_sub.close()
    with pytest.raises(ValueError, match="depth must be >= 1"):
        QueueSubscriber(connect(), key, ServiceHealth, depth=0)
