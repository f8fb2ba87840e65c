"""Versioned ROM artifacts: one ``.npz`` (no pickle) holding packed array, fitted state, metadata.

Layout of the file (``numpy.savez``, ``allow_pickle=False`` on load):

* ``__metadata__``: UTF-8 JSON (uint8 array) with ``format_version``, ``method``, ``brake``,
  ``input_names``, ``input_units``, ``output_name``, ``output_unit``, ``bounds``, ``design_hash``,
  ``metrics``, ``params`` (the estimator's ``get_params()``), ``package_versions``, ``created``
  (UTC, ISO 8601), ``state_keys`` and ``checksums`` (sha256 of every stored array);
* ``packed``: the evaluator array (:mod:`models.rom.evaluator`);
* ``state/<attr>``: every fitted attribute (``coef_``, ``W1_``, ...) as an array.

Every failure to read or match a file raises :class:`models.errors.ArtifactError` naming the file,
what was expected and what was found.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import json
import os
import platform
import zipfile
from dataclasses import dataclass, field
from importlib import metadata as _metadata
from pathlib import Path
from typing import Any

import numpy as np

from models._typing import FloatArray
from models.errors import ArtifactError
from models.rom.evaluator import KIND_NAMES, NARX_KIND_NAMES, check_narx_packed, check_packed
from models.rom.pce import check_fitted

#: bump when the file layout changes; load_rom refuses any other version
FORMAT_VERSION = 1
BRAKES = ("front", "rear")
#: method name -> (module, class); imported lazily
METHODS = {
    "pce": ("models.rom.pce", "PolynomialChaos"),
    "ffnn": ("models.rom.ffnn", "BayesianFFNN"),
    "narx-pce": ("models.rom.narx", "NarxPCE"),
    "narx-ffnn": ("models.rom.narx", "NarxFFNN"),
}
INPUT_NAMES = {"front": ["F_br_fw", "w_fw"], "rear": ["F_br_rw", "w_rw"]}
OUTPUT_NAMES = {"front": "tau_fw", "rear": "tau_rw"}
INPUT_UNITS = ["N", "rad/s"]
OUTPUT_UNIT = "N m"
_PACKAGES = ("numpy", "scipy", "numba", "scikit-learn", "torch", "chaospy", "rths-motorcycle")


@dataclass(frozen=True)
class RomArtifact:
    """A loaded ROM.

    Attributes
    ----------
    method : str
        ``"pce"`` or ``"ffnn"``.
    brake : str
        ``"front"`` or ``"rear"``.
    packed : ndarray, shape (n_packed,)
        Evaluator array for :func:`models.rom.evaluator.evaluate_packed`.
    estimator : PolynomialChaos or BayesianFFNN
        Fitted estimator rebuilt from the stored state (``predict``, ``sobol_*_``, ...).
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


def _method_of(estimator: object) -> str:
    for name, (module, cls) in METHODS.items():
        if type(estimator).__module__ == module and type(estimator).__name__ == cls:
            return name
    raise ValueError(
        f"save_rom: unknown estimator type {type(estimator).__name__!r}; "
        f"expected one of {sorted(c for _, c in METHODS.values())}"
    )


def _check_any_packed(packed: np.ndarray) -> FloatArray:
    """A static (PCE/FFNN) or dynamic (NARX) packed array, validated by its own checker."""
    arr = np.asarray(packed, dtype=np.float64)
    if arr.ndim == 1 and arr.size and int(arr[0]) in NARX_KIND_NAMES:
        return check_narx_packed(arr)
    return check_packed(arr)


