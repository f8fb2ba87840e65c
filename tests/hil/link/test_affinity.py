"""Tests of hil.link.affinity: the loop thread on its own CPU, the others off it, all restored."""

from __future__ import annotations

import os
import threading

import pytest

from hil.link.affinity import LoopCore, allowed_cpus, pick_cpus

pytestmark = pytest.mark.skipif(len(allowed_cpus()) < 2, reason="needs two CPUs")


def test_the_loop_gets_its_cpu_and_the_other_threads_the_rest() -> None:
    started, done = threading.Event(), threading.Event()
    seen: dict[str, set[int]] = {}

    def other() -> None:
        started.set()
        done.wait(10)

    thread = threading.Thread(target=other)
    thread.start()
    started.wait(10)
    before = set(os.sched_getaffinity(0))
    loop_cpu, others = pick_cpus()  # type: ignore[misc]
    try:
        with LoopCore(loop_cpu, others) as core:
            seen["loop"] = set(os.sched_getaffinity(0))
            seen["other"] = set(os.sched_getaffinity(thread.native_id))
            assert core.placement.startswith(f"loop on CPU {loop_cpu}, ")
        seen["after"] = set(os.sched_getaffinity(0))
        seen["other_after"] = set(os.sched_getaffinity(thread.native_id))
    finally:
        done.set()
        thread.join()
    assert seen["loop"] == {loop_cpu}
    assert seen["other"] == set(others) and loop_cpu not in seen["other"]
    assert seen["after"] == before and seen["other_after"] == before


def test_no_cpu_changes_nothing() -> None:
    before = set(os.sched_getaffinity(0))
    with LoopCore(None) as core:
        assert set(os.sched_getaffinity(0)) == before
    assert core.placement == "not pinned"


def test_a_cpu_the_process_may_not_use_is_not_pinned() -> None:
    with LoopCore(max(allowed_cpus()) + 64) as core:
        assert core.placement.startswith("not pinned")
