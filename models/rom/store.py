"""ROM artifacts: one ``.npz`` (no pickle) per ROM, the lock file of trusted ones, the cache layout.

Layout of a file (``numpy.savez``, ``allow_pickle=False`` on load):

* ``__metadata__``: UTF-8 JSON (uint8 array) with ``format_version``, ``method``, ``brake``,
  ``input_names``, ``input_units``, ``output_name``, ``output_unit``, ``bounds``, ``design_hash``,
  ``identity`` (:func:`models.rom.identity.artifact_identity`: training code, hyperparameters,
  design), ``metrics``, ``params`` (the estimator's ``get_params()``), ``package_versions``,
  ``created`` (UTC, ISO 8601), ``state_keys`` and ``checksums`` (sha256 of every stored array);
* ``packed``: the evaluator array (:mod:`models.rom.evaluator`, :mod:`models.rom.narx_evaluator`);
* ``state/<attr>``: every fitted attribute (``coef_``, ``W1_``, ...) as an array.

The container, the size caps, the checksums and the lock are :mod:`models.rom.archive`: a file
is validated completely before use (sizes read from the zip directory and the array headers
before anything is decompressed, every packed field bounded, the estimator rebuilt from its
state must pack to exactly the stored array) and only files in the directory's lock
(:data:`LOCK_NAME`, written when a ROM is saved, extended by :func:`trust_rom`) are loaded.

The layout of a directory of ROMs (``--roms``) is :mod:`models.rom.layout`.

Every failure to read or match a file raises :class:`models.errors.ArtifactError` naming the file,
what was expected and what was found.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from models._typing import FloatArray
from models.errors import ArtifactError
from models.rom.archive import (
    BASE_PACKAGES,
    check_state,
    expect,
    jsonable,
    load_file,
    parse_metadata,
    read_arrays,
    rebuild_estimator,
    state_arrays,
    trust_file,
    write_artifact,
)
from models.rom.configs import BRAKES, METHODS
from models.rom.evaluator import KIND_NAMES, check_packed
from models.rom.identity import artifact_identity
from models.rom.layout import (  # noqa: F401  (re-exported: the store's view of the layout)
    LOCK_NAME,
    artifact_path,
    cached_design_points,
    convergence_path,
    designs_dir,
    lock_path,
)
from models.rom.narx_evaluator import NARX_KIND_NAMES, check_narx_packed
from models.rom.validation import check_fitted

#: bump when the file layout changes; load_rom refuses any other version
FORMAT_VERSION = 2
INPUT_NAMES = {"front": ["F_br_fw", "w_fw"], "rear": ["F_br_rw", "w_rw"]}
OUTPUT_NAMES = {"front": "tau_fw", "rear": "tau_rw"}
INPUT_UNITS = ["N", "rad/s"]
OUTPUT_UNIT = "N m"
#: metadata keys a brake ROM must have, and their types
_KINDS = {"method": str, "brake": str, "design_hash": str, "identity": dict}


@dataclass(frozen=True)
class RomArtifact:
    """A loaded ROM.

    Attributes
    ----------
    method : str
        A name of :data:`models.rom.configs.METHODS`.
    brake : str
        ``"front"`` or ``"rear"``.
    packed : ndarray, shape (n_packed,)
        Evaluator array (validated).
    estimator : PolynomialChaos, BayesianFFNN, NarxPCE or NarxFFNN
        Fitted estimator rebuilt from the stored state (``predict``, ...).
    metadata : dict
        The JSON metadata (see the module docstring).
    path : Path
    """

    method: str
    brake: str
    packed: FloatArray
    estimator: Any
    metadata: dict[str, Any] = field(repr=False)
    path: Path


# ---------------------------------------------------------------------------------------------
# saving
# ---------------------------------------------------------------------------------------------
def _method_of(estimator: object) -> str:
    for name, (module, cls) in METHODS.items():
        if type(estimator).__module__ == module and type(estimator).__name__ == cls:
            return name
    raise ValueError(
        f"save_rom: unknown estimator type {type(estimator).__name__!r}; "
        f"expected one of {sorted(c for _, c in METHODS.values())}"
    )


def check_any_packed(packed: np.ndarray) -> FloatArray:
    """A static (PCE/FFNN) or dynamic (NARX) packed array, validated by its own checker."""
    arr = np.asarray(packed)
    if arr.ndim == 1 and arr.size and arr.dtype.kind in "fiu" and arr[0] in NARX_KIND_NAMES:
        return check_narx_packed(arr)
    return check_packed(arr)


def _scalar_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    metrics_json = {str(k): jsonable(v) for k, v in metrics.items()}
    bad = sorted(
        k for k, v in metrics_json.items()
        if not (v is None or isinstance(v, (str, int, float, bool)))
    )
    if bad:
        raise ValueError(
            f"save_rom: metrics must map str to scalars (float, int, str, bool, None); "
            f"got non-scalar values for {bad}"
        )
    return metrics_json


def save_rom(
    path: str | os.PathLike[str],
    estimator: Any,
    *,
    brake: str,
    design_hash: str,
    metrics: dict[str, Any],
) -> Path:
    """Write a fitted brake ROM to ``path`` (atomically) and record it in the lock beside it.

    Parameters
    ----------
    path : path-like
        Target file (any suffix; ``.rom.npz`` by :func:`artifact_path`).
    estimator : PolynomialChaos, BayesianFFNN, NarxPCE or NarxFFNN
        Fitted, 2 inputs (force [N], omega [rad/s]).
    brake : {"front", "rear"}
    design_hash : str
        Hash of the design it was fitted on (part of its identity).
    metrics : dict of str to scalar
        E.g. ``{"test_nrmse_pct": ..., "fit_s": ...}``; JSON scalars only.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        Unknown estimator type or brake, non-numeric metrics.
    models.rom.validation.RomNotFittedError
        Unfitted estimator.
    """
    method = _method_of(estimator)
    if brake not in BRAKES:
        raise ValueError(f"save_rom: unknown brake {brake!r}; expected one of {list(BRAKES)}")
    check_fitted(estimator)
    metrics_json = _scalar_metrics(metrics)
    packed = check_any_packed(estimator.to_packed())
    arrays: dict[str, np.ndarray] = {"packed": packed, **state_arrays(estimator, "save_rom")}
    params = jsonable(estimator.get_params(deep=False))
    meta = {
        "format_version": FORMAT_VERSION, "method": method, "brake": brake,
        "input_names": INPUT_NAMES[brake], "input_units": INPUT_UNITS,
        "output_name": OUTPUT_NAMES[brake], "output_unit": OUTPUT_UNIT,
        "bounds": packed[3:7].reshape(2, 2).tolist(), "design_hash": str(design_hash),
        "identity": artifact_identity(method, params, str(design_hash)),
        "metrics": metrics_json, "params": params,
    }
    return write_artifact(path, arrays, meta, BASE_PACKAGES)


# ---------------------------------------------------------------------------------------------
# loading and trusting
# ---------------------------------------------------------------------------------------------
def load_rom(
    path: str | os.PathLike[str],
    *,
    expect_brake: str | None = None,
    expect_method: str | None = None,
    expect_design_hash: str | None = None,
    expect_code_hash: str | None = None,
    require_lock: bool = True,
) -> RomArtifact:
    """Read and validate a ROM file written by :func:`save_rom`.

    Parameters
    ----------
    path : path-like
    expect_brake, expect_method, expect_design_hash : str or None
        When given, the file must match them.
    expect_code_hash : str or None
        When given, the file's identity must name this training code
        (:func:`models.rom.identity.training_code_hash` of its method).
    require_lock : bool, default True
        Refuse a file that is not recorded, with its current hash, in the lock beside it.

    Returns
    -------
    RomArtifact

    Raises
    ------
    ArtifactError
        Missing, oversized, unreadable, truncated or corrupt file, not in the lock, wrong
        ``format_version``, checksum mismatch, a packed field out of its range, a state that
        does not pack to the stored array, or a brake / method / design / code other than
        expected. The message names the file, what was expected and what was found.
    """
    return load_file(path, partial(_validated, expect_brake=expect_brake,
                                   expect_method=expect_method,
                                   expect_design_hash=expect_design_hash,
                                   expect_code_hash=expect_code_hash), require_lock)


def trust_rom(path: str | os.PathLike[str]) -> RomArtifact:
    """Validate an artifact completely, then record its hash in the lock beside it.

    Raises
    ------
    ArtifactError
        The file is not a valid artifact (it is then not trusted).
    """
    return trust_file(path, _validated)


def _validated(p: Path, raw: bytes, *, expect_brake: str | None = None,
               expect_method: str | None = None, expect_design_hash: str | None = None,
               expect_code_hash: str | None = None) -> RomArtifact:
    """The artifact in the bytes ``raw`` of ``p``, validated completely (:func:`load_rom`)."""
    arrays = read_arrays(p, raw)
    meta = parse_metadata(p, arrays, exact={"format_version": FORMAT_VERSION}, kinds=_KINDS)
    expect(p, "brake", expect_brake, meta["brake"])
    expect(p, "method", expect_method, meta["method"])
    expect(p, "design hash", expect_design_hash, meta["design_hash"])
    if meta["method"] not in METHODS or meta["brake"] not in BRAKES:
        raise ArtifactError(f"ROM file {p}: expected method in {sorted(METHODS)} and brake in "
                            f"{list(BRAKES)}, found {meta['method']!r}, {meta['brake']!r}")
    found_code = meta["identity"].get("code_sha256")
    if expect_code_hash is not None and found_code != expect_code_hash:
        raise ArtifactError(
            f"ROM file {p}: expected an artifact of the current training code (code sha256 "
            f"{expect_code_hash[:12]}), found one made by other code ({str(found_code)[:12]})")
    check_state(p, meta, arrays, packed=True)
    packed = _checked_packed(p, meta["method"], arrays["packed"])
    corners = np.array([[packed[3], packed[5]], [packed[4], packed[6]]])
    estimator = rebuild_estimator(p, METHODS[meta["method"]], meta, arrays, corners, packed)
    packed.setflags(write=False)
    return RomArtifact(method=meta["method"], brake=meta["brake"], packed=packed,
                       estimator=estimator, metadata=meta, path=p)


def _checked_packed(p: Path, method: str, stored: np.ndarray) -> FloatArray:
    """The stored evaluator array: valid, of ``method``'s kind, with output limits."""
    try:
        packed = check_any_packed(stored)
    except ValueError as err:
        raise ArtifactError(f"ROM file {p}: invalid packed array: {err}") from err
    expect(p, "packed kind", method, {**KIND_NAMES, **NARX_KIND_NAMES}[int(packed[0])])
    if packed[12 if int(packed[0]) in NARX_KIND_NAMES else 14] != 1.0:
        raise ArtifactError(f"ROM file {p}: expected output limits in the packed array, found "
                            f"none")
    return packed
