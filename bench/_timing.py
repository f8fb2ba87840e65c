"""Shared helpers of the bench scripts: run metadata, load sampling, percentiles, JSON output.

Every script in ``bench/`` is standalone (``python bench/bench_X.py [--quick]``) and writes
``bench/results/X.json`` (``results/bench-quick/X.json`` with ``--quick``, outside the committed
results, so that a short run never replaces the full figures). Each JSON holds a ``meta`` block
(command, date, git commit and whether the code was dirty, Python / numba / numpy versions, CPU
count, load average at start and end) and, next to every figure, the ``os.getloadavg()`` sampled
when that figure was measured: the machine is shared, the numbers are only comparable to ones
measured in the same run.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import gc
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: repository root (bench/..)
ROOT = Path(__file__).resolve().parent.parent
#: where the JSON results go
RESULTS_DIR = ROOT / "bench" / "results"
#: where short (``--quick``) variants go: outside the committed results, never over them
QUICK_DIR = ROOT / "results" / "bench-quick"
#: the ROM artifacts the benches use (the CLI default, relative to the repository root)
ROMS_DIR = ROOT / "results" / "roms"
#: percentiles reported for distributions
PERCENTILES: tuple[float, ...] = (50.0, 90.0, 99.0, 99.9)

if str(ROOT) not in sys.path:  # running `python bench/bench_X.py` without an installed package
    sys.path.insert(0, str(ROOT))


#: the module each console script of the project runs (pyproject.toml [project.scripts])
_ENTRY_MODULES = {"hil": "hil.cli", "hil-host": "hil.commands.host",
                  "vps-emulator": "vps_emulator"}


def tool_command(name: str) -> list[str]:
    """The argv head that runs the project's console script ``name`` in this interpreter's
    environment: the installed script beside the interpreter, else ``python -m`` its module."""
    exe = Path(sys.executable).parent / name
    return [str(exe)] if exe.exists() else [sys.executable, "-m", _ENTRY_MODULES[name]]


def last_json(text: str) -> dict[str, Any] | None:
    """The last line of a command's stdout that is a JSON object (None: there is none)."""
    for line in reversed(text.strip().splitlines()):
        try:
            found = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(found, dict):
            return found
    return None


def tool_json(cmd: list[str], timeout: float) -> dict[str, Any]:
    """Run a project command that prints one JSON document last (``--json``) from the
    repository root; its document with ``exit_code``, or ``complete: False`` and the tail of
    its stderr when it printed none (a crash or a refusal is a result to report, not a stop)."""
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=ROOT,
                          timeout=timeout)
    out = last_json(proc.stdout) or {"complete": False, "reason": proc.stderr.strip()[-400:]}
    out["exit_code"] = proc.returncode
    return out


def loadavg() -> list[float]:
    """``os.getloadavg()`` rounded to 2 decimals: [1 min, 5 min, 15 min]."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # not available on this platform
        return [float("nan")] * 3


def _git(*args: str) -> str:
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                             timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip()


def _versions() -> dict[str, str]:
    """Installed versions (package metadata: nothing gets imported for it)."""
    from importlib import metadata

    versions = {"python": platform.python_version()}
    for name in ("numpy", "numba", "scipy", "torch", "chaospy", "python-can", "cantools",
                 "python-can-remote"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def run_meta(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Metadata of this bench run (versions are completed by :func:`finish_meta`)."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0]) if argv else Path("?")
    try:
        script_txt = str(script.resolve().relative_to(ROOT))
    except ValueError:
        script_txt = str(script)
    # the code a figure was made with: results and documents written by the run do not count
    status = _git("status", "--porcelain", "--", "bench", "models", "hil", "vps_emulator",
                  ":(exclude)bench/results", ":(exclude)*.md")
    return {
        "command": " ".join(["python", script_txt, *argv[1:]]),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "git_commit": _git("rev-parse", "HEAD"),
        "git_dirty": bool(status),
        "host": platform.node(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),  # recorded, never changed
        "loadavg_start": loadavg(),
        "t_start": time.time(),
        "note": "shared 2-core machine: figures are only comparable within one run; "
                "loadavg = os.getloadavg() [1, 5, 15 min] sampled next to every figure",
    }


def finish_meta(meta: dict[str, Any]) -> dict[str, Any]:
    """Add end-of-run load, wall time and the installed package versions."""
    meta["loadavg_end"] = loadavg()
    meta["wall_s"] = round(time.time() - meta.pop("t_start", time.time()), 1)
    meta["versions"] = _versions()
    return meta


def dist(values: Sequence[float] | np.ndarray, *, digits: int = 4) -> dict[str, float | int]:
    """n, min, median (p50), p90, p99, p99.9, max and mean of a sample (same unit as input)."""
    a = np.asarray(values, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"n": 0}
    out: dict[str, float | int] = {"n": int(a.size), "min": float(a.min())}
    for q in PERCENTILES:
        out[f"p{q:g}"] = float(np.percentile(a, q))
    out["max"] = float(a.max())
    out["mean"] = float(a.mean())
    return {k: (round(v, digits) if isinstance(v, float) else v) for k, v in out.items()}


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Disable the cyclic garbage collector inside the block (restored after)."""
    was = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def time_batches(fn: Callable[[], Any], n_batches: int, per_batch: int) -> np.ndarray:
    """Time ``fn()`` (which runs ``per_batch`` calls, e.g. a compiled loop) ``n_batches`` times.

    Returns the per-call cost of each batch [us] (batch time / ``per_batch``): a distribution
    over batches of batch-averaged costs, not of single calls.
    """
    fn()  # warm (compile, caches)
    out = np.empty(n_batches)
    clock = time.perf_counter_ns
    with gc_paused():
        for i in range(n_batches):
            t0 = clock()
            fn()
            out[i] = (clock() - t0) / per_batch / 1e3
    return out


