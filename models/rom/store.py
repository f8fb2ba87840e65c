"""ROM artifacts: one ``.npz`` (no pickle) per ROM, the lock file of trusted ones, the cache layout.

Layout of a file (``numpy.savez``, ``allow_pickle=False`` on load):

* ``__metadata__``: UTF-8 JSON (uint8 array) with ``format_version``, ``method``, ``brake``,
  ``input_names``, ``input_units``, ``output_name``, ``output_unit``, ``bounds``, ``design_hash``,
  ``identity`` (:func:`models.rom.identity.artifact_identity`: training code, hyperparameters,
  design), ``metrics``, ``params`` (the estimator's ``get_params()``), ``package_versions``,
  ``created`` (UTC, ISO 8601), ``state_keys`` and ``checksums`` (sha256 of every stored array);
* ``packed``: the evaluator array (:mod:`models.rom.evaluator`, :mod:`models.rom.narx_evaluator`);
* ``state/<attr>``: every fitted attribute (``coef_``, ``W1_``, ...) as an array.

The checksums inside a file only catch accidents: whoever edits a file can recompute them. What
protects the kernels is that a file is validated completely before use (sizes read from the zip
directory and the array headers before anything is decompressed, every packed field bounded,
the estimator rebuilt from its state must pack to exactly the stored array) and that only files
in the directory's lock (:data:`LOCK_NAME`, written when a ROM is saved, extended by
:func:`trust_rom`) are loaded.

The layout of a directory of ROMs (``--roms``) is :mod:`models.rom.layout`.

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
LOCK_VERSION = 1
INPUT_NAMES = {"front": ["F_br_fw", "w_fw"], "rear": ["F_br_rw", "w_rw"]}
OUTPUT_NAMES = {"front": "tau_fw", "rear": "tau_rw"}
INPUT_UNITS = ["N", "rad/s"]
OUTPUT_UNIT = "N m"
#: caps checked before anything is decompressed: file size, members, bytes per member and in all
MAX_FILE_BYTES = 64 * 2**20
MAX_MEMBERS = 64
MAX_MEMBER_BYTES = 16 * 2**20
MAX_TOTAL_BYTES = 64 * 2**20
_HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0,
                   (2, 0): np.lib.format.read_array_header_2_0}
_PACKAGES = ("numpy", "scipy", "numba", "scikit-learn", "torch", "chaospy", "rths-motorcycle")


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
# the lock
# ---------------------------------------------------------------------------------------------
def _file_sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read_lock(path: Path) -> dict[str, Any]:
    lock = lock_path(path)
    if not lock.is_file():
        return {}
    try:
        doc = json.loads(lock.read_text(encoding="utf-8"))
        entries = doc["artifacts"]
        if doc.get("lock_version") != LOCK_VERSION or not isinstance(entries, dict):
            raise ValueError(f"lock_version {doc.get('lock_version')!r}")
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ArtifactError(f"lock file {lock}: expected a ROM lock (version {LOCK_VERSION}), "
                            f"found an unreadable file ({err})") from err
    return entries


def _record(path: Path, data: bytes, source: str) -> None:
    entries = _read_lock(path)
    entries[path.name] = {"sha256": _file_sha256(data), "source": source}
    lock = lock_path(path)
    tmp = lock.with_name(lock.name + ".tmp")
    tmp.write_text(json.dumps({"lock_version": LOCK_VERSION, "artifacts": entries}, indent=1,
                              sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, lock)


def _check_locked(path: Path, data: bytes) -> None:
    entry = _read_lock(path).get(path.name)
    found = _file_sha256(data)
    if not isinstance(entry, dict) or entry.get("sha256") != found:
        what = "not in" if not isinstance(entry, dict) else "different from the file in"
        raise ArtifactError(
            f"ROM file {path}: expected an artifact built here or trusted, found one {what} "
            f"{lock_path(path)} (sha256 {found[:12]}); `hil rom trust {path}` trusts it, "
            f"--rebuild rebuilds it")


def trust_rom(path: str | os.PathLike[str]) -> RomArtifact:
    """Validate an artifact completely, then record its hash in the lock beside it.

    Raises
    ------
    ArtifactError
        The file is not a valid artifact (it is then not trusted).
    """
    artifact = load_rom(path, require_lock=False)
    _record(artifact.path, _read_capped(artifact.path), "trusted")
    return artifact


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


def _state_arrays(estimator: Any) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    for key, value in vars(estimator).items():
        if key.endswith("_") and not key.startswith("_"):
            arr = np.asarray(value)
            if arr.dtype.kind not in "fiub":
                raise ValueError(f"save_rom: fitted attribute {key} is not numeric ({arr.dtype})")
            arrays[f"state/{key}"] = arr
    return arrays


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
    packed = check_any_packed(estimator.to_packed())
    arrays: dict[str, np.ndarray] = {"packed": packed, **_state_arrays(estimator)}
    params = _jsonable(estimator.get_params(deep=False))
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
        "identity": artifact_identity(method, params, str(design_hash)),
        "metrics": metrics_json,
        "params": params,
        "package_versions": _versions(),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "state_keys": sorted(k.removeprefix("state/") for k in arrays if k.startswith("state/")),
        "checksums": {k: _sha256(v) for k, v in arrays.items()},
    }
    blob = json.dumps(meta, sort_keys=True, allow_nan=True).encode("utf-8")
    arrays["__metadata__"] = np.frombuffer(blob, dtype=np.uint8)
    target = Path(path)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # type: ignore[arg-type]
    data = buffer.getvalue()
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, target)
    _record(target, data, "built")
    return target


# ---------------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------------
def _expect(path: Path, what: str, expected: object, found: object) -> None:
    if expected is not None and expected != found:
        raise ArtifactError(f"ROM file {path}: expected {what} {expected!r}, found {found!r}")


def _read_capped(p: Path) -> bytes:
    if not p.is_file():
        raise ArtifactError(f"ROM file {p}: expected an existing regular file, found nothing")
    size = p.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ArtifactError(f"ROM file {p}: expected at most {MAX_FILE_BYTES} bytes, found "
                            f"{size}")
    with open(p, "rb") as fh:
        return fh.read(MAX_FILE_BYTES + 1)


def _check_sizes(p: Path, archive: zipfile.ZipFile) -> None:
    """Declared sizes of the zip members and of the arrays in them, before decompression."""
    members = archive.infolist()
    if len(members) > MAX_MEMBERS:
        raise ArtifactError(f"ROM file {p}: expected at most {MAX_MEMBERS} arrays, found "
                            f"{len(members)}")
    total = 0
    for info in members:
        total += info.file_size
        if info.file_size > MAX_MEMBER_BYTES or total > MAX_TOTAL_BYTES:
            raise ArtifactError(
                f"ROM file {p}: expected arrays of at most {MAX_MEMBER_BYTES} bytes each and "
                f"{MAX_TOTAL_BYTES} in all, found '{info.filename}' declaring {info.file_size} "
                f"bytes ({total} so far)")
        with archive.open(info) as fh:
            version = np.lib.format.read_magic(fh)
            if version not in _HEADER_READERS:
                raise ArtifactError(f"ROM file {p}: array '{info.filename}': expected .npy "
                                    f"format 1.0 or 2.0, found {version}")
            shape, _, dtype = _HEADER_READERS[version](fh)
        if dtype.hasobject or dtype.itemsize * int(np.prod(shape, dtype=np.float64)) > \
                info.file_size:
            raise ArtifactError(
                f"ROM file {p}: array '{info.filename}': expected its header {shape} "
                f"{dtype} to fit the {info.file_size} bytes stored, found more")


def _read_arrays(p: Path, raw: bytes) -> dict[str, np.ndarray]:
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            _check_sizes(p, archive)
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except ArtifactError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, TypeError,
            NotImplementedError, RuntimeError) as err:
        raise ArtifactError(
            f"ROM file {p}: expected a readable .npz ROM artifact, found a corrupt or truncated "
            f"file ({type(err).__name__}: {err})"
        ) from err


def _read_metadata(p: Path, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    if "__metadata__" not in arrays:
        raise ArtifactError(
            f"ROM file {p}: expected a '__metadata__' entry, found {sorted(arrays)}"
        )
    blob = arrays.pop("__metadata__")
    try:
        if blob.dtype != np.uint8 or blob.ndim != 1:
            raise ValueError(f"dtype {blob.dtype}, shape {blob.shape}")
        meta = json.loads(blob.tobytes().decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError) as err:
        raise ArtifactError(
            f"ROM file {p}: expected JSON metadata (uint8), found unparsable bytes ({err})"
        ) from err
    if not isinstance(meta, dict):
        raise ArtifactError(f"ROM file {p}: expected a JSON object as metadata, found "
                            f"{type(meta).__name__}")
    _expect(p, "format_version", FORMAT_VERSION, meta.get("format_version"))
    kinds = {"method": str, "brake": str, "design_hash": str, "params": dict,
             "state_keys": list, "checksums": dict, "identity": dict}
    wrong = [f"{k} ({t.__name__})" for k, t in kinds.items() if not isinstance(meta.get(k), t)]
    if wrong:
        raise ArtifactError(f"ROM file {p}: expected metadata keys {wrong}, found them missing "
                            f"or of another type")
    return meta


def _check_state_keys(p: Path, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    keys = meta["state_keys"]
    bad = [k for k in keys if not (isinstance(k, str) and k.isidentifier() and k.endswith("_")
                                   and not k.startswith("_"))]
    if bad:
        raise ArtifactError(f"ROM file {p}: expected fitted-attribute names (an identifier "
                            f"ending in '_', not starting with one) as state keys, found "
                            f"{[str(k)[:40] for k in bad[:5]]}")
    expected_keys = {"packed", *(f"state/{k}" for k in keys)}
    if set(arrays) != expected_keys:
        raise ArtifactError(
            f"ROM file {p}: expected arrays {sorted(expected_keys)}, found {sorted(arrays)}"
        )
    for key, arr in arrays.items():
        if arr.dtype.kind not in "fiub":
            raise ArtifactError(f"ROM file {p}: array '{key}': expected a real numeric dtype, "
                                f"found {arr.dtype}")
        _expect(p, f"sha256 of '{key}'", meta["checksums"].get(key), _sha256(arr))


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
    p = Path(path)
    raw = _read_capped(p)
    if require_lock:
        _check_locked(p, raw)
    arrays = _read_arrays(p, raw)
    meta = _read_metadata(p, arrays)
    _expect(p, "brake", expect_brake, meta["brake"])
    _expect(p, "method", expect_method, meta["method"])
    _expect(p, "design hash", expect_design_hash, meta["design_hash"])
    if meta["method"] not in METHODS or meta["brake"] not in BRAKES:
        raise ArtifactError(f"ROM file {p}: expected method in {sorted(METHODS)} and brake in "
                            f"{list(BRAKES)}, found {meta['method']!r}, {meta['brake']!r}")
    found_code = meta["identity"].get("code_sha256")
    if expect_code_hash is not None and found_code != expect_code_hash:
        raise ArtifactError(
            f"ROM file {p}: expected an artifact of the current training code (code sha256 "
            f"{expect_code_hash[:12]}), found one made by other code ({str(found_code)[:12]})")
    _check_state_keys(p, meta, arrays)
    try:
        packed = check_any_packed(arrays["packed"])
    except ValueError as err:
        raise ArtifactError(f"ROM file {p}: invalid packed array: {err}") from err
    _expect(p, "packed kind", meta["method"], {**KIND_NAMES, **NARX_KIND_NAMES}[int(packed[0])])
    if packed[12 if int(packed[0]) in NARX_KIND_NAMES else 14] != 1.0:
        raise ArtifactError(f"ROM file {p}: expected output limits in the packed array, found "
                            f"none")
    estimator = _rebuild(p, meta, arrays, packed)
    packed.setflags(write=False)
    return RomArtifact(method=meta["method"], brake=meta["brake"], packed=packed,
                       estimator=estimator, metadata=meta, path=p)


def _rebuild(p: Path, meta: dict[str, Any], arrays: dict[str, np.ndarray],
             packed: FloatArray) -> Any:
    """The estimator from its parameters and state; it must pack to exactly ``packed``."""
    import importlib  # noqa: PLC0415

    module, cls_name = METHODS[meta["method"]]
    cls = getattr(importlib.import_module(module), cls_name)
    params = dict(meta["params"])
    if isinstance(params.get("hidden_range"), list):
        params["hidden_range"] = tuple(params["hidden_range"])
    try:
        with np.errstate(all="ignore"):  # nonsense values may overflow before refusal
            est = cls(**params)
            for key in meta["state_keys"]:
                arr = arrays[f"state/{key}"]
                setattr(est, key, arr.item() if arr.ndim == 0 else arr)
            repacked = np.asarray(est.to_packed(), dtype=np.float64)
            corners = np.array([[packed[3], packed[5]], [packed[4], packed[6]]])
            np.asarray(est.predict(corners), dtype=np.float64)  # the Python side must work too
    except Exception as err:  # an untrusted state: whatever it breaks is the file's fault
        raise ArtifactError(
            f"ROM file {p}: expected parameters and state of a fitted {cls_name}, found ones "
            f"that do not rebuild it ({type(err).__name__}: {str(err)[:200]})") from err
    if repacked.shape != packed.shape or not np.array_equal(repacked, packed):
        raise ArtifactError(f"ROM file {p}: expected the fitted state to pack to the stored "
                            f"evaluator array, found a state that packs to another")
    return est
