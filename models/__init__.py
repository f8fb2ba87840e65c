"""Pure numerics of the case study: substructures, scenario, parameters, surrogates.

No I/O, no clocks, no CAN.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path


def _numba_cache_dir() -> str:
    """A numba cache directory keyed by the content of every module of this package.

    numba invalidates a cached kernel only when its *own* file changes, not when a kernel it
    calls (compiled into it from another module) does; keying the directory by all sources makes
    a stale kernel impossible.
    """
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(here.rglob("*.py")):
        digest.update(path.relative_to(here).as_posix().encode())
        digest.update(path.read_bytes())
    key = digest.hexdigest()[:16]
    for base in (here.parent / ".cache" / "numba", Path(tempfile.gettempdir()) / "rths-numba"):
        try:
            target = base / key
            target.mkdir(parents=True, exist_ok=True)
            return str(target)
        except OSError:
            continue
    return ""


if "NUMBA_CACHE_DIR" not in os.environ:
    _dir = _numba_cache_dir()
    if _dir:
        os.environ["NUMBA_CACHE_DIR"] = _dir
        import sys

        if "numba" in sys.modules:  # numba read its config already: point it there too
            sys.modules["numba"].config.CACHE_DIR = _dir