def time_calls(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> np.ndarray:
    """Time each single call ``fn(*args[i])`` with ``perf_counter_ns`` [us]."""
    fn(*args[0])
    out = np.empty(len(args))
    clock = time.perf_counter_ns
    with gc_paused():
        for i, a in enumerate(args):
            t0 = clock()
            fn(*a)
            out[i] = (clock() - t0) / 1e3
    return out


def figure(samples_us: Sequence[float] | np.ndarray, load: list[float], **extra: Any
           ) -> dict[str, Any]:
    """One measured figure: its distribution [us], the load average sampled with it, extras."""
    return {**extra, "us": dist(samples_us), "loadavg": load}


def parser(description: str) -> argparse.ArgumentParser:
    """The common command line: ``--quick`` and ``--out``."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="shorter variant (fewer samples)")
    p.add_argument("--out", type=Path, default=None,
                   help="JSON output (default bench/results/<name>.json; with --quick "
                        "results/bench-quick/<name>.json)")
    return p


def host_runs_parser(description: str, *, runs: int) -> argparse.ArgumentParser:
    """The command line of a script that runs ``hil-host`` N times: ``--runs``, ``--duration``,
    ``--brakes``, ``--quick`` (:func:`host_runs_arguments` applies it)."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--runs", type=int, default=runs, help="runs per configuration")
    p.add_argument("--duration", type=float, default=45.0, help="seconds per run")
    p.add_argument("--brakes", default="mixed")
    p.add_argument("--quick", action="store_true", help="2 runs of 10 s, into results/bench-quick")
    return p


def host_runs_arguments(p: argparse.ArgumentParser,
                        argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The parsed command line of :func:`host_runs_parser` (``--quick``: 2 runs of 10 s)."""
    args = p.parse_args(argv)
    if args.quick:
        args.runs, args.duration = 2, 10.0
    return args


def result_path(name: str, quick: bool, out: Path | None = None) -> Path:
    """Default output file of a bench."""
    if out is not None:
        return Path(out)
    return (QUICK_DIR if quick else RESULTS_DIR) / f"{name}.json"


def write_result(path: Path, meta: dict[str, Any], results: dict[str, Any]) -> Path:
    """Write ``{"meta": ..., "results": ...}`` as indented JSON; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"meta": finish_meta(meta), "results": results}
    path.write_text(json.dumps(payload, indent=1, allow_nan=True) + "\n")
    print(f"wrote {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}")
    return path


def scenario_slots(config: str) -> tuple[tuple[str, Any], tuple[str, Any]]:
    """(front, rear) brake slots of a configuration (ROMs from ``results/roms``, built once)."""
    from hil.offline.roms import brake_slots

    return brake_slots(config, ROMS_DIR, progress=False)
