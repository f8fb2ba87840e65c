"""Rewrite a ROM artifact as whoever edits the file can: arrays and metadata changed, the
checksums recomputed, so that only validation and the lock can tell."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from models.rom.archive import array_sha256


def rewrite(path: Path, mutate: Callable[[dict[str, np.ndarray], dict[str, Any]], object]) -> None:
    """Call ``mutate(arrays, meta)`` on the artifact at ``path``, then write it back in place."""
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(arrays.pop("__metadata__").tobytes())
    mutate(arrays, meta)
    meta["checksums"] = {k: array_sha256(v) for k, v in arrays.items()}
    arrays["__metadata__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
