"""The host's CPU accounting around a timed run (`skintrack.bench.host`)."""

from __future__ import annotations

import math
import subprocess
import sys

from skintrack.bench.host import HostTimes, HostUsage, host_times, parse_proc_stat, usage_between

STAT = """cpu  100 5 20 800 10 0 3 40 7 0
cpu0 50 2 10 400 5 0 1 20 0 0
cpu1 50 3 10 400 5 0 2 20 7 0
intr 12345
"""


def test_parse_proc_stat_sums_the_time_fields_and_reads_steal():
    # user nice system idle iowait irq softirq steal; guest (7) is inside user and not counted again.
    assert parse_proc_stat(STAT) == (100 + 5 + 20 + 800 + 10 + 0 + 3 + 40, 40)


def test_parse_proc_stat_old_kernel_and_bad_text():
    assert parse_proc_stat("cpu  10 0 5 85\n") == (100, 0)  # no steal field: none stolen
    assert parse_proc_stat("cpu0 1 2 3 4\n") is None  # no aggregate line
    assert parse_proc_stat("cpu  1 x 3 4\n") is None
    assert parse_proc_stat("cpu  1 2\n") is None
    assert parse_proc_stat("") is None


def test_usage_between_and_its_sum():
    a = HostTimes(1.0, 1000, 10)
    b = HostTimes(3.5, 1200, 40)
    u = usage_between(a, b)
    assert u == HostUsage(2.5, 30, 200) and math.isclose(u.steal_percent, 15.0)
    total = u + HostUsage(0.5, 10, 200)
    assert total == HostUsage(3.0, 40, 400) and math.isclose(total.steal_percent, 10.0)


def test_unknown_or_reset_counters_give_no_steal():
    u = usage_between(HostTimes(0.0, None, None), HostTimes(1.0, 500, 5))
    assert u.cpu_seconds == 1.0 and u.total_ticks == 0 and math.isnan(u.steal_percent)
    reset = usage_between(HostTimes(0.0, 900, 50), HostTimes(1.0, 100, 2))
    assert reset.total_ticks == 0 and math.isnan(reset.steal_percent)


def test_host_times_without_proc_stat(tmp_path):
    t = host_times(tmp_path / "missing")
    assert t.host_total_ticks is None and t.host_steal_ticks is None and t.process_cpu_s >= 0.0
    (tmp_path / "stat").write_text(STAT)
    assert host_times(tmp_path / "stat").host_steal_ticks == 40


_WORK_THEN_SLEEP = '''
import time
from skintrack.bench.host import host_times, usage_between
before = host_times()
x = 0.0
t_end = time.process_time() + 0.05
while time.process_time() < t_end:
    x += 1.0
time.sleep(0.05)
print(usage_between(before, host_times()).cpu_seconds)
'''


def test_cpu_time_counts_work_not_sleep():
    # In a process of its own: the process time counts every thread, and a thread an earlier test left
    # (a pool's worker, a kernel loader) would add its time to this one's.
    out = subprocess.run([sys.executable, "-c", _WORK_THEN_SLEEP], capture_output=True, text=True, timeout=60,
                         check=True)
    assert 0.04 <= float(out.stdout.strip()) < 0.09
