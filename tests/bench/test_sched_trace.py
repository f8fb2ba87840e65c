"""bench/sched_trace.py: the scheduler's real-time accounting read right, the thread figures
taken over the SCHED_FIFO part of a run only."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent.parent / "bench"))
import sched_trace

DEBUG_EXCERPT = """\
rt_rq[0]:/
  .rt_nr_running                 : 1
  .rt_throttled                  : 0
  .rt_time                       : 60.970472
  .rt_runtime                    : 950.000000

dl_rq[0]:
rt_rq[1]:/
  .rt_nr_running                 : 1
  .rt_throttled                  : 1
  .rt_time                       : 950.611958
  .rt_runtime                    : 950.000000
"""


def test_the_real_time_accounting_of_each_cpu_is_read() -> None:
    assert sched_trace.rt_accounting(DEBUG_EXCERPT) == {0: (0, 60.970472), 1: (1, 950.611958)}
    assert sched_trace.rt_accounting("no such section") == {}


def test_thread_figures_cover_only_the_samples_under_sched_fifo() -> None:
    ms = 1_000_000
    cmd = "python -m hil.commands.host --spawn-vps"
    samples = [  # (t [s], {thread: (run ns, wait ns, cpu, policy, command)})
        (0.0, {"1/1": (0, 0, 0, 0, cmd), "1/2": (0, 0, 1, 0, cmd)}),
        (1.0, {"1/1": (900 * ms, 0, 0, 0, cmd), "1/2": (10 * ms, 0, 1, 0, cmd)}),  # start-up
        (2.0, {"1/1": (1600 * ms, 10 * ms, 1, 1, cmd), "1/2": (20 * ms, 0, 1, 0, cmd)}),
        (3.0, {"1/1": (2400 * ms, 20 * ms, 1, 1, cmd), "1/2": (30 * ms, 0, 1, 0, cmd)}),
        (4.0, {"1/1": (3000 * ms, 30 * ms, 0, 1, cmd), "1/2": (40 * ms, 0, 1, 0, cmd)}),
    ]
    figures = sched_trace._thread_figures(samples)
    assert [f["thread"] for f in figures] == ["1/1"]  # the other never ran under SCHED_FIFO
    f = figures[0]
    assert f["cpu_share_pct"] == 70.0  # (3000 - 1600) ms over 2 s, the start-up's 90 % left out
    assert f["worst_interval_pct"] == 80.0 and f["runqueue_wait_pct"] == 1.0
    assert f["cpus"] == [0, 1] and f["process"] == "hil.commands.host"
