"""Recovery of truncated and damaged MCAP files: every complete record kept, a fresh summary written;
files that are not MCAP are a clear McapFileError naming the file (random and truncated inputs)."""

from __future__ import annotations

import contextlib
import random
import struct
from pathlib import Path

import pytest
from mcap.reader import make_reader

from hitchview.msgs import ImuOrientation, codec
from hitchview.recording.info import mcap_info
from hitchview.recording.mcap_writer import McapWriter
from hitchview.recording.recover import (
    MCAP_MAGIC,
    McapFileError,
    finish_in_place,
    recover,
    scan,
    summary_bytes,
)
from hitchview.testing import mounted_tmpfs
from hitchview.transport import keys

VEHICLE = "test"
T0_NS = 1_700_000_000_000_000_000
N_MESSAGES = 400
# Small chunks: many chunk boundaries to cut between.
CHUNK_SIZE_BYTES = 2_000
FUZZ_CASES = 40
SEED = 15
TMPFS_SIZE = "1m"
PAGE_BYTES = 4096
# A chunk per message: a summary of many chunk indexes, several pages long.
TINY_CHUNK_BYTES = 100
RECORD_HEADER_BYTES = 9
APPLICATION_OPCODE = 0x80
# Slack left in the file's last page: room for a footer (50 bytes), not for a summary.
FOOTER_SLACK_BYTES = 100


def _write(path: Path, compression: str = "lz4", chunk_size_bytes: int = CHUNK_SIZE_BYTES) -> list[bytes]:
    """A recording of N_MESSAGES IMU messages on two keys plus metadata; their payloads in order."""
    payloads = []
    with (
        path.open("wb") as stream,
        McapWriter(
            stream, library="test", compression=compression, chunk_size_bytes=chunk_size_bytes
        ) as writer,  # type: ignore[arg-type]
    ):
        writer.add_metadata("test", {"a": "1"})
        for i in range(N_MESSAGES):
            body = "tractor" if i % 2 else "trailer"
            msg = ImuOrientation(stamp_ns=T0_NS + i, frame_id=body, source_address=0x80)
            writer.write(keys.imu_orientation(VEHICLE, body), msg, log_time_ns=T0_NS + i)
            payloads.append(codec.encode(msg))
    return payloads