def _sha256(arr: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest()


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in _PACKAGES:
        try:
            out[pkg] = _metadata.version(pkg)
        except _metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return value


def save_rom(
    path: str | os.PathLike[str],
    estimator: Any,
    *,
    brake: str,
    design_hash: str,
    metrics: dict[str, float],
) -> Path:
    """Write a fitted PCE or FFNN brake ROM to ``path`` (atomically: temp file + rename).

    Parameters
    ----------
    path : path-like
        Target file (any suffix; ``.npz`` suggested).
    estimator : PolynomialChaos or BayesianFFNN
        Fitted, 2 inputs (force [N], omega [rad/s]).
    brake : {"front", "rear"}
    design_hash : str
        :func:`models.rom.design.design_hash` of the design it was fitted on.
    metrics : dict of str to scalar
        E.g. ``{"test_nrmse_pct": ..., "fit_s": ...}`` (NRMSE as
        :func:`models.rom.metrics.nrmse_pct`); JSON scalars only.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        Unknown estimator type or brake, non-numeric metrics.
    RomNotFittedError
        Unfitted estimator.
    """
    method = _method_of(estimator)
    if brake not in BRAKES:
        raise ValueError(f"save_rom: unknown brake {brake!r}; expected one of {list(BRAKES)}")
    check_fitted(estimator)
    metrics_json = {str(k): _jsonable(v) for k, v in metrics.items()}
    bad = sorted(
        k for k, v in metrics_json.items()
        if not (v is None or isinstance(v, (str, int, float, bool)))
    )
    if bad:
        raise ValueError(
            f"save_rom: metrics must map str to scalars (float, int, str, bool, None); "
            f"got non-scalar values for {bad}"
        )
    packed = _check_any_packed(estimator.to_packed())
    arrays: dict[str, np.ndarray] = {"packed": packed}
    for key, value in vars(estimator).items():
        if key.endswith("_") and not key.startswith("_"):
            arr = np.asarray(value)
            if arr.dtype.kind not in "fiub":
                raise ValueError(f"save_rom: fitted attribute {key} is not numeric ({arr.dtype})")
            arrays[f"state/{key}"] = arr
    meta = {
        "format_version": FORMAT_VERSION,
        "method": method,
        "brake": brake,
        "input_names": INPUT_NAMES[brake],
        "input_units": INPUT_UNITS,
        "output_name": OUTPUT_NAMES[brake],
        "output_unit": OUTPUT_UNIT,
        "bounds": packed[3:7].reshape(2, 2).tolist(),
        "design_hash": str(design_hash),
        "metrics": metrics_json,
        "params": _jsonable(estimator.get_params(deep=False)),
        "package_versions": _versions(),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "state_keys": sorted(k.removeprefix("state/") for k in arrays if k.startswith("state/")),
        "checksums": {k: _sha256(v) for k, v in arrays.items()},
    }
    blob = json.dumps(meta, sort_keys=True, allow_nan=True).encode("utf-8")
    arrays["__metadata__"] = np.frombuffer(blob, dtype=np.uint8)
    target = Path(path)
    tmp = target.with_name(target.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]
    os.replace(tmp, target)
    return target


def _expect(path: Path, what: str, expected: object, found: object) -> None:
    if expected is not None and expected != found:
        raise ArtifactError(f"ROM file {path}: expected {what} {expected!r}, found {found!r}")


def load_rom(
    path: str | os.PathLike[str],
    *,
    expect_brake: str | None = None,
    expect_method: str | None = None,
    expect_design_hash: str | None = None,
) -> RomArtifact:
    """Read and verify a ROM file written by :func:`save_rom`.

    Parameters
    ----------
    path : path-like
    expect_brake, expect_method, expect_design_hash : str or None
        When given, the file must match them.

    Returns
    -------
    RomArtifact

    Raises
    ------
    ArtifactError
        Missing, unreadable, truncated or corrupt file, wrong ``format_version``, checksum
        mismatch, or a brake / method / design hash other than expected. The message names the
        file, what was expected and what was found.
    """
    p = Path(path)
    if not p.is_file():
        raise ArtifactError(f"ROM file {p}: expected an existing file, found nothing")
    try:
        raw = p.read_bytes()
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as err:
        raise ArtifactError(
            f"ROM file {p}: expected a readable .npz ROM artifact, found a corrupt or truncated "
            f"file ({type(err).__name__}: {err})"
        ) from err
    if "__metadata__" not in arrays:
        raise ArtifactError(
            f"ROM file {p}: expected a '__metadata__' entry, found {sorted(arrays)}"
        )
    try:
        meta = json.loads(arrays.pop("__metadata__").tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ArtifactError(
            f"ROM file {p}: expected JSON metadata, found unparsable bytes"
        ) from err
    if not isinstance(meta, dict):
        raise ArtifactError(f"ROM file {p}: expected a JSON object as metadata, found {type(meta)}")
    _expect(p, "format_version", FORMAT_VERSION, meta.get("format_version"))
    missing = [
        k for k in ("method", "brake", "design_hash", "params", "state_keys", "checksums")
        if k not in meta
    ]
    if missing:
        raise ArtifactError(f"ROM file {p}: expected metadata keys {missing}, found them missing")
    _expect(p, "brake", expect_brake, meta["brake"])
    _expect(p, "method", expect_method, meta["method"])
    _expect(p, "design hash", expect_design_hash, meta["design_hash"])
    if meta["method"] not in METHODS:
        raise ArtifactError(
            f"ROM file {p}: expected method in {sorted(METHODS)}, found {meta['method']!r}"
        )
    expected_keys = {"packed", *(f"state/{k}" for k in meta["state_keys"])}
    if set(arrays) != expected_keys:
        raise ArtifactError(
            f"ROM file {p}: expected arrays {sorted(expected_keys)}, found {sorted(arrays)}"
        )
    for key, arr in arrays.items():
        _expect(p, f"sha256 of '{key}'", meta["checksums"].get(key), _sha256(arr))
    try:
        packed = _check_any_packed(arrays["packed"])
    except ValueError as err:
        raise ArtifactError(f"ROM file {p}: invalid packed array: {err}") from err
    _expect(p, "packed kind", meta["method"], {**KIND_NAMES, **NARX_KIND_NAMES}[int(packed[0])])
    estimator = _rebuild(p, meta, arrays)
    packed.setflags(write=False)
    return RomArtifact(
        method=meta["method"],
        brake=meta["brake"],
        packed=packed,
        estimator=estimator,
        metadata=meta,
        path=p,
    )


def _rebuild(p: Path, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
    import importlib  # noqa: PLC0415

    module, cls_name = METHODS[meta["method"]]
    cls = getattr(importlib.import_module(module), cls_name)
    params = dict(meta["params"])
    if "hidden_range" in params and isinstance(params["hidden_range"], list):
        params["hidden_range"] = tuple(params["hidden_range"])
    try:
        est = cls(**params)
    except TypeError as err:
        raise ArtifactError(
            f"ROM file {p}: expected parameters of {cls_name}, found {sorted(params)}"
        ) from err
    for key in meta["state_keys"]:
        arr = arrays[f"state/{key}"]
        value: Any = arr.item() if arr.ndim == 0 else arr
        setattr(est, key, value)
    return est
