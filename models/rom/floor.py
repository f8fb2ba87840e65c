"""The dead zone of the brake ROMs: reproduced exactly, not approximated.

Below the brake's static cut-off force the settled FOM torque is identically zero (the master
cylinder's preload and the seal rollback hold the pads off the disc: ``A_p p_mc <= k_s c``, see
:attr:`models.brake.BrakeParameters.cutoff_force`), and in the scenario the brake force is zero
for 28 of 45 s. A smooth surrogate fitted through the kink leaves an offset of a few tenths of a
newton metre there (up to 1.5 N m for the front FFNN at F = 0, w < 1 rad/s), which then
dominates its error in the coupled run and drives the creeping wheel.

Two estimator options reproduce it:

* ``input_cutoff`` [N]: the output is exactly 0 wherever the first input (the brake force) is at
  or below it, and only the samples above it are fitted. This is the FOM's own dead zone, taken
  from the brake parameters and stored in the artifact (:mod:`models.rom.evaluator` header).
* ``output_floor`` [N m]: only the samples with ``y > floor`` are fitted (censored for the FFNN)
  and the output is ``max(floor, prediction)``: a brake torque is never negative for
  ``omega >= 0``.
"""

from __future__ import annotations

import numpy as np

from models._typing import BoolArray, FloatArray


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