def _read_back(path: Path, *, metadata: bool = True) -> list[bytes]:
    """The messages of a finished file through its index (make_reader fails on an unfinished one)."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        data = [m.data for _, _, m in reader.iter_messages(log_time_order=False)]
        assert summary.statistics.message_count == len(data)
        assert sum(summary.statistics.channel_message_counts.values()) == len(data)
        assert len(summary.chunk_indexes) == summary.statistics.chunk_count
        if metadata:
            assert [m.name for m in reader.iter_metadata()] == ["test"]
    return data


@pytest.mark.parametrize("compression", ["lz4", "zstd", "none"])
def test_every_complete_chunk_of_a_cut_file_is_recovered(tmp_path: Path, compression: str) -> None:
    source = tmp_path / "rec.mcap"
    payloads = _write(source, compression)
    whole = source.read_bytes()
    full = scan(source)
    assert full.complete and full.message_count == N_MESSAGES and len(full.chunk_indexes) > 5
    # Cut in the middle of each chunk: every chunk before it survives, nothing of the cut one.
    for index in full.chunk_indexes[1:]:
        cut = tmp_path / f"cut-{index.chunk_start_offset}.mcap"
        cut.write_bytes(whole[: index.chunk_start_offset + index.chunk_length // 2])
        result = scan(cut)
        before = [c for c in full.chunk_indexes if c.chunk_start_offset < index.chunk_start_offset]
        assert not result.complete and "cut short" in result.problem
        assert len(result.chunk_indexes) == len(before)
        fixed = tmp_path / f"fixed-{index.chunk_start_offset}.mcap"
        assert recover(cut, fixed).message_count == result.message_count
        recovered = _read_back(fixed)
        assert recovered == payloads[: len(recovered)]  # a prefix, byte for byte
        assert len(recovered) == result.message_count > 0


def test_a_complete_file_recovers_whole_and_finishes_in_place(tmp_path: Path) -> None:
    source = tmp_path / "rec.mcap"
    payloads = _write(source)
    assert recover(source, tmp_path / "copy.mcap").complete
    assert _read_back(tmp_path / "copy.mcap") == payloads
    with pytest.raises(McapFileError, match="exists already"):
        recover(source, tmp_path / "copy.mcap")
    # In place: cut after the last complete record, then a summary (what the recorder does on a full disk).
    whole = source.read_bytes()
    source.write_bytes(whole[: len(whole) * 2 // 3])
    kept = finish_in_place(source, fsync=False)
    assert kept.complete and 0 < kept.message_count < N_MESSAGES
    assert _read_back(source) == payloads[: kept.message_count]
    assert scan(source).complete


def test_a_corrupt_chunk_ends_what_is_kept(tmp_path: Path) -> None:
    source = tmp_path / "rec.mcap"
    payloads = _write(source)
    full = scan(source)
    damaged = bytearray(source.read_bytes())
    third = full.chunk_indexes[2]
    damaged[third.chunk_start_offset + third.chunk_length - 10] ^= 0xFF  # inside its compressed data
    source.write_bytes(bytes(damaged))
    result = scan(source)
    assert not result.complete and "corrupt CHUNK" in result.problem
    assert len(result.chunk_indexes) == 2
    recover(source, tmp_path / "fixed.mcap")
    assert _read_back(tmp_path / "fixed.mcap") == payloads[: result.message_count]


def test_not_mcap_is_a_clear_error(tmp_path: Path) -> None:
    rng = random.Random(SEED)
    cases = {
        "empty.mcap": b"",
        "random.mcap": rng.randbytes(5000),
        "magic-then-random.mcap": MCAP_MAGIC + rng.randbytes(5000),
        "magic-only.mcap": MCAP_MAGIC,
    }
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(McapFileError, match=name):
            scan(path)
        with pytest.raises(McapFileError, match=name):
            recover(path, tmp_path / f"fixed-{name}")
        assert not (tmp_path / f"fixed-{name}").exists()
    with pytest.raises(McapFileError, match="cannot read"):
        scan(tmp_path / "missing.mcap")


def test_fuzz_truncated_and_flipped_files(tmp_path: Path) -> None:
    """Any cut or flipped byte: a McapFileError, or a description and a recovery that reads back."""
    source = tmp_path / "rec.mcap"
    _write(source)
    whole = source.read_bytes()
    rng = random.Random(SEED)
    for case in range(FUZZ_CASES):
        data = bytearray(whole[: rng.randrange(len(whole))])
        for _ in range(rng.randrange(3)):
            if data:
                data[rng.randrange(len(data))] = rng.randrange(256)
        path = tmp_path / f"fuzz-{case}.mcap"
        path.write_bytes(bytes(data))
        try:
            described = mcap_info(path)
            result = recover(path, tmp_path / f"fixed-{case}.mcap")
        except McapFileError as exc:
            assert str(path) in str(exc)
            continue
        # A finished file (summary read) has a complete data section; one may be whole but its summary cut.
        assert described.messages == result.message_count and (result.complete or not described.complete)
        assert len(_read_back(tmp_path / f"fixed-{case}.mcap", metadata=False)) == result.message_count


def _padded(data: bytes, slack_bytes: int) -> bytes:
    """`data` and an application record (opcode 0x80, which readers skip) that ends `slack_bytes`
    before a page boundary."""
    length = (-(len(data) + RECORD_HEADER_BYTES + slack_bytes)) % PAGE_BYTES
    return data + struct.pack("<BQ", APPLICATION_OPCODE, length) + bytes(length)


@pytest.mark.parametrize("slack_bytes", [0, FOOTER_SLACK_BYTES], ids=["no-byte-free", "room-for-a-footer"])
def test_no_room_for_the_summary(tmp_path: Path, slack_bytes: int) -> None:
    """On a disk with not a page free, finishing in place writes a footer without a summary where
    the file's last page has room for one, else fails with OSError and leaves the file cut after
    its last complete record; either way every complete record is read back."""
    disk = tmp_path / "disk"
    disk.mkdir()
    with mounted_tmpfs(disk, TMPFS_SIZE) as problem:
        if problem is not None:
            pytest.skip(problem)
        source = tmp_path / "rec.mcap"
        payloads = _write(source, chunk_size_bytes=TINY_CHUNK_BYTES)
        full = scan(source)
        assert len(summary_bytes(full)) > PAGE_BYTES  # never fits in a page's slack
        last = full.chunk_indexes[-2]
        data = _padded(source.read_bytes()[: last.chunk_start_offset + last.chunk_length], slack_bytes)
        (tmp_path / "cut.mcap").write_bytes(data)
        expected = scan(tmp_path / "cut.mcap").message_count
        path = disk / "rec.mcap"
        path.write_bytes(data)  # complete records only: finishing frees nothing
        with (disk / "filler").open("wb", buffering=0) as filler, contextlib.suppress(OSError):
            while True:  # every page of the disk taken
                filler.write(bytes(PAGE_BYTES))
        if slack_bytes == 0:
            with pytest.raises(OSError):
                finish_in_place(path, fsync=False)
            assert path.read_bytes() == data
            recover(path, tmp_path / "fixed.mcap")
            path = tmp_path / "fixed.mcap"
        else:
            kept = finish_in_place(path, fsync=False)
            assert kept.complete and not kept.indexed
        with path.open("rb") as stream:  # a footer without a summary: read from the start
            read = [m.data for _, _, m in make_reader(stream).iter_messages(log_time_order=False)]
    assert read == payloads[:expected] and 0 < expected < len(payloads)
