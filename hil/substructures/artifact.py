"""Black-box ROM artifacts: a ROM built from any model (FMU, Python callable), one ``.npz``.

Same layout discipline as the brake ROMs (:mod:`models.rom.store`): no pickle, a UTF-8 JSON
``__metadata__`` entry, the fitted attributes under ``state/<attr>`` and a SHA-256 of every array.
The metadata says what the ROM replaces without reading anything but the model's interface:

* ``format`` ``"blackbox-rom"``, ``format_version``, ``method``;
* ``source``: the model's identity (FMU file name, GUID, SHA-256, variables; or the Python
  callable and the SHA-256 of its module);
* ``inputs``: ``[{"name", "lo", "hi"}]`` in the ROM's column order (the box), ``output``;
* ``dead_zone``: the output floor and the input dead zone found in the design data;
* ``design``, ``metrics``, ``params`` (the estimator's ``get_params()``), ``package_versions``,
  ``created``, ``state_keys``, ``checksums``.

A 2-input static ROM also stores ``packed``, the evaluator array of
:mod:`models.rom.evaluator`, so it can run as a brake on the host.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib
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

FORMAT = "blackbox-rom"
FORMAT_VERSION = 1
#: method -> (module, class) of the estimator; imported lazily
ESTIMATORS = {
    "pce": ("models.rom.pce", "PolynomialChaos"),
    "ffnn": ("models.rom.ffnn", "BayesianFFNN"),
    "narx-pce": ("models.rom.blackbox_narx", "BlackBoxNarxPCE"),
    "narx-ffnn": ("models.rom.blackbox_narx", "BlackBoxNarxFFNN"),
}
_PACKAGES = ("numpy", "scipy", "numba", "scikit-learn", "torch", "fmpy", "rths-motorcycle")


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
        Evaluator array (2-input static ROMs and NARX ROMs).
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


def _sha256(arr: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest()


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.floating | np.integer):
        return value.item()
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    return value


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in _PACKAGES:
        try:
            out[pkg] = _metadata.version(pkg)
        except _metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def save_blackbox_rom(path: str | os.PathLike[str], estimator: Any, *, method: str,
                      source: dict[str, Any], inputs: list[dict[str, Any]],
                      output: dict[str, Any], dead_zone: dict[str, Any],
                      design: dict[str, Any], metrics: dict[str, Any],
                      packed: FloatArray | None) -> Path:
    """Write a fitted black-box ROM atomically (temp file + rename); see the module doc."""
    if method not in ESTIMATORS:
        raise ValueError(f"save_blackbox_rom: unknown method {method!r}; expected one of "
                         f"{sorted(ESTIMATORS)}")
    arrays: dict[str, np.ndarray] = {}
    if packed is not None:
        arrays["packed"] = np.ascontiguousarray(packed, dtype=np.float64)
    for key, value in vars(estimator).items():
        if key.endswith("_") and not key.startswith("_"):
            arr = np.asarray(value)
            if arr.dtype.kind not in "fiub":
                raise ValueError(f"save_blackbox_rom: fitted attribute {key} is not numeric")
            arrays[f"state/{key}"] = arr
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "method": method,
        "source": _jsonable(source), "inputs": _jsonable(inputs), "output": _jsonable(output),
        "dead_zone": _jsonable(dead_zone), "design": _jsonable(design),
        "metrics": _jsonable(metrics), "params": _jsonable(estimator.get_params(deep=False)),
        "package_versions": _versions(),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "state_keys": sorted(k.removeprefix("state/") for k in arrays if k.startswith("state/")),
        "checksums": {k: _sha256(v) for k, v in arrays.items()},
    }
    blob = json.dumps(meta, sort_keys=True, allow_nan=True).encode("utf-8")
    arrays["__metadata__"] = np.frombuffer(blob, dtype=np.uint8)
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]
    os.replace(tmp, target)
    return target


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The JSON metadata of any ROM ``.npz`` (brake or black-box); ArtifactError if none."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as npz:
            raw = npz["__metadata__"].tobytes()
        meta = json.loads(raw.decode("utf-8"))
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as err:
        raise ArtifactError(f"ROM file {p}: expected a readable .npz ROM artifact, found "
                            f"{type(err).__name__}: {err}") from err
    if not isinstance(meta, dict):
        raise ArtifactError(f"ROM file {p}: expected a JSON object as metadata")
    return meta


def is_blackbox_rom(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` is a readable black-box ROM artifact."""
    try:
        return read_metadata(path).get("format") == FORMAT
    except ArtifactError:
        return False


def load_blackbox_rom(path: str | os.PathLike[str], *,
                      expect_method: str | None = None) -> BlackBoxRom:
    """Read and verify a black-box ROM (format, version, checksums, packed array).

    Raises
    ------
    ArtifactError
        Naming the file, what was expected and what was found.
    """
    p = Path(path)
    if not p.is_file():
        raise ArtifactError(f"ROM file {p}: expected an existing file, found nothing")
    try:
        with np.load(io.BytesIO(p.read_bytes()), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        meta = json.loads(arrays.pop("__metadata__").tobytes().decode("utf-8"))
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as err:
        raise ArtifactError(f"ROM file {p}: expected a readable black-box ROM, found "
                            f"{type(err).__name__}: {err}") from err
    for what, want, found in (("format", FORMAT, meta.get("format")),
                              ("format_version", FORMAT_VERSION, meta.get("format_version"))):
        if want != found:
            raise ArtifactError(f"ROM file {p}: expected {what} {want!r}, found {found!r}")
    method = meta.get("method")
    if method not in ESTIMATORS or (expect_method is not None and method != expect_method):
        want_m = expect_method or sorted(ESTIMATORS)
        raise ArtifactError(f"ROM file {p}: expected method {want_m!r}, found {method!r}")
    expected = {f"state/{k}" for k in meta["state_keys"]} | (
        {"packed"} if "packed" in meta["checksums"] else set())
    if set(arrays) != expected:
        raise ArtifactError(f"ROM file {p}: expected arrays {sorted(expected)}, found "
                            f"{sorted(arrays)}")
    for key, arr in arrays.items():
        if meta["checksums"].get(key) != _sha256(arr):
            raise ArtifactError(f"ROM file {p}: expected sha256 {meta['checksums'].get(key)} "
                                f"of '{key}', found {_sha256(arr)}")
    module, cls_name = ESTIMATORS[method]
    params = dict(meta["params"])
    if isinstance(params.get("hidden_range"), list):
        params["hidden_range"] = tuple(params["hidden_range"])
    if isinstance(params.get("time_constants"), list):
        params["time_constants"] = tuple(params["time_constants"])
    est = getattr(importlib.import_module(module), cls_name)(**params)
    for key in meta["state_keys"]:
        arr = arrays[f"state/{key}"]
        setattr(est, key, arr.item() if arr.ndim == 0 else arr)
    packed = arrays.get("packed")
    if packed is not None:
        packed.setflags(write=False)
    inputs = meta["inputs"]
    return BlackBoxRom(method=method, estimator=est,
                       input_names=tuple(i["name"] for i in inputs),
                       bounds=np.array([[i["lo"], i["hi"]] for i in inputs], dtype=np.float64),
                       output_name=str(meta["output"]["name"]), packed=packed,
                       metadata=meta, path=p)
