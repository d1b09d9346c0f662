"""The replay in-process over a router on 127.0.0.1, on a tiny `hitchview sim render` file: the recorded
bytes go out on their topics with their schema's encoding, spaced as recorded at rate 1 and at once
at rate 0; the key filter is honoured; a truncated file publishes its complete messages and ends in
one clear error; a file that is not MCAP is refused before anything is published."""

from __future__ import annotations

import itertools
import statistics
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from hitchview.cli import main
from hitchview.errors import HitchviewError
from hitchview.nodes.replay.service import McapFileError, ReplayService, ReplaySettings, read_messages
from hitchview.recording.recover import MCAP_MAGIC
from hitchview.service import load_settings, running_service
from hitchview.testing import SIM_VEHICLE, fuzzed_inputs
from hitchview.transport import keys

VEHICLE = "sim-tractor-trailer"  # the name in SIM_VEHICLE
EXAMPLE = Path(__file__).resolve().parents[4] / "services" / "replay" / "settings.example.yaml"
DURATION_S = 1.0
FPS = 5.0
WAIT_S = 15.0
NS_PER_S = 1_000_000_000
# Spacing tolerance on a loaded 2-core machine, s.
TIMING_TOLERANCE_S = 0.1
# Receive times carry this process's and the replay's stalls (100 ms and more on a loaded 2-core host),
# so rate 1 is judged on a share of the recorded span, more than rate 2's half, and on the median
# spacing, which one stall (one late message: one spacing long, the next short) leaves as recorded.
MIN_SPAN_SHARE = 0.75
# How much longer than recorded the received span may be: one such stall, generously.
STALL_SLACK_S = 0.5


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "sim.mcap"
    rc = main(["sim", "render", "parking", "--manoeuvre", "straight", "--duration", str(DURATION_S),
               "--fps", str(FPS), "--size", "48x40", "--out", str(out)])  # fmt: skip
    assert rc == 0
    return out


