"""Black-box ROM artifacts: a ROM built from any model (FMU, Python callable), one ``.npz``.

The container is the brake ROMs' (:mod:`models.rom.archive`), with the same guarantees: no
pickle, sizes capped before anything is decompressed, a SHA-256 of every array, and a file
loads only when the lock beside it records it (written on save, extended by
:func:`trust_blackbox_rom`, ``hil rom trust FILE``) and it validates completely: the packed
evaluator array field by field (:func:`models.rom.evaluator.check_packed`,
:func:`models.rom.blackbox_narx.check_blackbox_narx_packed`), its input box the metadata's, and
the estimator rebuilt from its state packing to exactly it. Neither the compiled kernels nor
the C exporter (:mod:`hil.offline.rom_fmu`) index with a field these checks did not bound.

The metadata says what the ROM replaces without reading anything but the model's interface:

* ``format`` ``"blackbox-rom"``, ``format_version``, ``method``;
* ``source``: the model's identity (FMU file name, GUID, SHA-256, variables; or the Python
  callable and the SHA-256 of its module);
* ``inputs``: ``[{"name", "lo", "hi"}]`` in the ROM's column order (the box), ``output``;
* ``dead_zone``: the output floor and the input dead zone found in the design data;
* ``design``, ``metrics``, ``params`` (the estimator's ``get_params()``), ``package_versions``,
  ``created``, ``state_keys``, ``checksums``.

A 2-input static ROM and every dynamic ROM also store ``packed``, the evaluator array of
:mod:`models.rom.evaluator` or :mod:`models.rom.blackbox_narx`, so they run on the host and
export as FMUs.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from models._typing import FloatArray
from models.errors import ArtifactError
from models.rom.archive import (
    BASE_PACKAGES,
    check_state,
    jsonable,
    load_file,
    parse_metadata,
    read_arrays,
    read_metadata,
    rebuild_estimator,
    state_arrays,
    trust_file,
    write_artifact,
)

FORMAT = "blackbox-rom"
FORMAT_VERSION = 1
#: method -> (module, class) of the estimator; imported lazily
ESTIMATORS = {
    "pce": ("models.rom.pce", "PolynomialChaos"),
    "ffnn": ("models.rom.ffnn", "BayesianFFNN"),
    "narx-pce": ("models.rom.blackbox_narx", "BlackBoxNarxPCE"),
    "narx-ffnn": ("models.rom.blackbox_narx", "BlackBoxNarxFFNN"),
}
DYNAMIC_METHODS = ("narx-pce", "narx-ffnn")
_PACKAGES = (*BASE_PACKAGES, "fmpy")
#: metadata keys a black-box ROM must have, and their types
_KINDS = {"method": str, "source": dict, "inputs": list, "output": dict}

__all__ = ["DYNAMIC_METHODS", "ESTIMATORS", "FORMAT", "FORMAT_VERSION", "BlackBoxRom",
           "check_blackbox_packed", "is_blackbox_rom", "load_blackbox_rom", "read_metadata",
           "save_blackbox_rom", "trust_blackbox_rom"]


@dataclass(frozen=True)
class BlackBoxRom:
    """A loaded black-box ROM.

    Attributes
    ----------
    method : str
    estimator : fitted estimator (``predict``; PCE: ``sobol_first_``, ...)
    input_names : tuple of str
        In the ROM's column order.
    bounds : ndarray, shape (n_inputs, 2)
    output_name : str
    packed : ndarray or None
        Evaluator array (2-input static ROMs and NARX ROMs), validated and read-only.
    metadata : dict
    path : Path
    """

    method: str
    estimator: Any
    input_names: tuple[str, ...]
    bounds: FloatArray
    output_name: str
    packed: FloatArray | None
    metadata: dict[str, Any] = field(repr=False)
    path: Path


def check_blackbox_packed(method: str, packed: Any) -> FloatArray:
    """The evaluator array of a ``method`` ROM, validated by its kind's checker; returned
    contiguous.

    Raises
    ------
    ValueError
        Naming the field, what was expected and what was found (a kind of another method too).
    """
    # numba and sklearn load only where a packed array is checked, not where a file is sniffed
    from models.rom.blackbox_narx import (  # noqa: PLC0415
        BB_NARX_KIND_NAMES,
        check_blackbox_narx_packed,
    )
    from models.rom.evaluator import KIND_NAMES, check_packed  # noqa: PLC0415

    if method in DYNAMIC_METHODS:
        arr, names = check_blackbox_narx_packed(packed), BB_NARX_KIND_NAMES
    else:
        arr, names = check_packed(packed), KIND_NAMES
    if names[int(arr[0])] != method:
        raise ValueError(f"packed array: expected the kind of a {method} ROM, got one of a "
                         f"{names[int(arr[0])]} ROM")
    return arr


def save_blackbox_rom(path: str | os.PathLike[str], estimator: Any, *, method: str,
                      source: dict[str, Any], inputs: list[dict[str, Any]],
                      output: dict[str, Any], dead_zone: dict[str, Any],
                      design: dict[str, Any], metrics: dict[str, Any],
                      packed: FloatArray | None) -> Path:
    """Write a fitted black-box ROM atomically and record it in the lock beside it (module doc).

    Raises
    ------
    ValueError
        Unknown method, a fitted attribute that is not numeric, a dynamic ROM without
        ``packed``, or a ``packed`` that is invalid or not the estimator's own.
    """
    if method not in ESTIMATORS:
        raise ValueError(f"save_blackbox_rom: unknown method {method!r}; expected one of "
                         f"{sorted(ESTIMATORS)}")
    arrays = state_arrays(estimator, "save_blackbox_rom")
    if packed is not None:
        arr = check_blackbox_packed(method, packed)
        if not np.array_equal(arr, np.asarray(estimator.to_packed(), dtype=np.float64)):
            raise ValueError("save_blackbox_rom: packed: expected the estimator's own evaluator "
                             "array (to_packed()), got another")
        arrays = {"packed": arr, **arrays}
    elif method in DYNAMIC_METHODS:
        raise ValueError(f"save_blackbox_rom: a {method} ROM runs on its packed array; got "
                         f"packed=None")
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "method": method,
        "source": jsonable(source), "inputs": jsonable(inputs), "output": jsonable(output),
        "dead_zone": jsonable(dead_zone), "design": jsonable(design),
        "metrics": jsonable(metrics), "params": jsonable(estimator.get_params(deep=False)),
    }
    return write_artifact(path, arrays, meta, _PACKAGES)


def is_blackbox_rom(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` reads as a black-box ROM artifact (its metadata says so); it is
    validated, and checked against the lock, only when loaded."""
    try:
        return read_metadata(path).get("format") == FORMAT
    except ArtifactError:
        return False


