"""Shared fixtures and guards: seeded RNG, no leaked threads or child processes."""

from __future__ import annotations

import os
import threading

import numpy as np
import psutil
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

OUR_PACKAGES = ("hil", "models", "vps_emulator", "tests")


@pytest.fixture(autouse=True)
def _seeded_rng() -> None:
    # Legacy global RNG seeded so that any stray np.random use stays reproducible.
    np.random.seed(12345)


def _ours(thread: threading.Thread) -> bool:
    """A thread the project started (daemon or not): its target or its class is ours.

    Library threads (dask, torch, python-can-remote's client) are theirs to manage.
    """
    target = getattr(thread, "_target", None)
    module = getattr(target, "__module__", None) or type(thread).__module__
    return module.split(".")[0] in OUR_PACKAGES


@pytest.fixture(autouse=True)
def _no_leaks():
    threads_before = {t.ident for t in threading.enumerate()}
    children_before = {p.pid for p in psutil.Process().children(recursive=True)}
    yield
    # Give closing threads a moment to finish.
    for t in threading.enumerate():
        if t.ident not in threads_before and t is not threading.current_thread():
            t.join(timeout=5.0)
    leaked_threads = [
        t.name for t in threading.enumerate()
        if t.ident not in threads_before and t.is_alive() and _ours(t)
    ]
    assert not leaked_threads, f"threads leaked by the test: {leaked_threads}"
    leaked = []
    for p in psutil.Process().children(recursive=True):
        if p.pid in children_before:
            continue
        try:
            p.wait(timeout=5.0)
        except psutil.TimeoutExpired:
            try:
                if p.status() != psutil.STATUS_ZOMBIE:  # a dead grandchild init has to reap
                    leaked.append(f"{p.pid} {' '.join(p.cmdline()[:3])}")
            except psutil.NoSuchProcess:  # ZombieProcess included
                pass
        except psutil.NoSuchProcess:
            pass
    assert not leaked, f"child processes leaked by the test: {leaked}"


@pytest.fixture(scope="session")
def linear_rom_slots():
    """Cheap stand-in ROM brakes: degree-1 PCEs of a linear torque map (no FOM evaluations).

    For tests of the plumbing (buses, clocks, recorders) that need ROM-cost brakes; the real
    ROMs are built and checked in tests/models/rom and tests/hil/offline/test_roms.py.
    """
    from models.brake import FRONT_DESIGN_BOUNDS, REAR_DESIGN_BOUNDS
    from models.rom.pce import PolynomialChaos

    rng = np.random.default_rng(0)
    slots = []
    for bounds, gain in ((FRONT_DESIGN_BOUNDS, 0.68), (REAR_DESIGN_BOUNDS, 0.48)):
        b = np.asarray(bounds)
        X = b[:, 0] + rng.random((20, 2)) * (b[:, 1] - b[:, 0])
        pce = PolynomialChaos(bounds=b, degree=1).fit(X, gain * X[:, 0])
        slots.append(("rom", pce.to_packed()))
    return tuple(slots)
