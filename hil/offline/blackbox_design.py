"""Experimental designs of any black box: static (settled LHS points) and dynamic (sequences).

A black box is a :class:`hil.substructures.Substructure` (an FMU, a Python model): only its
named inputs are set and its named outputs read. Two designs:

* **static**: ``n`` seeded Latin-hypercube points over the input box; at each point a fresh
  co-simulation holds the inputs until every output has settled (:class:`SettleCriterion`) and
  records the settled outputs;
* **dynamic**: the random input sequences of the project's NARX designs
  (:func:`models.rom.dynamic_design.force_sequence` for the first input,
  :func:`models.rom.dynamic_design.omega_sequence` for the others, mapped onto the box), driven
  through the box at a fixed step from its initial state, the outputs recorded at every step.

Both are cached by a hash of everything that defines them (the FMU's SHA-256 or the Python
model's source, the box, the outputs, the size, the seed, the criterion, the start values).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zipfile
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.link.errors import ConfigError
from hil.substructures import Substructure, SubstructureError, open_substructure
from models._typing import FloatArray
from models.progress import progress_bar

#: part of every black-box design hash; bump when the meaning of a design changes
BLACKBOX_DESIGN_VERSION = 1


@dataclass(frozen=True)
class InputBox:
    """Named inputs and their ranges: ``bounds[i] = [lo, hi]`` of ``names[i]``."""

    names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]

    @property
    def array(self) -> FloatArray:
        """The box as an array, shape (n_inputs, 2)."""
        return np.array(self.bounds, dtype=np.float64).reshape(-1, 2)


def parse_inputs(specs: Sequence[str]) -> InputBox:
    """``["F_br=0:50", "w_fw=0:200"]`` -> the box; ConfigError (``--input``) listing every
    malformed entry."""
    names: list[str] = []
    bounds: list[tuple[float, float]] = []
    problems = []
    for spec in specs:
        name, sep, rng = spec.partition("=")
        lo_txt, sep2, hi_txt = rng.partition(":")
        try:
            lo, hi = float(lo_txt), float(hi_txt)
        except ValueError:
            lo = hi = math.nan
        if not (sep and sep2 and name.strip()) or not (math.isfinite(lo) and math.isfinite(hi)):
            problems.append(f"expected NAME=LO:HI with finite numbers, got {spec!r}")
        elif not lo < hi:
            problems.append(f"{name}: expected LO < HI, got {lo:g}:{hi:g}")
        elif name in names:
            problems.append(f"{name}: given twice")
        else:
            names.append(name.strip())
            bounds.append((lo, hi))
    if not specs:
        problems.append("expected at least one input NAME=LO:HI")
    if problems:
        raise ConfigError("; ".join(problems), field="--input")
    return InputBox(tuple(names), tuple(bounds))


def parse_starts(specs: Sequence[str]) -> dict[str, float]:
    """``["efficient=0"]`` -> ``{"efficient": 0.0}``; ConfigError (``--start``)."""
    out: dict[str, float] = {}
    for spec in specs:
        name, sep, value = spec.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not (sep and name) or not math.isfinite(number):
            raise ConfigError(f"expected NAME=VALUE with a finite number, got {spec!r}",
                              field="--start")
        out[name] = number
    return out


@dataclass(frozen=True)
class BlackBox:
    """Where a black box comes from: ``kind`` ``fmu`` (a path) or ``python`` (module:callable).

    Attributes
    ----------
    kind, location : str
    start_values : dict of str to float
        FMU parameters set before initialisation (FMUs only).
    """

    kind: str
    location: str
    start_values: dict[str, float] = field(default_factory=dict)

    def open(self, inputs: Sequence[str], outputs: Sequence[str]) -> Substructure:
        """The substructure, with the named inputs and outputs."""
        options: dict[str, Any] = {}
        if self.kind == "fmu":
            options["start_values"] = self.start_values
        elif self.start_values:
            raise ConfigError("start values are for FMU parameters; a Python model takes none",
                              field="--start")
        return open_substructure(self.kind, self.location, list(inputs), list(outputs),
                                 **options)

    def identity(self) -> dict[str, Any]:
        """What identifies the model in artifacts and hashes (FMU: name, GUID, SHA-256,
        variables; Python: the spec and the SHA-256 of its module file)."""
        if self.kind == "fmu":
            from hil.substructures.fmu import read_fmu_info  # noqa: PLC0415

            return {"kind": "fmu", **read_fmu_info(self.location).as_dict(),
                    "start_values": dict(self.start_values)}
        import importlib.util  # noqa: PLC0415

        from hil.substructures.fmu import file_sha256  # noqa: PLC0415

        module = self.location.partition(":")[0]
        spec = importlib.util.find_spec(module)
        origin = spec.origin if spec is not None else None
        digest = file_sha256(origin) if origin and os.path.isfile(origin) else ""
        return {"kind": "python", "callable": self.location, "sha256": digest}


@dataclass(frozen=True)
class SettleCriterion:
    """When a held co-simulation counts as settled (the static design's criterion).

    The inputs are held from the initial state and the box is stepped with ``step_s``; its
    outputs are sampled every ``span_s / checks`` (a checkpoint). The point is settled at the
    first checkpoint ``t >= span_s`` at which every output at each of the last ``checks``
    checkpoints (the whole last ``span_s``) lies within ``rtol * max(|y(t)|, atol)`` of
    ``y(t)``; not settled after ``max_time_s`` is an error naming the point. A mode of time
    constant ``T`` is left with a relative error below about ``rtol * max(1, T / span_s)``.

    Only outputs are looked at, so a model that answers after a dead time looks settled at its
    initial output until the dead time is over: ``span_s`` (``--settle-s``) must exceed the
    longest dead time in the box (the brakes: the clearance take-up, ~0.24 s at 1.6 N front,
    0.09 s at 2 N, longer only within ~0.04 N of the cut-off force).

    Attributes
    ----------
    step_s, span_s : float, [s]
    checks : int
    rtol : float
    atol : float, [output units]
    max_time_s : float, [s]
    """

    step_s: float = 1.0e-4
    span_s: float = 0.5
    checks: int = 5
    rtol: float = 1.0e-9
    atol: float = 1.0e-9
    max_time_s: float = 20.0

    def problems(self) -> list[str]:
        """What is wrong (empty: fine), each naming its option."""
        out = []
        if not (math.isfinite(self.step_s) and self.step_s > 0.0):
            out.append(f"--step-s: expected a positive number of seconds, got {self.step_s!r}")
        elif not (math.isfinite(self.span_s) and self.span_s >= self.checks * self.step_s):
            out.append(f"--settle-s: expected a number of seconds >= {self.checks} x --step-s "
                       f"({self.checks * self.step_s:g}), got {self.span_s!r}")
        elif self.max_time_s < self.span_s:
            out.append(f"max_time_s: expected >= --settle-s ({self.span_s:g}), got "
                       f"{self.max_time_s!r}")
        return out

    @property
    def window_steps(self) -> int:
        """Steps between checkpoints (rounded, at least 1)."""
        return max(1, round(self.span_s / self.checks / self.step_s))


def settle(sub: Substructure, u: FloatArray, crit: SettleCriterion) -> tuple[FloatArray, float]:
    """Settled outputs of ``sub`` with ``u`` held from a fresh start, and the time it took [s].

    Raises
    ------
    SubstructureError
        Not settled within ``crit.max_time_s``.
    """
    sub.reset()
    n, h = crit.window_steps, crit.step_s
    k = 0
    recent: list[FloatArray] = []
    max_windows = max(crit.checks + 1, math.ceil(crit.max_time_s / (n * h)))
    for _ in range(max_windows):
        for _ in range(n):
            y = sub.step(k * h, h, u)
            k += 1
        tol = crit.rtol * np.maximum(np.abs(y), crit.atol)
        if len(recent) == crit.checks and all(bool((np.abs(r - y) <= tol).all())
                                              for r in recent):
            return y, k * h
        recent = [*recent[-(crit.checks - 1):], y] if crit.checks > 1 else [y]
    raise SubstructureError(f"{sub.source}: outputs {list(sub.output_names)} not settled within "
                            f"{crit.max_time_s:g} s (rtol {crit.rtol:g} over {crit.span_s:g} s) "
                            f"at inputs {dict(zip(sub.input_names, u.tolist(), strict=True))}",
                            source=sub.source)


@dataclass(frozen=True)
class StaticDesign:
    """A static black-box design: ``X`` (n, d) inputs, ``Y`` (n, n_outputs) settled outputs,
    ``settle_s`` (n,) the co-simulated time each point took, and its ``hash``."""

    X: FloatArray
    Y: FloatArray
    settle_s: FloatArray
    box: InputBox
    outputs: tuple[str, ...]
    hash: str


@dataclass(frozen=True)
class DynamicDesign:
    """A dynamic black-box design: inputs ``U`` (n, d) held over each step of ``step_s``,
    outputs ``Y`` (n, n_outputs) at the step ends, from the box's initial state."""

    U: FloatArray
    Y: FloatArray
    step_s: float
    box: InputBox
    outputs: tuple[str, ...]
    hash: str


def design_key(model: BlackBox, box: InputBox, outputs: Sequence[str],
               **what: Any) -> str:
    """SHA-256 (hex) of everything that defines a design of ``model``."""
    doc = {"version": BLACKBOX_DESIGN_VERSION, "model": model.identity(),
           "inputs": list(box.names), "bounds": [list(b) for b in box.bounds],
           "outputs": list(outputs), **what}
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


_WORKER: dict[str, Any] = {}


def _worker_open(model: BlackBox, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> None:
    _WORKER["sub"] = model.open(inputs, outputs)


def _worker_settle(u: FloatArray, crit: SettleCriterion) -> tuple[FloatArray, float]:
    return settle(_WORKER["sub"], u, crit)


def _cache_read(path: Path | None, digest: str) -> dict[str, np.ndarray] | None:
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None
    return data if str(data.get("hash")) == digest else None


def _cache_write(path: Path | None, **arrays: Any) -> None:
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    os.replace(tmp, path)


def static_design(model: BlackBox, box: InputBox, outputs: Sequence[str], *, n: int = 200,
                  seed: int = 0, criterion: SettleCriterion | None = None,
                  cache_dir: Path | None = None, jobs: int | None = None,
                  progress: bool = True) -> StaticDesign:
    """Seeded LHS over ``box``, each point settled (module docstring); cached in ``cache_dir``.

    ``jobs`` worker processes (None: every available core; 1: in this process), each with its
    own instance of the model.
    """
    from models.rom.design import design_points  # noqa: PLC0415  (chaospy/scipy: ROM work only)

    crit = criterion or SettleCriterion()
    if crit.problems():
        raise ConfigError("; ".join(crit.problems()))
    outs = tuple(outputs)
    digest = design_key(model, box, outs, design="static", n=int(n), seed=int(seed),
                        criterion=asdict(crit))
    path = None if cache_dir is None else Path(cache_dir) / f"bb-static-{digest[:24]}.npz"
    cached = _cache_read(path, digest)
    if cached is not None:
        return StaticDesign(cached["X"], cached["Y"], cached["settle_s"], box, outs, digest)
    X = design_points(box.array, n=n, seed=seed)
    Y = np.full((X.shape[0], len(outs)), np.nan)
    times = np.full(X.shape[0], np.nan)
    if jobs is None:
        jobs = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    bar = progress_bar(X.shape[0], progress, "design")
    try:
        if jobs <= 1:
            with model.open(box.names, outs) as sub:
                for i, u in enumerate(X):
                    Y[i], times[i] = settle(sub, u, crit)
                    if bar is not None:
                        bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=min(jobs, X.shape[0]), initializer=_worker_open,
                                     initargs=(model, box.names, outs)) as pool:
                for i, (y, t) in enumerate(pool.map(_worker_settle, X, [crit] * X.shape[0])):
                    Y[i], times[i] = y, t
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    _cache_write(path, X=X, Y=Y, settle_s=times, hash=np.str_(digest))
    return StaticDesign(X, Y, times, box, outs, digest)


def input_sequences(box: InputBox, duration: float, seed: int, step_s: float) -> FloatArray:
    """The dynamic design's inputs (n, d): the NARX designs' force sequence for the first
    input, their speed random walk for the others (seeds ``seed``, ``seed + 7919 j``), each
    mapped onto its range."""
    from models.rom.dynamic_design import force_sequence, omega_sequence  # noqa: PLC0415

    cols = []
    for j, (lo, hi) in enumerate(box.bounds):
        if j == 0:
            unit = force_sequence(duration, 1.0, seed, dt=step_s)
        else:
            unit = omega_sequence(duration, 1.0, seed + 7919 * (j - 1), dt=step_s)
        cols.append(lo + (hi - lo) * unit)
    return np.column_stack(cols)


def drive(sub: Substructure, U: FloatArray, step_s: float, progress: bool = False,
          ) -> FloatArray:
    """Outputs (n, n_outputs) of ``sub`` driven from a fresh start by ``U`` (n, d), one row
    held per step of ``step_s``."""
    sub.reset()
    Y = np.empty((U.shape[0], len(sub.output_names)))
    bar = progress_bar(U.shape[0], progress, "sequence", mininterval=1.0)
    every = max(1, U.shape[0] // 100)
    for k in range(U.shape[0]):
        Y[k] = sub.step(k * step_s, step_s, U[k])
        if bar is not None and k % every == every - 1:
            bar.update(every)
    if bar is not None:
        bar.close()
    return Y


def dynamic_design(model: BlackBox, box: InputBox, outputs: Sequence[str], *,
                   duration: float, seed: int, step_s: float,
                   cache_dir: Path | None = None, progress: bool = True) -> DynamicDesign:
    """:func:`input_sequences` driven through the model (cached like :func:`static_design`)."""
    outs = tuple(outputs)
    digest = design_key(model, box, outs, design="dynamic", duration=float(duration),
                        seed=int(seed), step_s=float(step_s))
    path = None if cache_dir is None else Path(cache_dir) / f"bb-dynamic-{digest[:24]}.npz"
    cached = _cache_read(path, digest)
    if cached is not None:
        return DynamicDesign(cached["U"], cached["Y"], float(step_s), box, outs, digest)
    U = input_sequences(box, duration, seed, step_s)
    with model.open(box.names, outs) as sub:
        Y = drive(sub, U, step_s, progress)
    _cache_write(path, U=U, Y=Y, hash=np.str_(digest))
    return DynamicDesign(U, Y, float(step_s), box, outs, digest)
