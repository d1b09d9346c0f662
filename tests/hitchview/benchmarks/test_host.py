"""The host's stolen CPU time, read from /proc/stat's aggregate line."""

from __future__ import annotations

from pathlib import Path

import pytest

from hitchview.benchmarks.host import CpuTimes, cpu_times, steal_share


def _stat(path: Path, cpu_line: str) -> Path:
    path.write_text(f"{cpu_line}\ncpu0 1 2 3 4 5 6 7 8 0 0\nintr 12345\n")
    return path


def test_the_aggregate_line_gives_the_total_and_the_stolen_ticks(tmp_path: Path) -> None:
    # user nice system idle iowait irq softirq steal guest guest_nice: guest is in user already.
    times = cpu_times(_stat(tmp_path / "stat", "cpu  100 5 20 300 10 1 4 60 30 0"))
    assert times == CpuTimes(total=100 + 5 + 20 + 300 + 10 + 1 + 4 + 60, steal=60)


@pytest.mark.parametrize(
    "content",
    ["", "intr 1 2 3\n", "cpu  1 2 3\n", "cpu  a b c d e f g h i j\n"],
    ids=["empty", "no cpu line", "too few fields", "not numbers"],
)
def test_a_stat_file_that_cannot_be_read_as_one_gives_none(tmp_path: Path, content: str) -> None:
    path = tmp_path / "stat"
    path.write_text(content)
    assert cpu_times(path) is None
    assert cpu_times(tmp_path / "absent") is None


def test_the_steal_share_is_stolen_over_all_ticks_between_two_readings() -> None:
    before, after = CpuTimes(total=1000, steal=50), CpuTimes(total=1400, steal=150)
    assert steal_share(before, after) == pytest.approx(0.25)
    assert steal_share(before, before) is None
    assert steal_share(None, after) is None and steal_share(before, None) is None


def test_this_host_reads_its_own_times() -> None:
    if not Path("/proc/stat").exists():
        pytest.skip("no /proc/stat here")
    before, after = cpu_times(), cpu_times()
    assert before is not None and after is not None
    assert after.total >= before.total and 0 <= after.steal <= after.total
