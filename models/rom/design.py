"""Experimental design of the brake ROMs: seeded LHS, settled FOM torques in parallel, a cache.

The design is the source's Table 1: ``n`` Latin-hypercube points on the box
``[[F_lo, F_hi], [w_lo, w_hi]]`` (N, rad/s), each evaluated by the brake FOM held at that point
until settled (:func:`models.brake.settled_torque`). Nothing here does I/O at import time; the
cache is the explicit :func:`build_design` with a directory argument.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import zipfile
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.stats import qmc

from models._typing import FloatArray
from models.progress import progress_bar

_log = logging.getLogger(__name__)

#: part of every design hash; bump when the meaning of a design changes
DESIGN_VERSION = 1
SAMPLER = "scipy.stats.qmc.LatinHypercube(scramble=True, optimization=None)"

TorqueFn = Callable[[Any, float, float], float]


@dataclass(frozen=True)
class Design:
    """An evaluated experimental design.

    Attributes
    ----------
    X : ndarray, shape (n, 2), [N], [rad/s]
        Brake force and wheel speed.
    y : ndarray, shape (n,), [N m]
        Settled brake torque.
    bounds : ndarray, shape (2, 2)
        ``[[F_lo, F_hi], [w_lo, w_hi]]`` in N and rad/s.
    hash : str
        :func:`design_hash` of the design.
    brake : str
        ``"front"`` or ``"rear"``.
    """

    X: FloatArray
    y: FloatArray
    bounds: FloatArray
    hash: str
    brake: str


def _check_bounds(bounds: npt.ArrayLike) -> FloatArray:
    b = np.asarray(bounds, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 2 or not np.all(np.isfinite(b)) or np.any(b[:, 1] <= b[:, 0]):
        raise ValueError(
            f"design bounds: expected finite rows [lo, hi] with lo < hi, shape (d, 2); "
            f"got {b.tolist()}"
        )
    return b


def design_points(bounds: npt.ArrayLike, n: int = 200, seed: int = 0) -> FloatArray:
    """Seeded Latin-hypercube sample on ``bounds``.

    Parameters
    ----------
    bounds : array_like, shape (d, 2)
        ``[[lo, hi], ...]`` per input (for the brakes N and rad/s).
    n : int, default 200
    seed : int, default 0

    Returns
    -------
    ndarray, shape (n, d)

    Examples
    --------
    >>> X = design_points([[0.0, 50.0], [0.0, 51.3]], n=4, seed=1)
    >>> X.shape
    (4, 2)
    """
    b = _check_bounds(bounds)
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"design_points: expected n an int >= 1, got {n!r}")
    engine = qmc.LatinHypercube(d=b.shape[0], rng=np.random.default_rng(seed))
    return np.asarray(qmc.scale(engine.random(int(n)), b[:, 0], b[:, 1]), dtype=np.float64)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _default_torque_fn() -> TorqueFn:
    from models.brake import settled_torque  # noqa: PLC0415  (lazy: heavy numba module)

    return settled_torque


def _evaluate_one(fn: TorqueFn, params: Any, force: float, omega: float) -> float:
    return float(fn(params, force, omega))


def evaluate_design(
    X: npt.ArrayLike,
    brake_params: Any,
    jobs: int | None = None,
    progress: bool = True,
    *,
    torque_fn: TorqueFn | None = None,
) -> FloatArray:
    """Settled FOM torque at every design point, in parallel over processes.

    Parameters
    ----------
    X : array_like, shape (n, 2), [N], [rad/s]
    brake_params : BrakeParameters
        Passed to ``torque_fn`` (picklable).
    jobs : int or None, default None
        Worker processes; None uses every available core (``os.sched_getaffinity``), 1 runs in
        this process without a pool.
    progress : bool, default True
        tqdm progress bar on stderr.
    torque_fn : callable or None, default None
        ``torque_fn(params, force, omega) -> torque``; None is :func:`models.brake.settled_torque`.
        Must be a picklable module-level function when ``jobs != 1``.

    Returns
    -------
    ndarray, shape (n,), [N m]

    Raises
    ------
    ValueError
        Bad ``X`` or ``jobs``.
    Exception
        Whatever ``torque_fn`` raises, with a note naming the design point.
    """
    x = np.asarray(X, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"evaluate_design: expected X of shape (n, 2), got {x.shape}")
    if jobs is None:
        jobs = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"evaluate_design: expected jobs None or an int >= 1, got {jobs!r}")
    fn = _default_torque_fn() if torque_fn is None else torque_fn
    y = np.full(x.shape[0], np.nan)
    bar = progress_bar(x.shape[0], progress, "design") or _NoBar()
    try:
        if jobs == 1 or x.shape[0] <= 1:
            for i, (f, w) in enumerate(x):
                try:
                    y[i] = _evaluate_one(fn, brake_params, float(f), float(w))
                except Exception as err:
                    err.add_note(f"design point {i}: force={f!r} N, omega={w!r} rad/s")
                    raise
                bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=min(jobs, x.shape[0])) as pool:
                futures = {
                    pool.submit(_evaluate_one, fn, brake_params, float(f), float(w)): i
                    for i, (f, w) in enumerate(x)
                }
                for fut in as_completed(futures):
                    i = futures[fut]
                    try:
                        y[i] = fut.result()
                    except Exception as err:
                        for other in futures:
                            other.cancel()
                        err.add_note(
                            f"design point {i}: force={x[i, 0]!r} N, omega={x[i, 1]!r} rad/s"
                        )
                        raise
                    bar.update(1)
    finally:
        bar.close()
    return y


def _params_json(brake_params: Any) -> Any:
    if dataclasses.is_dataclass(brake_params) and not isinstance(brake_params, type):
        return {"type": type(brake_params).__name__, **dataclasses.asdict(brake_params)}
    if hasattr(brake_params, "as_array"):
        return np.asarray(brake_params.as_array(), dtype=np.float64).tolist()
    return np.asarray(brake_params, dtype=np.float64).tolist()


def split_design(
    n: int, seed: int = 0, val_fraction: float = 0.15, test_fraction: float = 0.15
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Seeded training / validation / test index split of ``n`` design points.

    The one split of the project: :class:`models.rom.ffnn.BayesianFFNN` uses it internally, so a
    PCE fitted on ``train + val`` is tested on the same points as the FFNN. A non-zero fraction
    gets at least one point.

    Returns
    -------
    train, val, test : ndarray of int64
        Disjoint indices covering ``range(n)``.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 0):
        raise ValueError(f"split_design: expected n an int >= 0, got {n!r}")
    perm = np.random.default_rng([int(seed), 0]).permutation(int(n)).astype(np.int64)
    n_val = max(1, round(val_fraction * n)) if val_fraction > 0 else 0
    n_test = max(1, round(test_fraction * n)) if test_fraction > 0 else 0
    return perm[n_val + n_test :], perm[:n_val], perm[n_val : n_val + n_test]


def design_hash(
    brake_params: Any, bounds: npt.ArrayLike | None = None, seed: int = 0, n: int = 200
) -> str:
    """sha256 (hex) of the canonical JSON of everything that defines a design.

    ``brake_params`` may also be ``"front"``/``"rear"`` with ``bounds=None``: the preset and its
    design bounds (the hash :func:`build_design` uses for that brake).

    The JSON holds ``DESIGN_VERSION``, the sampler name, the brake parameters (dataclass fields,
    floats written by ``repr`` so that they round-trip exactly), the bounds, the seed and ``n``,
    with sorted keys and no whitespace.
    """
    if isinstance(brake_params, str):
        preset, preset_bounds = _brake_preset(brake_params)
        brake_params = preset
        bounds = preset_bounds if bounds is None else bounds
    if bounds is None:
        raise ValueError("design_hash: bounds are required unless brake_params names a brake")
    doc = {
        "design_version": DESIGN_VERSION,
        "sampler": SAMPLER,
        "brake_params": _params_json(brake_params),
        "bounds": _check_bounds(bounds).tolist(),
        "seed": int(seed),
        "n": int(n),
    }
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def _brake_preset(brake: str) -> tuple[Any, FloatArray]:
    from models import brake as _brake  # noqa: PLC0415

    presets = {
        "front": (_brake.FRONT_BRAKE, _brake.FRONT_DESIGN_BOUNDS),
        "rear": (_brake.REAR_BRAKE, _brake.REAR_DESIGN_BOUNDS),
    }
    if brake not in presets:
        raise ValueError(f"unknown brake '{brake}'; expected one of {sorted(presets)}") from None
    params, bounds = presets[brake]
    return params, np.asarray(bounds, dtype=np.float64)


def _read_cache(path: Path, digest: str, n: int) -> Design | None:
    try:
        with np.load(path, allow_pickle=False) as npz:
            X, y, bounds = npz["X"], npz["y"], npz["bounds"]
            stored, brake = str(npz["hash"]), str(npz["brake"])
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as err:
        _log.warning("design cache %s unreadable (%s); rebuilding", path, err)
        return None
    if stored != digest or X.shape != (n, 2) or y.shape != (n,) or not np.all(np.isfinite(y)):
        _log.warning("design cache %s does not match hash %s; rebuilding", path, digest)
        return None
    return Design(X=X, y=y, bounds=bounds, hash=digest, brake=brake)


def build_design(
    brake: str,
    n: int = 200,
    seed: int = 0,
    cache_dir: str | os.PathLike[str] | None = None,
    *,
    jobs: int | None = None,
    progress: bool = True,
    brake_params: Any = None,
    torque_fn: TorqueFn | None = None,
) -> Design:
    """The design of one brake, from ``cache_dir/<hash>.npz`` when present.

    Parameters
    ----------
    brake : {"front", "rear"}
        Selects ``FRONT_BRAKE``/``FRONT_DESIGN_BOUNDS`` or the rear ones of :mod:`models.brake`.
    n : int, default 200
    seed : int, default 0
    cache_dir : path-like or None, default None
        Cache directory (created if needed); None disables the cache.
    jobs, progress, torque_fn
        See :func:`evaluate_design`.
    brake_params : BrakeParameters or None
        Overrides the preset (part of the hash).

    Returns
    -------
    Design

    Raises
    ------
    ValueError
        Unknown brake.
    """
    preset, bounds = _brake_preset(brake)
    params = preset if brake_params is None else brake_params
    digest = design_hash(params, bounds, seed, n)
    path = None if cache_dir is None else Path(cache_dir) / f"{digest}.npz"
    if path is not None and path.is_file():
        cached = _read_cache(path, digest, n)
        if cached is not None:
            return cached
    X = design_points(bounds, n=n, seed=seed)
    y = evaluate_design(X, params, jobs=jobs, progress=progress, torque_fn=torque_fn)
    design = Design(X=X, y=y, bounds=bounds, hash=digest, brake=brake)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, X=X, y=y, bounds=bounds, hash=np.str_(digest), brake=np.str_(brake))
        os.replace(tmp, path)
    return design
