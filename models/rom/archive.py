"""The container of every ROM artifact (one ``.npz``, no pickle) and the lock of trusted ones.

Brake ROMs (:mod:`models.rom.store`) and black-box ROMs (:mod:`hil.substructures.artifact`)
differ in their metadata and estimators, not in how a file is written, read or trusted, so that
lives here once:

* a file holds a UTF-8 JSON ``__metadata__`` entry (uint8 array), the fitted attributes of the
  estimator as ``state/<attr>`` and, for a ROM the kernels run, ``packed`` (the evaluator
  array); the metadata lists ``state_keys``, the ``checksums`` (sha256) of every array, the
  ``package_versions`` and the time it was ``created``;
* a file is written atomically (temp file + rename) and its sha256 recorded in the lock beside
  it (:data:`models.rom.layout.LOCK_NAME`);
* reading checks the file size, the member count and the sizes the zip directory and the
  ``.npy`` headers declare (:data:`MAX_FILE_BYTES` ...) before anything is decompressed, then
  the metadata, the state keys and every checksum; the estimator is rebuilt from its state and
  must pack to exactly the stored array (:func:`rebuild_estimator`).

The checksums inside a file only catch accidents: whoever edits a file can recompute them.
What protects the kernels is complete validation and the lock: only files built in the
directory or trusted there (:func:`trust_file`) load.

Every failure to read or match a file raises :class:`models.errors.ArtifactError` naming the
file, what was expected and what was found.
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
from collections.abc import Callable, Iterable, Mapping
from importlib import metadata as _metadata
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from models._typing import FloatArray
from models.errors import ArtifactError
from models.rom.layout import lock_path

T = TypeVar("T")

LOCK_VERSION = 1
#: caps checked before anything is decompressed: file size, members, bytes per member and in all
MAX_FILE_BYTES = 64 * 2**20
MAX_MEMBERS = 64
MAX_MEMBER_BYTES = 16 * 2**20
MAX_TOTAL_BYTES = 64 * 2**20
#: packages whose versions every artifact records
BASE_PACKAGES = ("numpy", "scipy", "numba", "scikit-learn", "torch", "chaospy",
                 "rths-motorcycle")
#: estimator parameters given as tuples, which JSON brings back as lists
TUPLE_PARAMS = ("hidden_range", "time_constants")
_HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0,
                   (2, 0): np.lib.format.read_array_header_2_0}


# ---------------------------------------------------------------------------------------------
# values
# ---------------------------------------------------------------------------------------------
def array_sha256(arr: np.ndarray) -> str:
    """sha256 of an array's bytes (C order): the checksum a file stores per array."""
    return hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest()


def file_sha256(data: bytes) -> str:
    """sha256 of a whole file: what the lock records."""
    return hashlib.sha256(data).hexdigest()


