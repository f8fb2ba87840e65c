"""The output floor of the brake ROMs: a dead zone reproduced exactly, not approximated.

Below the master cylinder's cut-off the brake torque is identically zero, and in the scenario the
brake force is zero for 28 of 45 s. A smooth surrogate fitted through the kink leaves an offset of
a few tenths of a newton metre there, which then dominates its error in the coupled run. With an
``output_floor`` the estimator fits only the samples above the floor (the active map, smooth and
nearly affine in the force) and its output is ``max(floor, prediction)``: the zero region comes
out exactly zero, its boundary where the active map crosses the floor. Both come from the data;
nothing about the brake is hard-coded.
"""

from __future__ import annotations

import numpy as np

from models._typing import FloatArray


def active_mask(y: FloatArray, floor: float | None, owner: str) -> np.ndarray:
    """Boolean mask of the samples above ``floor`` (all samples when ``floor`` is None)."""
    if floor is None:
        return np.ones(y.shape[0], dtype=bool)
    if not np.isfinite(floor):
        raise ValueError(f"{owner}: output_floor: expected None or a finite float, got {floor!r}")
    mask = y > floor
    if np.count_nonzero(mask) < 2:
        raise ValueError(
            f"{owner}: output_floor={floor:g}: expected at least 2 samples above the floor, got "
            f"{int(np.count_nonzero(mask))} of {y.shape[0]}"
        )
    return mask


def apply_floor(prediction: FloatArray, floor: float | None) -> FloatArray:
    """``max(floor, prediction)``, or the prediction itself without a floor."""
    return prediction if floor is None else np.maximum(prediction, floor)
