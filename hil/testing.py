"""pytest plugin for bench tests (entry point ``pytest11``): a bench on a private bus, a factory
of hybrid runs against it, and assertions on NRMSE and verdicts.

Fixtures: ``vps_bench`` (a `vps-emulator` process on a bus of its own, stopped after the test),
``hybrid_run`` (``hybrid_run(brakes, duration=..., **run_hybrid kwargs) -> Recording`` against
that bench), ``assert_nrmse_below`` and ``assert_valid_run`` (the functions of the same name).
The heavy modules are imported only when a fixture is used, so the plugin costs nothing to a
test session that does not use it.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

__all__ = ["VpsBench", "assert_nrmse_below", "assert_valid_run", "start_bench"]


@dataclass
class VpsBench:
    """A `vps-emulator` child process on a private bus (a context manager; stop() idempotent)."""

    #: the bus spec to give a host (``udp_multicast:ff01::...,port=N`` or ``socketcan:vcan0``)
    bus: str
    mode: str
    pacing: str
    process: subprocess.Popen[bytes] = field(repr=False)

    @property
    def pid(self) -> int:
        return self.process.pid

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM by PID, then wait (SIGKILL after ``timeout``); returns the exit code."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return int(self.process.returncode)

    def __enter__(self) -> VpsBench:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_bench(*, mode: str = "lockstep", pacing: str = "fast",
                extra: Sequence[str] = ()) -> VpsBench:
    """Start `vps-emulator` on a bus nobody else uses (:func:`hil.link.bus.private_spec`)."""
    from hil.link.bus import private_spec  # noqa: PLC0415  python-can set-up (1 s) only for a bench

    spec = str(private_spec())
    cmd = [sys.executable, "-m", "vps_emulator", "--bus", spec, "--mode", mode,
           "--pacing", pacing, "--idle-timeout", "300", *extra]
    return VpsBench(spec, mode, pacing, subprocess.Popen(cmd, stdin=subprocess.DEVNULL))


def assert_nrmse_below(reference: Any, other: Any, limit_pct: float, *,
                       signals: Sequence[str] | None = None,
                       window: tuple[float, float] = (-math.inf, math.inf)) -> dict[str, float]:
    """Assert the project's NRMSE of every compared signal of ``other`` against ``reference``
    (recordings or paths, :func:`hil.api.compare`) is below ``limit_pct``; returns them."""
    from hil.api import compare  # noqa: PLC0415  the API (numba, CAN) only when asserting

    cmp = compare(reference, other, signals=signals, window=window)
    nrmse = cmp.nrmse()
    over = {k: v for k, v in nrmse.items() if not v < limit_pct}
    if over:
        table = "\n".join(cmp.lines())
        raise AssertionError(f"NRMSE >= {limit_pct:g} % for {sorted(over)}:\n{table}")
    return nrmse


def assert_valid_run(run: Any, *, allow_warnings: bool = False) -> None:
    """Assert the verdict of ``run`` (a :class:`hil.api.Recording` or a path) is VALID
    (or VALID WITH WARNINGS with ``allow_warnings``); the message lists what tripped."""
    from hil.api import Recording, load  # noqa: PLC0415  the API (numba, CAN) only when asserting
    from hil.offline.verdict import VALID, WARNINGS  # noqa: PLC0415  likewise

    recording = run if isinstance(run, Recording) else load(Path(run))
    verdict = recording.verdict
    if verdict is None:
        raise AssertionError(f"{recording.path or 'run'}: no verdict recorded")
    allowed = {VALID, WARNINGS} if allow_warnings else {VALID}
    if verdict.status not in allowed:
        raise AssertionError("\n".join(verdict.lines()))


@pytest.fixture
def vps_bench() -> Iterator[VpsBench]:
    """A lockstep, fast-paced bench on a private bus for one test, stopped by its PID after."""
    with start_bench() as bench:
        yield bench


@pytest.fixture
def hybrid_run(vps_bench: VpsBench, tmp_path: Path) -> Callable[..., Any]:
    """Factory: ``hybrid_run(brakes="fom", duration=1.0, **kwargs)`` runs the host against
    ``vps_bench`` (:func:`hil.api.run_hybrid`) and returns the Recording (kept in tmp_path)."""
    from hil.api import run_hybrid  # noqa: PLC0415  the API (numba, CAN) only when used

    counter = iter(range(1_000_000))

    def run(brakes: str = "fom", **kwargs: Any) -> Any:
        kwargs.setdefault("out", tmp_path / f"hybrid-{next(counter)}.h5")
        kwargs.setdefault("pacing", vps_bench.pacing)
        kwargs.setdefault("sync", vps_bench.mode)
        return run_hybrid(brakes, bus=vps_bench.bus, **kwargs)

    return run


@pytest.fixture(name="assert_nrmse_below")
def _assert_nrmse_below_fixture() -> Callable[..., dict[str, float]]:
    """:func:`assert_nrmse_below` (reference, other, limit_pct, signals=..., window=...)."""
    return assert_nrmse_below


@pytest.fixture(name="assert_valid_run")
def _assert_valid_run_fixture() -> Callable[..., None]:
    """:func:`assert_valid_run` (run, allow_warnings=False)."""
    return assert_valid_run