def package_versions(packages: Iterable[str]) -> dict[str, str]:
    """Python's version and each package's (``"not installed"`` when missing)."""
    out = {"python": platform.python_version()}
    for pkg in packages:
        try:
            out[pkg] = _metadata.version(pkg)
        except _metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def jsonable(value: Any) -> Any:
    """``value`` with numpy arrays and scalars, tuples and non-str keys turned into JSON types."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.floating | np.integer):
        return value.item()
    if isinstance(value, tuple | list):
        return [jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    return value


def state_arrays(estimator: Any, owner: str) -> dict[str, np.ndarray]:
    """Every fitted attribute (``coef_``, ``W1_``, ...) of ``estimator`` as ``state/<attr>``.

    Raises
    ------
    ValueError
        A fitted attribute that is not numeric (it could not be stored without pickle).
    """
    arrays: dict[str, np.ndarray] = {}
    for key, value in vars(estimator).items():
        if key.endswith("_") and not key.startswith("_"):
            arr = np.asarray(value)
            if arr.dtype.kind not in "fiub":
                raise ValueError(f"{owner}: fitted attribute {key} is not numeric ({arr.dtype})")
            arrays[f"state/{key}"] = arr
    return arrays


def expect(path: Path, what: str, expected: object, found: object) -> None:
    """Refuse ``path`` when ``expected`` is given and ``found`` differs."""
    if expected is not None and expected != found:
        raise ArtifactError(f"ROM file {path}: expected {what} {expected!r}, found {found!r}")


# ---------------------------------------------------------------------------------------------
# the lock
# ---------------------------------------------------------------------------------------------
def read_lock(path: Path) -> dict[str, Any]:
    """The entries (file name -> sha256, source) of the lock beside ``path``; {} when none."""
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


def record(path: Path, data: bytes, source: str) -> None:
    """Record the sha256 of ``data`` (the bytes of ``path``) in the lock beside it."""
    entries = read_lock(path)
    entries[path.name] = {"sha256": file_sha256(data), "source": source}
    lock = lock_path(path)
    tmp = lock.with_name(lock.name + ".tmp")
    tmp.write_text(json.dumps({"lock_version": LOCK_VERSION, "artifacts": entries}, indent=1,
                              sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, lock)


def check_locked(path: Path, data: bytes) -> None:
    """Refuse ``path`` unless the lock beside it records exactly these bytes."""
    entry = read_lock(path).get(path.name)
    found = file_sha256(data)
    if not isinstance(entry, dict) or entry.get("sha256") != found:
        what = "not in" if not isinstance(entry, dict) else "different from the file in"
        raise ArtifactError(
            f"ROM file {path}: expected an artifact built here or trusted, found one {what} "
            f"{lock_path(path)} (sha256 {found[:12]}); `hil rom trust {path}` trusts it, "
            f"--rebuild rebuilds it")


def load_file(path: str | os.PathLike[str], validate: Callable[[Path, bytes], T],
              require_lock: bool = True) -> T:
    """Read ``path`` (capped), check it against the lock, then ``validate(path, bytes)``."""
    p = Path(path)
    raw = read_capped(p)
    if require_lock:
        check_locked(p, raw)
    return validate(p, raw)


def trust_file(path: str | os.PathLike[str], validate: Callable[[Path, bytes], T]) -> T:
    """Validate the bytes of ``path`` completely, then record exactly those bytes as trusted.

    Hashing the bytes that were validated (not a second read) means a file replaced in between
    is never the one trusted.
    """
    p = Path(path)
    raw = read_capped(p)
    result = validate(p, raw)
    record(p, raw, "trusted")
    return result


# ---------------------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------------------
def write_artifact(path: str | os.PathLike[str], arrays: Mapping[str, np.ndarray],
                   meta: Mapping[str, Any], packages: Iterable[str]) -> Path:
    """Write ``arrays`` and ``meta`` atomically and record the file in the lock as built.

    ``meta`` is completed with ``package_versions``, ``created``, ``state_keys`` and
    ``checksums``.

    Raises
    ------
    ValueError
        The file would exceed the caps its loader checks (it could never be loaded).
    """
    full = {**meta, "package_versions": package_versions(packages),
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "state_keys": sorted(k.removeprefix("state/") for k in arrays
                                 if k.startswith("state/")),
            "checksums": {k: array_sha256(v) for k, v in arrays.items()}}
    blob = json.dumps(full, sort_keys=True, allow_nan=True).encode("utf-8")
    buffer = io.BytesIO()
    members = {**arrays, "__metadata__": np.frombuffer(blob, dtype=np.uint8)}
    np.savez(buffer, **members)  # type: ignore[arg-type]
    data = buffer.getvalue()
    target = Path(path)
    _check_loadable(target, data)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, target)
    record(target, data, "built")
    return target


def _check_loadable(target: Path, data: bytes) -> None:
    """The caps of the loader, checked before writing: a file past them could never load."""
    try:
        if len(data) > MAX_FILE_BYTES:
            raise ArtifactError(f"ROM file {target}: expected at most {MAX_FILE_BYTES} bytes, "
                                f"found {len(data)}")
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            check_sizes(target, archive)
    except ArtifactError as err:
        raise ValueError(f"not written, it would not load: {err}") from err


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------
def read_capped(p: Path) -> bytes:
    """The bytes of ``p``, refused when larger than :data:`MAX_FILE_BYTES`."""
    if not p.is_file():
        raise ArtifactError(f"ROM file {p}: expected an existing regular file, found nothing")
    size = p.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ArtifactError(f"ROM file {p}: expected at most {MAX_FILE_BYTES} bytes, found "
                            f"{size}")
    with open(p, "rb") as fh:
        return fh.read(MAX_FILE_BYTES + 1)


def check_sizes(p: Path, archive: zipfile.ZipFile) -> None:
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


def read_arrays(p: Path, raw: bytes, names: Iterable[str] | None = None
                ) -> dict[str, np.ndarray]:
    """The arrays of the file ``p`` whose bytes are ``raw`` (only ``names`` when given), after
    :func:`check_sizes`."""
    wanted = None if names is None else set(names)
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            check_sizes(p, archive)
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files if wanted is None or k in wanted}
    except ArtifactError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, TypeError,
            NotImplementedError, RuntimeError) as err:
        raise ArtifactError(
            f"ROM file {p}: expected a readable .npz ROM artifact, found a corrupt or truncated "
            f"file ({type(err).__name__}: {err})"
        ) from err


def _decode_metadata(p: Path, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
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
    return meta


def parse_metadata(p: Path, arrays: dict[str, np.ndarray], *, exact: Mapping[str, object],
                   kinds: Mapping[str, type]) -> dict[str, Any]:
    """Pop and decode ``__metadata__`` from ``arrays``; its ``exact`` keys must have those
    values, its ``kinds`` keys (and ``params``, ``state_keys``, ``checksums``) those types."""
    meta = _decode_metadata(p, arrays)
    for key, value in exact.items():
        expect(p, key, value, meta.get(key))
    every = {**kinds, "params": dict, "state_keys": list, "checksums": dict}
    wrong = [f"{k} ({t.__name__})" for k, t in every.items() if not isinstance(meta.get(k), t)]
    if wrong:
        raise ArtifactError(f"ROM file {p}: expected metadata keys {wrong}, found them missing "
                            f"or of another type")
    return meta


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The JSON metadata of any ROM artifact (brake or black-box), read with the size caps but
    without the lock: enough to tell the formats apart, never to use a file."""
    p = Path(path)
    return _decode_metadata(p, read_arrays(p, read_capped(p), names=("__metadata__",)))