class _Sink:
    """Every sample under the vehicle except health: (key, bytes, encoding, receive time)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.samples: list[tuple[str, bytes, str, float]] = []
        self._sub = session.declare_subscriber(keys.all_keys(VEHICLE), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if "/health/" not in key:
            with self.lock:
                self.samples.append((key, sample.payload.to_bytes(), str(sample.encoding), time.monotonic()))

    def count(self) -> int:
        with self.lock:
            return len(self.samples)


def _recorded(path: Path, topic_part: str = "") -> list[tuple[str, bytes, str, int]]:
    with path.open("rb") as stream:
        return [
            (channel.topic, message.data, schema.name if schema else "", message.log_time)
            for schema, channel, message in make_reader(stream).iter_messages()
            if topic_part in channel.topic
        ]


def _replay(router: str, recording: Path, sink: _Sink, expected: int, **options: object) -> None:
    settings = ReplaySettings(vehicle=str(SIM_VEHICLE), router=router, path=str(recording), **options)
    with running_service(ReplayService, settings) as svc:
        assert svc.join(WAIT_S)
    assert zenoh_wait(lambda: sink.count() >= expected)


def zenoh_wait(predicate: Callable[[], bool]) -> bool:
    deadline = time.monotonic() + WAIT_S
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.02)
    return predicate()


def test_replays_the_recorded_bytes_with_the_original_spacing(
    router_endpoint: str, connect: Callable[[], zenoh.Session], recording: Path
) -> None:
    truth = _recorded(recording, "/truth/tf")
    assert len(truth) == int(DURATION_S * FPS) + 1
    sink = _Sink(connect())
    _replay(router_endpoint, recording, sink, len(truth), keys=[keys.truth_tf(VEHICLE)], rate=1.0)
    got = sink.samples
    assert {key for key, *_ in got} == {keys.truth_tf(VEHICLE)}  # the filter
    assert [data for _, data, _, _ in got] == [data for _, data, _, _ in truth]  # the bytes as recorded
    assert got[0][2] == "application/protobuf;foxglove.FrameTransforms"
    recorded_span_s = (truth[-1][3] - truth[0][3]) / NS_PER_S
    spacing_s = [b[3] - a[3] for a, b in itertools.pairwise(got)]
    assert MIN_SPAN_SHARE * recorded_span_s < got[-1][3] - got[0][3] < recorded_span_s + STALL_SLACK_S
    assert statistics.median(spacing_s) == pytest.approx(1.0 / FPS, abs=TIMING_TOLERANCE_S)  # not a burst

    fast = _Sink(connect())
    _replay(router_endpoint, recording, fast, len(truth), keys=[keys.truth_tf(VEHICLE)], rate=0.0)
    assert fast.samples[-1][3] - fast.samples[0][3] < recorded_span_s / 2


def test_replays_everything_by_default_at_twice_the_speed(
    router_endpoint: str, connect: Callable[[], zenoh.Session], recording: Path
) -> None:
    everything = _recorded(recording)
    sink = _Sink(connect())
    _replay(router_endpoint, recording, sink, len(everything), rate=2.0)
    # Half the recorded timeline between the first and the last message: never sooner, and well
    # short of real time even on a loaded host (the service's start-up is not part of it).
    recorded_span_s = (everything[-1][3] - everything[0][3]) / NS_PER_S
    received_s = [t for *_, t in sink.samples]
    assert recorded_span_s / 2 - TIMING_TOLERANCE_S < received_s[-1] - received_s[0] < 0.75 * recorded_span_s
    assert sorted(data for _, data, _, _ in sink.samples) == sorted(data for _, data, _, _ in everything)
    topics = {key for key, *_ in sink.samples}
    assert keys.can_frames(VEHICLE, "can0") in topics and keys.camera_image(VEHICLE, "cam1") in topics


def test_a_truncated_file_is_one_clear_error(
    router_endpoint: str, connect: Callable[[], zenoh.Session], recording: Path, tmp_path: Path
) -> None:
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    sink = _Sink(connect())
    settings = ReplaySettings(vehicle=str(SIM_VEHICLE), router=router_endpoint, path=str(cut), rate=0.0)
    svc = running_service(ReplayService, settings).start()
    assert svc.join(WAIT_S)
    with pytest.raises(McapFileError, match=r"cut\.mcap: truncated") as raised:
        svc.stop()
    assert "\n" not in str(raised.value)
    assert zenoh_wait(lambda: sink.count() > 0)  # the complete messages went out first

    not_mcap = tmp_path / "not.mcap"
    not_mcap.write_bytes(b"hello, world")
    bad = ReplaySettings(vehicle=str(SIM_VEHICLE), router=router_endpoint, path=str(not_mcap))
    with pytest.raises(HitchviewError, match="not an MCAP file"):
        running_service(ReplayService, bad).start()
    missing = ReplaySettings(vehicle=str(SIM_VEHICLE), router=router_endpoint, path=str(tmp_path / "no.mcap"))
    with pytest.raises(HitchviewError, match="cannot read"):
        running_service(ReplayService, missing).start()


def test_settings() -> None:
    example = load_settings(ReplaySettings, EXAMPLE, {})
    assert (example.rate, example.loop, example.keys) == (1.0, False, ["hitchview/**"])
    with pytest.raises(HitchviewError, match="rate"):
        load_settings(ReplaySettings, EXAMPLE, {"HITCHVIEW_RATE": "-1"})


FUZZ_CASES = 45
FUZZ_SEED = 15


def test_a_damaged_recording_is_an_mcap_file_error_naming_it(recording: Path, tmp_path: Path) -> None:
    """read_messages (the replay's reader) on random bytes, cuts and flips of a recording, and random
    bytes after the MCAP magic: its messages, then McapFileError naming the file; nothing else."""
    valid = recording.read_bytes()
    for i, (kind, data) in enumerate(fuzzed_inputs(valid, FUZZ_CASES, FUZZ_SEED)):
        for label, content in ((kind, data), ("magic, then " + kind, MCAP_MAGIC + data)):
            path = tmp_path / f"damaged{i}.mcap"
            path.write_bytes(content)
            try:
                for _ in read_messages(path):
                    pass
            except McapFileError as exc:
                assert str(exc).startswith(f"{path}: ") and "\n" not in str(exc), (label, str(exc))
            else:  # a flip in a payload leaves a readable file
                assert kind == "byte flips" and content is data, label
