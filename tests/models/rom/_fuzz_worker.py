"""Fuzz worker: load and evaluate ROM artifacts named on stdin, one JSON line per file.

Each line is ``PATH FLAG``: FLAG ``0`` / ``1`` a brake ROM (``1``: `hil rom trust` it too),
``bb0`` / ``bb1`` a black-box ROM.

Run as ``python -m tests.models.rom._fuzz_worker`` by tests/models/rom/test_fuzz.py, so that a
signal (a kernel reading out of bounds) or a hang kills this process, not pytest. Before each
file it prints ``{"start": i}``; after it ``{"i": i, "outcome": ...}`` with ``refused`` (an
ArtifactError with a message), ``ok`` (a correct evaluation) or ``wrong`` / ``traceback`` (a
broken promise, with the detail).
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import traceback

import numpy as np

from hil.cli import main as hil_main
from hil.substructures.artifact import load_blackbox_rom
from models.errors import ArtifactError
from models.rom.blackbox_narx import blackbox_narx_simulate
from models.rom.evaluator import Evaluator
from models.rom.narx_evaluator import narx_simulate
from models.rom.store import load_rom


def _points(packed: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    lo, hi = packed[3:7:2], packed[4:7:2]
    return rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), size=(64, 2))


def _check(path: str, cli: bool) -> str:
    try:
        art = load_rom(path, require_lock=False)
    except ArtifactError as err:
        return "refused" if str(err) else "wrong: empty message"
    rng = np.random.default_rng(0)
    X = _points(art.packed, rng)
    if art.method.startswith("narx"):
        tau = narx_simulate(art.packed, np.abs(X))
        lo, hi = art.packed[13:15]
    else:
        tau = Evaluator(art.packed).predict(X)
        lo, hi = art.packed[15:17]
        inside = np.clip(X, art.packed[3:7:2], art.packed[4:7:2])
        python = np.clip(np.asarray(art.estimator.predict(inside)), lo, hi)
        dead = (art.packed[12] != 0) & (inside[:, 0] <= art.packed[13])
        python = np.where(dead, 0.0, python)
        if not np.allclose(tau, python, rtol=1e-9, atol=1e-9 * max(1.0, abs(hi))):
            return "wrong: kernel and estimator disagree"
    if not (np.all(np.isfinite(tau)) and np.all((lo <= tau) & (tau <= hi) | (tau == 0.0))):
        return f"wrong: output outside the limits [{lo:g}, {hi:g}]"
    return _trust(path) if art.method == "pce" and cli else "ok"


def _trust(path: str) -> str:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = hil_main(["rom", "trust", path])
    return "ok" if rc in (0, 2) else f"wrong: hil rom trust exit {rc}"


def _check_blackbox(path: str, cli: bool) -> str:
    """A dynamic black-box ROM: refused with a message, or a finite free run above its floor."""
    try:
        rom = load_blackbox_rom(path, require_lock=False)
    except ArtifactError as err:
        return "refused" if str(err) else "wrong: empty message"
    lo, hi = rom.bounds[:, 0], rom.bounds[:, 1]
    U = np.random.default_rng(0).uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo),
                                         size=(64, lo.size))
    y = blackbox_narx_simulate(rom.packed, U)
    if not np.all(np.isfinite(y)):
        return "wrong: non-finite output"
    if rom.packed[6] != 0.0 and np.any(y < rom.packed[7]):
        return "wrong: output below the floor"
    return _trust(path) if cli else "ok"


def main() -> int:
    for i, line in enumerate(sys.stdin):
        path, flag = line.rstrip("\n").rsplit(" ", 1)
        print(json.dumps({"start": i}), flush=True)
        try:
            outcome = (_check_blackbox(path, flag == "bb1") if flag.startswith("bb")
                       else _check(path, flag == "1"))
        except Exception:  # the promise is broken: report it, keep going
            outcome = "traceback: " + traceback.format_exc(limit=3)[-600:]
        print(json.dumps({"i": i, "outcome": outcome}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