def load_blackbox_rom(path: str | os.PathLike[str], *, expect_method: str | None = None,
                      require_lock: bool = True) -> BlackBoxRom:
    """Read and validate a black-box ROM completely (module docstring).

    Parameters
    ----------
    path : path-like
    expect_method : str or None
        When given, the file must be a ROM of this method.
    require_lock : bool, default True
        Refuse a file that is not recorded, with its current hash, in the lock beside it.

    Raises
    ------
    ArtifactError
        Missing, oversized, corrupt, not in the lock, another format or version, another
        method, a checksum mismatch, an invalid packed array, a state that does not rebuild or
        pack to it. The message names the file, what was expected and what was found.
    """
    return load_file(path, lambda p, raw: _validated(p, raw, expect_method), require_lock)


def trust_blackbox_rom(path: str | os.PathLike[str]) -> BlackBoxRom:
    """Validate a black-box artifact completely, then record its hash in the lock beside it.

    Raises
    ------
    ArtifactError
        The file is not a valid black-box artifact (it is then not trusted).
    """
    return trust_file(path, lambda p, raw: _validated(p, raw, None))


def _validated(p: Path, raw: bytes, expect_method: str | None) -> BlackBoxRom:
    """The black-box ROM in the bytes ``raw`` of ``p``, validated completely."""
    arrays = read_arrays(p, raw)
    meta = parse_metadata(p, arrays, exact={"format": FORMAT, "format_version": FORMAT_VERSION},
                          kinds=_KINDS)
    method = meta["method"]
    if method not in ESTIMATORS or (expect_method is not None and method != expect_method):
        want = expect_method or sorted(ESTIMATORS)
        raise ArtifactError(f"ROM file {p}: expected method {want!r}, found {method!r}")
    check_state(p, meta, arrays,
                packed=method in DYNAMIC_METHODS or "packed" in meta["checksums"])
    names, bounds, output = _interface(p, meta)
    packed = _checked_packed(p, method, arrays.get("packed"), bounds)
    est = rebuild_estimator(p, ESTIMATORS[method], meta, arrays, np.ascontiguousarray(bounds.T),
                            packed)
    if packed is not None:
        packed.setflags(write=False)
    return BlackBoxRom(method=method, estimator=est, input_names=names, bounds=bounds,
                       output_name=output, packed=packed, metadata=meta, path=p)


def _finite_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) \
        and math.isfinite(value)


def _interface(p: Path, meta: dict[str, Any]) -> tuple[tuple[str, ...], FloatArray, str]:
    """Input names, box (n, 2) and output name from the metadata: distinct names, lo < hi."""
    inputs = meta["inputs"]
    valid = bool(inputs) and all(
        isinstance(i, dict) and isinstance(i.get("name"), str) and _finite_number(i.get("lo"))
        and _finite_number(i.get("hi")) and i["lo"] < i["hi"] for i in inputs)
    names = tuple(i["name"] for i in inputs) if valid else ()
    if not valid or len(set(names)) != len(names):
        raise ArtifactError(f"ROM file {p}: expected inputs [{{name, lo, hi}}] with distinct "
                            f"names and finite lo < hi, found {str(inputs)[:200]}")
    output = meta["output"].get("name")
    if not isinstance(output, str):
        raise ArtifactError(f"ROM file {p}: expected an output name (str), found {output!r}")
    bounds = np.array([[i["lo"], i["hi"]] for i in inputs], dtype=np.float64)
    return names, bounds, output


def _checked_packed(p: Path, method: str, stored: np.ndarray | None,
                    bounds: FloatArray) -> FloatArray | None:
    """The stored evaluator array, valid for ``method``, its input box the metadata's."""
    if stored is None:
        return None
    try:
        packed = check_blackbox_packed(method, stored)
    except ValueError as err:
        raise ArtifactError(f"ROM file {p}: invalid packed array: {err}") from err
    if method in DYNAMIC_METHODS:
        from models.rom.blackbox_narx import BB_HEADER  # noqa: PLC0415  (loaded above)

        box = packed[BB_HEADER:BB_HEADER + 2 * int(packed[2])]
    else:
        box = packed[3:7]
    if box.size != bounds.size or not np.array_equal(box, bounds.ravel()):
        raise ArtifactError(f"ROM file {p}: expected the packed array's input box to be the "
                            f"metadata's {bounds.tolist()}, found {box.tolist()}")
    return packed
