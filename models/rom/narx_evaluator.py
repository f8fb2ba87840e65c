"""Real-time step of the dynamic (NARX) brake ROMs: packed layout, validation, one compiled step
with a state (the static ROMs' evaluator is :mod:`models.rom.evaluator`).

Packed layout (float64; the estimators are :mod:`models.rom.narx`)::

    [0] kind 3 narx-pce / 4 narx-ffnn  [1] NARX_VERSION  [2] n_inputs 2
    [3] F_lo [4] F_hi [5] w_lo [6] w_hi   box [N], [rad/s] (inputs clamped to it)
    [7] m filters   [8] size: PCE terms P / FFNN hidden units H   [9] total length
    [10] s clamp scale [N]   [11] K friction nodes
    [12] has_limits [13] out_lo [14] out_hi   output limits [N m] (models.rom.floor)
    [15:] a (m), w nodes (K), M values (K) [m], then
          PCE: P rows (alpha_0..alpha_m, c) with c scaled for plain Legendre products
          FFNN: W1 (H x (m+1) row-major), b1 (H), W2 (H), b2

The state of one brake is :func:`narx_state`: the m filter states, the held friction level,
then the scratch of the map's regressors and Legendre tables (degree <= :data:`MAX_NARX_DEGREE`;
filter bank and map shared with the black-box NARX ROMs: :mod:`models.rom.narx_common`).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from models._typing import FloatArray, IntArray
from models.rom.evaluator import (
    CLAMPED_INPUT,
    check_box,
    check_head,
    check_length,
    check_limits,
    check_magnitudes,
    int_field,
    limit_output,
    map_size,
)
from models.rom.narx_common import (
    MAX_NARX_DEGREE,
    MAX_NARX_HIDDEN,
    TABLE,
    ffnn_sum,
    filter_step,
    free_run,
    legendre_tables,
    pce_sum,
)
from models.rom.timing import median_call_us

KIND_NARX_PCE = 3
KIND_NARX_FFNN = 4
NARX_KIND_NAMES = {KIND_NARX_PCE: "narx-pce", KIND_NARX_FFNN: "narx-ffnn"}
NARX_VERSION = 2
NARX_HEADER = 15
#: largest filter bank and friction-curve node count of a packed NARX ROM (its largest degree
#: and hidden layer: models.rom.narx_common)
MAX_FILTERS = 16
MAX_FRICTION_NODES = 1024


@njit(cache=True)
def _friction(nodes, values, w):
    """M(|w|) [m], linear between nodes, held beyond the last; 0 at w == 0."""
    a = abs(w)
    if a == 0.0:
        return 0.0
    k = nodes.shape[0]
    if a >= nodes[k - 1]:
        return values[k - 1]
    i = np.searchsorted(nodes, a, side="right") - 1
    f = (a - nodes[i]) / (nodes[i + 1] - nodes[i])
    return values[i] * (1.0 - f) + values[i + 1] * f


def _check_narx_data(arr: FloatArray, kind: int, m: int, size: int, k: int, what: str) -> None:
    poles = arr[NARX_HEADER:NARX_HEADER + m]
    if not np.all((poles > 0.0) & (poles < 1.0)):
        raise ValueError(f"{what}: filter poles: expected values in (0, 1), got "
                         f"{poles.tolist()}")
    nodes = arr[NARX_HEADER + m:NARX_HEADER + m + k]
    if not (nodes[0] == 0.0 and np.all(np.diff(nodes) > 0.0)):
        raise ValueError(f"{what}: friction nodes: expected 0 first, then strictly increasing")
    if kind != KIND_NARX_PCE:
        return
    n_reg = m + 1
    rows = arr[NARX_HEADER + m + 2 * k:].reshape(size, n_reg + 1)[:, :n_reg]
    top = rows[-1].sum()
    if not (np.all(rows == np.floor(rows)) and np.all(rows >= 0)
            and 0 <= top <= MAX_NARX_DEGREE and np.all(rows.sum(axis=1) <= top)):
        raise ValueError(f"{what}: PCE multi-indices: expected non-negative integers of total "
                         f"degree <= that of the last row, itself <= {MAX_NARX_DEGREE}, got "
                         f"other values")


def check_narx_packed(packed: npt.ArrayLike) -> FloatArray:
    """Validate a packed NARX array completely; return it contiguous.

    Header fields bounded (kind, version, m <= :data:`MAX_FILTERS`, sizes, node count, the
    length they imply), the filter poles in (0, 1), the friction nodes increasing from 0, the PCE
    multi-indices against :data:`MAX_NARX_DEGREE` (the state's scratch space), every number
    finite and bounded.

    Raises
    ------
    ValueError
        Naming the field, what was expected and what was found.
    """
    what = "packed NARX ROM"
    arr, kind = check_head(packed, what, NARX_HEADER, NARX_KIND_NAMES, NARX_VERSION)
    int_field(arr, 2, "n_inputs", 2, 2, what)
    check_box(arr, what)
    if not arr[4] > 0.0:
        raise ValueError(f"{what}: header field [4] F_hi: expected > 0, got {float(arr[4])!r}")
    m = int_field(arr, 7, "filters", 1, MAX_FILTERS, what)
    n_reg = m + 1
    size, model = map_size(arr, 8, kind == KIND_NARX_PCE, n_reg, MAX_NARX_DEGREE,
                           MAX_NARX_HIDDEN, what)
    k = int_field(arr, 11, "friction nodes", 2, MAX_FRICTION_NODES, what)
    check_length(arr, 9, NARX_HEADER + m + 2 * k + model, what)
    check_magnitudes(arr[10:11], "header field [10] clamp scale", what)
    check_limits(arr, 12, what)
    check_magnitudes(arr[NARX_HEADER:], "data", what)
    _check_narx_data(arr, kind, m, size, k, what)
    return arr


def narx_state(packed: FloatArray) -> FloatArray:
    """Zeroed state of one brake (the released brake at rest, never slid): m filter states,
    the held friction level (signed M of the last nonzero wheel speed [m]), scratch space."""
    m = int(packed[7])
    return np.zeros(m + 1 + (m + 1) * TABLE)


@njit(cache=True)
def narx_step(packed, state, force, omega):
    """One host step of a NARX brake ROM: update ``state`` in place with ``force`` [N] held,
    return ``(torque [N m], flags)`` at wheel speed ``omega`` [rad/s].

    ``flags`` has the bit :data:`CLAMPED_INPUT` when an input left the box (clamped to it) and
    ``CLAMPED_OUTPUT`` when the torque was clamped to the output limits; -1 for a non-finite
    input (torque NaN: a fault, state untouched), else 0. Allocates nothing.
    """
    if not (math.isfinite(force) and math.isfinite(omega)):
        return math.nan, -1
    clamped = 0
    f_lo, f_hi, w_hi = packed[3], packed[4], packed[6]
    if force < f_lo or force > f_hi:
        force = min(max(force, f_lo), f_hi)
        clamped = CLAMPED_INPUT
    if abs(omega) > w_hi:
        clamped = CLAMPED_INPUT
    m = int(packed[7])
    size = int(packed[8])
    k = int(packed[11])
    n_reg = m + 1
    scratch = m + 1
    filter_step(packed, NARX_HEADER, m, force / f_hi, state, 0, state, scratch)
    base = NARX_HEADER + m + 2 * k
    if omega != 0.0:  # sliding: the friction level of this speed, kept for a later standstill
        nodes = packed[NARX_HEADER + m:NARX_HEADER + m + k]
        values = packed[NARX_HEADER + m + k:NARX_HEADER + m + 2 * k]
        state[m] = math.copysign(_friction(nodes, values, omega), omega)
    if packed[0] == KIND_NARX_FFNN:
        y = ffnn_sum(packed, base, size, n_reg, state, scratch)
    else:
        last = base + (size - 1) * (n_reg + 1)  # rows are graded: the last has the top degree
        top = 0
        for j in range(n_reg):
            top += int(packed[last + j])
        legendre_tables(state, scratch, n_reg, top)
        y = pce_sum(packed, base, size, n_reg, state, scratch)
    if y <= 0.0:
        return 0.0, clamped
    return limit_output(packed, 12, y * packed[10] * state[m], clamped)


@njit(cache=True)
def _simulate(packed, X, state, out, flags):
    for i in range(X.shape[0]):
        out[i], flags[i] = narx_step(packed, state, X[i, 0], X[i, 1])


def narx_simulate(packed: npt.ArrayLike, X: npt.ArrayLike,
                  return_clamped: bool = False) -> FloatArray | tuple[FloatArray, IntArray]:
    """Free-run torque [N m] over a sequence ``X`` (n, 2) [N, rad/s] from the released brake."""
    arr = check_narx_packed(packed)
    x = np.ascontiguousarray(X, dtype=np.float64)
    return free_run(_simulate, arr, x, narx_state(arr), return_clamped)


def time_narx_us(packed: npt.ArrayLike, *, n_calls: int = 100_000, repeats: int = 7,
                 seed: int = 0, cpu: bool = False) -> float:
    """Median cost of one :func:`narx_step` [us] in a compiled loop, random box inputs
    (:func:`models.rom.timing.median_call_us`; ``cpu=True``: this thread's CPU time)."""
    arr = check_narx_packed(packed)
    X = np.random.default_rng(seed).uniform(arr[3:7:2], arr[4:7:2], size=(int(n_calls), 2))
    out = np.empty(X.shape[0])
    flags = np.empty(X.shape[0], dtype=np.int64)
    state = narx_state(arr)
    return median_call_us(lambda: _simulate(arr, X, state, out, flags), X.shape[0],
                          repeats=repeats, cpu=cpu)
