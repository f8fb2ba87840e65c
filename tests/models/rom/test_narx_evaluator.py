"""Tests of models.rom.narx_evaluator: every field of a packed NARX ROM bounded before a step."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.rom.evaluator import CLAMPED_OUTPUT
from models.rom.narx_evaluator import (
    MAX_FILTERS,
    NARX_HEADER,
    NARX_VERSION,
    check_narx_packed,
    narx_simulate,
)

ROWS = [[0, 0, 0.4], [1, 0, 0.5], [0, 1, 0.3], [1, 1, 0.1]]  # (alpha_r0, alpha_e1, c)


def _packed(rows=ROWS, limits=(0.0, 30.0)) -> np.ndarray:
    """A hand-made narx-pce: one filter, two friction nodes, a degree-2 map."""
    body = np.concatenate([[0.5], [0.0, 51.3], [0.1, 0.12], np.ravel(rows)])
    head = [3, NARX_VERSION, 2, 0.0, 50.0, 0.0, 51.3, 1, len(rows), NARX_HEADER + body.size,
            200.0, 2, 1.0, *limits]
    return np.concatenate([head, body]).astype(np.float64)


def test_hand_made_rom_steps() -> None:
    X = np.column_stack([np.linspace(0, 50, 200), np.full(200, 10.0)])
    tau, flags = narx_simulate(_packed(), X, return_clamped=True)
    assert np.all(np.isfinite(tau)) and np.all(tau >= 0.0) and tau.max() > 0.0
    assert np.all(flags >= 0)


ALPHA = NARX_HEADER + 1 + 2 + 2  # first multi-index entry


@pytest.mark.parametrize(("index", "value", "message"), [
    (ALPHA + 3 * 3, 5e6, "multi-indices"),  # a degree field of 5e6: out-of-bounds tables
    (ALPHA + 3, -1e7, "multi-indices"),  # a regressor index of -1e7: an out-of-bounds read
    (ALPHA + 3, 1.5, "multi-indices"),
    (ALPHA + 3 * 3, 7.0, "multi-indices"),  # beyond the state's scratch space
    (7, 1e7, r"\[7\] filters"),
    (7, float(MAX_FILTERS + 1), r"\[7\] filters"),
    (8, 5e6, r"\[8\] terms"),
    (8, 0.0, r"\[8\] terms"),
    (11, 1.0, r"\[11\] friction nodes"),
    (11, 1e9, r"\[11\] friction nodes"),
    (4, 0.0, r"design box|F_hi"),
    (10, math.inf, "clamp scale"),
    (12, 2.0, r"\[12\] has_limits"),
    (NARX_HEADER, 1.5, "filter poles"),
    (NARX_HEADER + 2, -1.0, "friction nodes"),
    (0, 2.0, r"\[0\] kind"),
])
def test_every_field_is_bounded(index, value, message) -> None:
    bad = _packed()
    check_narx_packed(bad)
    bad[index] = value
    with pytest.raises(ValueError, match=message):
        check_narx_packed(bad)


def test_complex_dtype_is_refused() -> None:
    with pytest.raises(ValueError, match="complex128"):
        check_narx_packed(_packed().astype(np.complex128))


def test_torque_beyond_the_limits_is_clamped_and_flagged() -> None:
    wild = _packed([[0, 0, 40.0], [1, 0, 50.0], [0, 1, 30.0], [1, 1, 10.0]])
    X = np.column_stack([np.full(100, 45.0), np.full(100, 10.0)])
    tau, flags = narx_simulate(wild, X, return_clamped=True)
    assert tau.max() == 30.0 and np.count_nonzero(flags & CLAMPED_OUTPUT) > 0
