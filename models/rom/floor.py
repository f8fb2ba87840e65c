"""The dead zone, floor and output limits of the brake ROMs, learned from the design data alone.

The ROM builders treat the full-order model as a black box: they see the design's inputs ``X`` and
outputs ``y``, never the model's parameters. Three facts of the released brake are read from that
data (docs/rom.md, "dead zone"):

* ``input_cutoff`` [N]: the largest region ``X[:, 0] <= c`` where every design output is exactly
  0 (:func:`learn_input_cutoff`). Between the last design point inside it and the first outside
  the true edge is unknown; ``c`` is their midpoint, so it is within half a sampling interval of
  the truth. The output is exactly 0 there and only the samples above it are fitted.
* ``output_floor`` [N m]: the design's minimum when it is attained by at least
  :data:`MIN_FLOOR_TIES` samples exactly (a plateau, not a chance minimum,
  :func:`learn_output_floor`); only the samples above it are fitted (censored for the FFNN) and
  the output is ``max(floor, prediction)``.
* output limits: the design's observed output range widened by :data:`OUTPUT_MARGIN` of its span
  on each side (:func:`output_limits`). The compiled evaluators clamp to them and count the
  clamped steps as ROM excursions: a ROM never answers far outside what its design has seen.

A grey-box variant may pass the full-order model's own cut-off instead (labelled so wherever it
is reported).
"""

from __future__ import annotations

import numpy as np

from models._typing import BoolArray, FloatArray

#: samples that must sit exactly at the design's minimum for it to be learned as a floor
MIN_FLOOR_TIES = 2
#: the output limits extend the design's observed range by this share of its span on each side
#: (Latin-hypercube designs do not reach the box corners, where the true extremes lie)
OUTPUT_MARGIN = 0.25


def learn_input_cutoff(X: FloatArray, y: FloatArray, column: int = 0) -> float | None:
    """Edge of the largest region ``X[:, column] <= c`` whose design outputs are all exactly 0.

    Returns the midpoint between the largest input inside the region and the smallest outside
    it, or None when the smallest input already gives a nonzero output (no dead zone) or every
    output is 0 (nothing but a dead zone: no edge seen).
    """
    x = np.asarray(X, dtype=np.float64)[:, column]
    order = np.argsort(x, kind="stable")
    nonzero = np.flatnonzero(np.asarray(y, dtype=np.float64)[order] != 0.0)
    if nonzero.size == 0 or nonzero[0] == 0:
        return None
    first = int(nonzero[0])
    inside, outside = float(x[order[first - 1]]), float(x[order[first]])
    if outside == inside:  # a tie straddles the edge: the region ends below it
        below = x[order[:first]] < inside
        if not below.any():
            return None
        inside = float(x[order[:first]][below].max())
    return 0.5 * (inside + outside)


def learn_output_floor(y: FloatArray) -> float | None:
    """The design's minimum output when at least :data:`MIN_FLOOR_TIES` samples attain it
    exactly, else None."""
    values = np.asarray(y, dtype=np.float64)
    if values.size == 0:
        return None
    low = float(values.min())
    return low if int(np.count_nonzero(values == low)) >= MIN_FLOOR_TIES else None


def output_limits(observed: FloatArray) -> tuple[float, float]:
    """Output limits ``(lo, hi)`` from the observed range ``(y_min, y_max)`` of a design:
    widened by :data:`OUTPUT_MARGIN` of the span (of 1 for a constant output) on each side."""
    lo, hi = float(observed[0]), float(observed[1])
    span = hi - lo if hi > lo else 1.0
    return lo - OUTPUT_MARGIN * span, hi + OUTPUT_MARGIN * span


def check_cutoff(cutoff: float | None, owner: str) -> None:
    """Raise ValueError naming ``input_cutoff`` unless it is None or a finite float."""
    if cutoff is not None and not (
        isinstance(cutoff, int | float | np.floating) and not isinstance(cutoff, bool)
        and np.isfinite(cutoff)
    ):
        raise ValueError(f"{owner}: input_cutoff: expected None or a finite float, got "
                         f"{cutoff!r}")


def live_mask(X: FloatArray, cutoff: float | None) -> np.ndarray | None:
    """Boolean mask of the inputs outside the dead zone (``X[:, 0] > cutoff``); None: all."""
    return None if cutoff is None else X[:, 0] > cutoff


def active_mask(y: FloatArray, floor: float | None, owner: str,
                live: np.ndarray | None = None) -> BoolArray:
    """Boolean mask of the samples above ``floor`` (all when None), within ``live``."""
    if floor is None and live is None:
        return np.ones(y.shape[0], dtype=bool)
    mask = np.ones(y.shape[0], dtype=bool) if live is None else np.asarray(live, dtype=bool)
    if floor is not None:
        if not np.isfinite(floor):
            raise ValueError(
                f"{owner}: output_floor: expected None or a finite float, got {floor!r}")
        mask = mask & (y > floor)
    if np.count_nonzero(mask) < 2:
        what = (f"output_floor={floor:g}: expected at least 2 samples above the floor"
                if floor is not None else
                "input_cutoff: expected at least 2 samples above the cut-off")
        raise ValueError(f"{owner}: {what}, got {int(np.count_nonzero(mask))} of {y.shape[0]}")
    return mask


def apply_floor(prediction: FloatArray, floor: float | None,
                live: np.ndarray | None = None) -> FloatArray:
    """``max(floor, prediction)`` (the prediction itself without a floor), 0 outside ``live``."""
    out = prediction if floor is None else np.maximum(prediction, floor)
    if live is not None:
        out = np.where(live, out, 0.0)
    return out
