"""Fixtures for host tests: the bench emulator in a thread on a virtual bus (one process)."""

from __future__ import annotations

import contextlib
import itertools
import threading
from collections.abc import Iterator

import pytest

from hil.link.bus import open_bus
from vps_emulator.node import EcvtNode
from vps_emulator.serve import StopFlag, serve

_names = itertools.count()


@contextlib.contextmanager
def bench_in_thread(channel: str, *, mode: str = "lockstep", pacing: str = "fast",
                    injector=None, lockstep_timeout: float = 5.0,
                    auth=None) -> Iterator[EcvtNode]:
    """Run an EcvtNode on ``virtual:<channel>`` in a named thread until the block ends."""
    stop = StopFlag()
    bus = open_bus(f"virtual:{channel}")
    node = EcvtNode(bus, mode=mode, injector=injector, auth=auth)
    errors: list[BaseException] = []

    def target() -> None:
        try:
            serve(node, pacing=pacing, lockstep_timeout=lockstep_timeout, exit_on_stop=False,
                idle_timeout=0.0, stop=stop)
        except BaseException as err:  # re-raised in the test thread below
            errors.append(err)

    thread = threading.Thread(target=target, name=f"bench-{channel}")
    thread.start()
    try:
        yield node
    finally:
        stop.requested = True
        thread.join(timeout=10.0)
        bus.shutdown()
    if errors:
        raise errors[0]


@pytest.fixture
def virtual_channel() -> str:
    """A fresh virtual-bus channel name per test."""
    return f"test-{next(_names)}"
