"""Per-call cost of a compiled ROM kernel: the one timing harness of the evaluators."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import numpy as np


def median_call_us(run_batch: Callable[[], object], n_calls: int, *, repeats: int = 7,
                   cpu: bool = False) -> float:
    """Median cost of one call [us] of ``run_batch``, a compiled loop of ``n_calls`` calls.

    ``run_batch`` is called once to compile and warm, then ``repeats`` times with the garbage
    collector paused. Wall-clock time by default; ``cpu=True``: this thread's CPU time instead
    (not inflated when other processes share the cores).
    """
    run_batch()
    clock = time.thread_time_ns if cpu else time.perf_counter_ns
    per_call = []
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(int(repeats)):
            t0 = clock()
            run_batch()
            per_call.append((clock() - t0) / int(n_calls) / 1e3)
    finally:
        if was_enabled:
            gc.enable()
    return float(np.median(per_call))