def check_state(p: Path, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray], *,
                packed: bool) -> None:
    """The arrays are exactly ``packed`` (when ``packed``) and the ``state/<key>`` of the
    metadata's fitted-attribute names, each real numeric and matching its checksum."""
    keys = meta["state_keys"]
    bad = [k for k in keys if not (isinstance(k, str) and k.isidentifier() and k.endswith("_")
                                   and not k.startswith("_"))]
    if bad:
        raise ArtifactError(f"ROM file {p}: expected fitted-attribute names (an identifier "
                            f"ending in '_', not starting with one) as state keys, found "
                            f"{[str(k)[:40] for k in bad[:5]]}")
    expected_keys = {*(["packed"] if packed else []), *(f"state/{k}" for k in keys)}
    if set(arrays) != expected_keys:
        raise ArtifactError(
            f"ROM file {p}: expected arrays {sorted(expected_keys)}, found {sorted(arrays)}"
        )
    for key, arr in arrays.items():
        if arr.dtype.kind not in "fiub":
            raise ArtifactError(f"ROM file {p}: array '{key}': expected a real numeric dtype, "
                                f"found {arr.dtype}")
        stored, found = meta["checksums"].get(key), array_sha256(arr)
        if stored != found:
            raise ArtifactError(f"ROM file {p}: expected sha256 of '{key}' {stored!r}, found "
                                f"{found!r}")


def rebuild_estimator(p: Path, target: tuple[str, str], meta: Mapping[str, Any],
                      arrays: Mapping[str, np.ndarray], probe: FloatArray,
                      packed: FloatArray | None) -> Any:
    """The estimator ``target`` (module, class) from the file's parameters and state.

    It must predict at the inputs ``probe`` (rows) and, when ``packed`` is given, pack to
    exactly that array: the Python side and the kernels then compute the same ROM.
    """
    module, cls_name = target
    cls = getattr(importlib.import_module(module), cls_name)
    params = {k: tuple(v) if k in TUPLE_PARAMS and isinstance(v, list) else v
              for k, v in meta["params"].items()}
    try:
        with np.errstate(all="ignore"):  # nonsense values may overflow before refusal
            est = cls(**params)
            for key in meta["state_keys"]:
                arr = arrays[f"state/{key}"]
                setattr(est, key, arr.item() if arr.ndim == 0 else arr)
            repacked = None if packed is None else np.asarray(est.to_packed(), dtype=np.float64)
            np.asarray(est.predict(probe), dtype=np.float64)  # the Python side must work too
    except Exception as err:  # an untrusted state: whatever it breaks is the file's fault
        raise ArtifactError(
            f"ROM file {p}: expected parameters and state of a fitted {cls_name}, found ones "
            f"that do not rebuild it ({type(err).__name__}: {str(err)[:200]})") from err
    if packed is not None and repacked is not None and (
            repacked.shape != packed.shape or not np.array_equal(repacked, packed)):
        raise ArtifactError(f"ROM file {p}: expected the fitted state to pack to the stored "
                            f"evaluator array, found a state that packs to another")
    return est
