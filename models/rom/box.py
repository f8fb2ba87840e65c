"""The design box of a ROM: its validation, its default from data, the map onto [-1, 1]^d.

Both surrogates scale their inputs to the same box (Legendre polynomials and tanh units live on
[-1, 1]); the compiled evaluator clamps to it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from models._typing import FloatArray


def bounds_problems(bounds: npt.ArrayLike | None, n_features: int) -> list[str]:
    """What is wrong with a ``bounds`` parameter (empty: fine; None is fine)."""
    if bounds is None:
        return []
    b = np.asarray(bounds, dtype=np.float64)
    if b.shape != (n_features, 2):
        return [f"bounds: expected shape ({n_features}, 2) for X with {n_features} features, "
                f"got {b.shape}"]
    if not (np.all(np.isfinite(b)) and np.all(b[:, 1] > b[:, 0])):
        return [f"bounds: expected finite rows with lo < hi, got {b.tolist()}"]
    return []


def resolve_bounds(bounds: npt.ArrayLike | None, X: FloatArray) -> FloatArray:
    """``bounds`` as an (n_features, 2) array, or the column ranges of ``X`` (a constant column
    gets +-0.5 so that the box never has zero width)."""
    if bounds is not None:
        return np.array(bounds, dtype=np.float64).reshape(X.shape[1], 2)
    lo, hi = X.min(axis=0), X.max(axis=0)
    flat = hi <= lo
    return np.column_stack([np.where(flat, lo - 0.5, lo), np.where(flat, hi + 0.5, hi)])


def to_unit_box(X: FloatArray, bounds: FloatArray) -> FloatArray:
    """Map ``X`` from the box ``bounds`` affinely onto [-1, 1] per column."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    return (2.0 * X - (lo + hi)) / (hi - lo)
