"""What made a run: the one metadata dict every writer stores (HDF5 attributes, MF4 header and
comment, Rerun text document) and every ``--json`` summary carries under ``metadata``.

Flat, native values only (str, int, float, bool), so an HDF5 attribute per key maps 1:1.
"""

from __future__ import annotations

import functools
import hashlib
import json
import subprocess
import time
from collections.abc import Mapping
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import psutil

#: the distribution whose version is recorded
DISTRIBUTION = "rths-motorcycle"


def run_metadata(*, source: str, scenario: str, brakes: str, seed: int, prototype: str,
                 duration_s: float, exchange_period_s: float, bus: str = "",
                 rom_artifacts: Mapping[str, Path] | None = None,
                 started_utc: str | None = None, **extra: Any) -> dict[str, Any]:
    """The metadata of one run.

    Parameters
    ----------
    source : the program that wrote it (``hil simulate``, ``hil-host``).
    scenario : the name of the driving scenario the run followed (models.scenario: ``paper``,
        a named manoeuvre or the CSV file it came from).
    brakes : brake configuration (fom, pce, ffnn, mixed).
    seed : seed of the prototype LHS (and of fault injection).
    prototype : ``nominal`` or the LHS index, as given.
    duration_s, exchange_period_s : [s].
    bus : the bus spec used ("" offline).
    rom_artifacts : ``{brake: artifact path}`` of the ROMs used (path, SHA-256, rebuilt flag).
    started_utc : wall-clock start, ISO 8601 UTC (default: now).
    extra : further flat values (sync, pacing, ...).
    """
    meta: dict[str, Any] = {
        "source": source,
        "software": DISTRIBUTION,
        "software_version": software_version(),
        "git_revision": git_revision(),
        "started_utc": started_utc or utc_now(),
        "scenario": scenario,
        "brakes": brakes,
        "seed": int(seed),
        "prototype_label": str(prototype),
        "duration_s": float(duration_s),
        "exchange_period_s": float(exchange_period_s),
        "bus": bus,
    }
    meta.update(rom_metadata(rom_artifacts or {}))
    meta.update(extra)
    return meta


def rom_metadata(artifacts: Mapping[str, Path]) -> dict[str, Any]:
    """``rom_<brake>_path``, ``_sha256`` and ``_rebuilt`` (written by this process) per ROM."""
    meta: dict[str, Any] = {}
    started = process_start_s()
    for brake, path in sorted(artifacts.items()):
        path = Path(path)
        meta[f"rom_{brake}_path"] = str(path)
        meta[f"rom_{brake}_sha256"] = sha256(path) if path.is_file() else ""
        meta[f"rom_{brake}_rebuilt"] = bool(path.is_file() and path.stat().st_mtime >= started)
    return meta


def as_text(meta: Mapping[str, Any]) -> str:
    """The metadata as a Markdown table (the Rerun document, the MF4 comment)."""
    lines = ["| key | value |", "|---|---|"]
    lines += [f"| {key} | {value} |" for key, value in meta.items()]
    return "\n".join(lines)


def as_json(meta: Mapping[str, Any]) -> str:
    return json.dumps(dict(meta), sort_keys=False, default=str)


def utc_now() -> str:
    """Wall-clock now, ISO 8601 UTC with microseconds (``2026-12-16T02:43:00.123456+00:00``)."""
    return datetime.now(UTC).isoformat()


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


@functools.cache
def software_version() -> str:
    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return "unknown (not installed)"


@functools.cache
def git_revision() -> str:
    """``git describe``-like revision of the source tree ("" when not a git checkout)."""
    root = Path(__file__).resolve().parents[3]
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=2.0, check=True).stdout.strip()
        # the code's state: results and documents a bench run writes do not make it dirty
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "-uno", "--",
                                ".", ":(exclude)bench/results", ":(exclude)*.md"],
                               capture_output=True, text=True, timeout=2.0,
                               check=False).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return f"{out}-dirty" if dirty else out


@functools.cache
def process_start_s() -> float:
    """Wall-clock start of this process [s since the epoch] (psutil; else import time)."""
    try:
        return float(psutil.Process().create_time())
    except psutil.Error:
        return _IMPORTED_AT


_IMPORTED_AT = time.time()
