"""How busy the host was while a run was timed: the process's CPU time and the CPU time the hypervisor
stole from this (virtual) machine.

Frames/s on a shared virtual machine depend on the hour: the same run of the same take was measured at
25.6 s of CPU time at one hour and 42 s at another, with 12 % of the virtual cores' time stolen by the
host (docs/benchmark.md). A run's frames/s is therefore reported beside its CPU seconds per frame and
the share of time stolen, so a slow hour can be told from slower code.

Steal comes from Linux's /proc/stat (the aggregate "cpu" line, in clock ticks); where it cannot be read
the share is NaN.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

PROC_STAT = Path("/proc/stat")

#: The fields of /proc/stat's "cpu" line counted as time (guest and guest_nice are inside user and nice).
_FIELDS = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")


@dataclass(frozen=True)
class HostTimes:
    """Clock readings at one instant.

    Attributes:
        process_cpu_s: this process's CPU time, all threads (seconds, `time.process_time`).
        host_total_ticks, host_steal_ticks: the aggregate CPU time of every core, and its part stolen,
            in clock ticks since boot (/proc/stat); None where unknown.
    """

    process_cpu_s: float
    host_total_ticks: int | None
    host_steal_ticks: int | None


@dataclass(frozen=True)
class HostUsage:
    """What happened between two `HostTimes`.

    Attributes:
        cpu_seconds: CPU time the process used (seconds, all threads).
        steal_ticks, total_ticks: the cores' stolen and total time in clock ticks (0 where unknown).
    """

    cpu_seconds: float
    steal_ticks: int
    total_ticks: int

    @property
    def steal_percent(self) -> float:
        """Share of the cores' time stolen by the hypervisor (percent; NaN where unknown)."""
        return 100.0 * self.steal_ticks / self.total_ticks if self.total_ticks > 0 else float("nan")

    def __add__(self, other: "HostUsage") -> "HostUsage":
        return HostUsage(self.cpu_seconds + other.cpu_seconds, self.steal_ticks + other.steal_ticks,
                         self.total_ticks + other.total_ticks)


def parse_proc_stat(text: str) -> tuple[int, int] | None:
    """(total, steal) clock ticks from the aggregate "cpu" line of /proc/stat's text, or None when the
    line is missing or malformed (fields after "steal" are not time of their own and are ignored; a
    kernel too old to report steal gives 0)."""
    for line in text.splitlines():
        parts = line.split()
        if not parts or parts[0] != "cpu":
            continue
        try:
            values = [int(v) for v in parts[1:1 + len(_FIELDS)]]
        except ValueError:
            return None
        if len(values) < 4:
            return None
        values += [0] * (len(_FIELDS) - len(values))
        return sum(values), values[_FIELDS.index("steal")]
    return None


def host_times(proc_stat: Path = PROC_STAT) -> HostTimes:
    """The process's CPU time and the host's tick counters now."""
    cpu = time.process_time()
    try:
        ticks = parse_proc_stat(proc_stat.read_text())
    except OSError:
        ticks = None
    total, steal = ticks if ticks is not None else (None, None)
    return HostTimes(cpu, total, steal)


def usage_between(before: HostTimes, after: HostTimes) -> HostUsage:
    """The CPU time used and the ticks stolen from `before` to `after` (ticks 0 where either is unknown)."""
    known = None not in (before.host_total_ticks, after.host_total_ticks, before.host_steal_ticks,
                         after.host_steal_ticks)
    total = after.host_total_ticks - before.host_total_ticks if known else 0
    steal = after.host_steal_ticks - before.host_steal_ticks if known else 0
    if total < 0 or steal < 0:  # counters reset: nothing known
        total, steal = 0, 0
    return HostUsage(max(after.process_cpu_s - before.process_cpu_s, 0.0), steal, total)
