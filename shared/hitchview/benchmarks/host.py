"""The host's state over a benchmark: how much of the machine's CPU time the hypervisor took.

On a virtual machine, `steal` in /proc/stat is time a virtual CPU was ready to run but the host
ran something else. Our 2-core hosts have lost up to 28 % of their CPU time to it, enough to halve a
renderer's parallel speed-up, so benchmarks print it beside their figures. Linux only; elsewhere
the share is None.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

PROC_STAT = Path("/proc/stat")
# Fields of the aggregate `cpu` line of /proc/stat (proc(5)): user nice system idle iowait irq
# softirq steal guest guest_nice; guest time is already counted in user.
STEAL_FIELD = 7
COUNTED_FIELDS = 8


@dataclass(frozen=True)
class CpuTimes:
    """The machine's CPU time in clock ticks since boot: all of it, and the part stolen."""

    total: int
    steal: int


def cpu_times(stat: Path = PROC_STAT) -> CpuTimes | None:
    """The aggregate CPU times of /proc/stat now; None where there is none to read or parse."""
    try:
        first = stat.read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if len(first) < COUNTED_FIELDS + 1 or first[0] != "cpu":
        return None
    try:
        fields = [int(value) for value in first[1 : COUNTED_FIELDS + 1]]
    except ValueError:
        return None
    return CpuTimes(sum(fields), fields[STEAL_FIELD])


def steal_share(before: CpuTimes | None, after: CpuTimes | None) -> float | None:
    """The share (0..1) of the machine's CPU time the hypervisor took between two readings."""
    if before is None or after is None or after.total <= before.total:
        return None
    return (after.steal - before.steal) / (after.total - before.total)
