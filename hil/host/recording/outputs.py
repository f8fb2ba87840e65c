"""Which recorder writes an ``--out`` file (by suffix), and the checks every output path passes
before anything starts.

The checks leave nothing behind: an output is refused when it is an existing directory, when
two outputs name the same file, when it exists and ``--overwrite`` was not given, or when its
nearest existing parent is not a directory one can create in (tried with a probe directory,
removed at once); a parent still to be created is created only when the run starts.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from hil.host.recording.hdf5 import Hdf5Recorder
from hil.host.recording.mf4 import Mf4Recorder

#: recorder class by file suffix (lower case) of ``--out``
RECORDERS: dict[str, type] = {".h5": Hdf5Recorder, ".hdf5": Hdf5Recorder, ".mf4": Mf4Recorder}


def recorder_for(path: Path) -> type:
    """The recorder class of an ``--out`` path; ValueError naming the suffixes allowed."""
    try:
        return RECORDERS[Path(path).suffix.lower()]
    except KeyError:
        raise ValueError(f"expected a {', '.join(sorted(RECORDERS))} file, got {path}") from None


def open_recorder(path: Path, units: Mapping[str, str], attrs: Mapping[str, Any], *,
                  descriptions: Mapping[str, str] | None = None,
                  gate: Callable[[], None] | None = None) -> Any:
    """Open the recorder its suffix names (HDF5 or MF4), same interface either way
    (``gate``: the loop's quiet window, :class:`hil.host.quiet.QuietWindow`)."""
    return recorder_for(path)(path, units, attrs, descriptions=descriptions, gate=gate)


def output_path_problems(outputs: Mapping[str, Path | None], *, overwrite: bool = False
                         ) -> list[tuple[str, str]]:
    """``[(option, message)]`` for every output path that cannot be used; creates nothing.

    Parameters
    ----------
    outputs : ``{option name: path or None}``, e.g. ``{"--out": ..., "--rerun": ...}``.
    overwrite : an existing file may be replaced.
    """
    problems: list[tuple[str, str]] = []
    seen: dict[Path, str] = {}
    for option, path in outputs.items():
        if path is None:
            continue
        path = Path(path)
        resolved = path.resolve()
        if resolved in seen:
            problems.append((option, f"{path} is also the {seen[resolved]} file; give each "
                                     f"output its own path"))
            continue
        seen[resolved] = option
        problem = _path_problem(path, overwrite)
        if problem:
            problems.append((option, problem))
    return problems


def _path_problem(path: Path, overwrite: bool) -> str:
    if path.is_dir():
        return f"{path} is an existing directory; expected a file path"
    if path.exists() and not overwrite:
        return f"{path} exists; pass --overwrite to replace it, or choose another path"
    parent = path.resolve().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot create {path}: {parent} is a file, not a directory"
    return _probe(parent, path)


def _probe(directory: Path, path: Path) -> str:
    """Can a directory (hence a file) be made in ``directory``? Tried, then removed at once:
    access() says yes to root on /proc or a read-only mount."""
    probe = directory / f".hil-probe-{os.getpid()}-{id(path)}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as err:
        return f"cannot create {path}: {directory} is not writable ({err.strerror})"
    return ""
