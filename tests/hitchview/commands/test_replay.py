"""`hitchview replay` over a router on 127.0.0.1: files played in order as one timeline with the key
filter, the totals on one JSON line; a file that is not MCAP is one line before anything is played."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from hitchview.cli import main
from hitchview.recording.recover import MCAP_MAGIC
from hitchview.testing import assert_one_line_error, fuzzed_inputs, run_cli
from hitchview.transport import keys

VEHICLE = "sim-tractor-trailer"
WAIT_S = 15.0
# Long enough for a publish that should not happen to have arrived.
QUIET_S = 0.5
CAMERA_KEYS = "hitchview/*/camera/**"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("replay-cli") / "sim.mcap"
    rc = main(["sim", "render", "parking", "--manoeuvre", "straight", "--duration", "0.6", "--fps", "5",
               "--size", "48x40", "--out", str(out)])  # fmt: skip
    assert rc == 0
    return out


class _Sink:
    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.keys: list[str] = []
        self._sub = session.declare_subscriber(keys.all_keys(VEHICLE), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if "/health/" not in key:
            with self.lock:
                self.keys.append(key)

    def count(self) -> int:
        with self.lock:
            return len(self.keys)


def _wait(predicate: Callable[[], bool]) -> bool:
    deadline = time.monotonic() + WAIT_S
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.02)
    return predicate()


def _camera_messages(path: Path) -> int:
    with path.open("rb") as stream:
        return sum(1 for _, channel, _ in make_reader(stream).iter_messages() if "/camera/" in channel.topic)


def test_files_play_in_order_through_the_key_filter_and_the_totals_are_one_line(
    recording: Path,
    router_endpoint: str,
    connect: Callable[[], zenoh.Session],
    capsys: pytest.CaptureFixture[str],
) -> None:
    sink = _Sink(connect())
    expected = 2 * _camera_messages(recording)  # the file twice: a split recording's two parts
    assert expected > 0
    rc = main(["replay", str(recording), str(recording), "--rate", "0", "--keys", CAMERA_KEYS,
               "--connect", router_endpoint, "--wait-subscribers", "2"])  # fmt: skip
    assert rc == 0
    assert _wait(lambda: sink.count() >= expected)
    assert all("/camera/" in key for key in sink.keys)  # only what the filter names
    totals = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert totals["files"] == [str(recording), str(recording)] and totals["passes"] == 1
    assert totals["messages_published"] == expected and totals["publish_errors"] == 0


def test_a_file_that_is_not_mcap_is_one_line_and_nothing_is_played(
    recording: Path,
    tmp_path: Path,
    router_endpoint: str,
    connect: Callable[[], zenoh.Session],
    capsys: pytest.CaptureFixture[str],
) -> None:
    sink = _Sink(connect())
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("not a recording")
    rc = main(["replay", str(recording), str(bogus), "--rate", "0", "--connect", router_endpoint])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert str(bogus) in err[0] and "not an MCAP file" in err[0] and "Traceback" not in err[0]
    time.sleep(QUIET_S)
    assert sink.count() == 0  # the first, good file was not played either
    rc = main(["replay", str(recording), "--rate", "-1", "--connect", router_endpoint])
    assert rc == 2 and "rate" in capsys.readouterr().err


# Damaged copies of the recording (cut, flipped, random bytes after the magic) played at once.
FUZZ_CASES = 9
FUZZ_SEED = 15


def test_a_damaged_recording_is_played_to_its_damage_then_one_line(
    recording: Path, tmp_path: Path, router_endpoint: str
) -> None:
    for i, (kind, data) in enumerate(fuzzed_inputs(recording.read_bytes(), FUZZ_CASES, FUZZ_SEED)):
        path = tmp_path / f"damaged{i}.mcap"
        path.write_bytes(MCAP_MAGIC + data if kind == "random bytes" else data)
        run = run_cli(["replay", str(path), "--rate", "0", "--connect", router_endpoint])
        if run.status == 0:  # a flip in a payload: its bytes are played as they are
            assert kind == "byte flips" and "Traceback" not in run.err, (kind, run.err)
        else:
            assert_one_line_error(run, str(path))
