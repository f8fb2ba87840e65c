"""The layout of a directory of ROMs (``--roms``): the one home of every path in it.

``<brake>-<method>.rom.npz`` (:func:`artifact_path`), the lock ``roms.lock.json``
(:func:`lock_path`, written by :mod:`models.rom.store`), ``designs/<design hash>.npz``
(:func:`designs_dir`, :func:`cached_design_points`) and ``convergence/<brake>-<method>.json``
(:func:`convergence_dir`, :func:`convergence_path`). Light on purpose (numpy only), so that
every layer can name a path without importing the estimators.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from models._typing import FloatArray

#: the lock file of a ROM directory: sha256 of every artifact built or trusted there
LOCK_NAME = "roms.lock.json"


def artifact_path(roms_dir: str | os.PathLike[str], brake: str, method: str) -> Path:
    """Where the artifact of one brake and method lives."""
    return Path(roms_dir) / f"{brake}-{method}.rom.npz"


def designs_dir(roms_dir: str | os.PathLike[str]) -> Path:
    """The design cache of a ROM directory (:func:`models.rom.design.build_design`)."""
    return Path(roms_dir) / "designs"


def convergence_dir(roms_dir: str | os.PathLike[str]) -> Path:
    """The `hil rom convergence` results of a ROM directory (named where none is found)."""
    return Path(roms_dir) / "convergence"


def convergence_path(roms_dir: str | os.PathLike[str], brake: str, method: str) -> Path:
    """Where `hil rom convergence` stores its result (read by the study report)."""
    return convergence_dir(roms_dir) / f"{brake}-{method}.json"


def cached_design_points(roms_dir: str | os.PathLike[str],
                         digest: str) -> tuple[FloatArray, FloatArray] | None:
    """(X, y) of the cached design ``digest`` of a ROM directory, or None when it is not there
    or unreadable (a reader never re-evaluates a design)."""
    path = designs_dir(roms_dir) / f"{digest}.npz"
    if not (isinstance(digest, str) and digest.isalnum() and path.is_file()):
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            return np.asarray(npz["X"], dtype=np.float64), np.asarray(npz["y"], dtype=np.float64)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def lock_path(artifact: str | os.PathLike[str]) -> Path:
    """The lock file beside an artifact."""
    return Path(artifact).parent / LOCK_NAME
