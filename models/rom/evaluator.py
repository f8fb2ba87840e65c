"""Real-time evaluators of the brake ROMs: one flat float64 "packed" array and one numba kernel.

The host calls a brake ROM once per 0.1 ms step, with scalar inputs, from inside its numba
kernels. :func:`evaluate_packed` is that call: allocation-free, no Python objects, the ROM kind
read from the array header so that a PCE and an FFNN share one slot.

Packed layout (all float64; integers stored exactly as floats)::

    [0] kind            1 = PCE, 2 = FFNN
    [1] layout version  PACKED_VERSION
    [2] n_inputs        2 (force [N], omega [rad/s])
    [3] F_lo  [4] F_hi  [5] w_lo  [6] w_hi      design box = clamp box, [N], [rad/s]
    [7] size1           PCE: number of terms P          FFNN: hidden units H
    [8] size2           PCE: total degree p             FFNN: 0
    [9] length          total length of the array (integrity check)
    [10] has_floor      1 if the output is floored (see models.rom.floor), else 0
    [11] floor          output floor [N m] (ignored when has_floor is 0)
    [12] has_cutoff     1 if the input has a dead zone (see models.rom.floor), else 0
    [13] cutoff         force [N] at or below which the torque is exactly 0 (the brake's
                        static cut-off; ignored when has_cutoff is 0)
    [14:] data
        PCE:  P rows (a_F, a_w, c) sorted by (a_F, a_w); c = coef * sqrt(2 a_F + 1) sqrt(2 a_w + 1)
              multiplies the *plain* Legendre product P_aF(u_F) P_aw(u_w), evaluated by the
              three-term recurrence (k+1) P_{k+1} = (2k+1) u P_k - k P_{k-1}.
        FFNN: y_lo, y_hi, W1 (H x 2, row-major), b1 (H), W2 (H), b2 (1); inputs mapped to
              [-1, 1] on the design box, output mapped back from [-1, 1] to [y_lo, y_hi].

Out-of-box and fault conventions of :func:`evaluate_packed`:

* an input outside the design box is clamped to it and the call returns ``clamped = 1``
  (0 otherwise): the ROM never extrapolates, the caller counts the clamped steps;
* a non-finite input (NaN, or +-Inf, which :class:`models.errors.NumericalFault` also treats as
  a fault) returns ``torque = NaN`` and ``clamped = -1``: the caller must treat it as a
  numerical fault and stop, never continue silently.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from models._typing import FloatArray, IntArray

KIND_PCE = 1
KIND_FFNN = 2
KIND_NAMES = {KIND_PCE: "pce", KIND_FFNN: "ffnn"}
PACKED_VERSION = 3
HEADER = 14


# ---------------------------------------------------------------------------------------------
# packing (Python side)
# ---------------------------------------------------------------------------------------------
def _header(kind: int, bounds: npt.ArrayLike, size1: int, size2: int, n_data: int,
            floor: float | None = None, cutoff: float | None = None) -> FloatArray:
    b = np.asarray(bounds, dtype=np.float64)
    if b.shape != (2, 2):
        raise ValueError(
            f"packed ROMs take exactly 2 inputs (force, omega): expected bounds of shape (2, 2), "
            f"got {b.shape}"
        )
    head = np.zeros(HEADER)
    head[0], head[1], head[2] = kind, PACKED_VERSION, 2
    head[3:7] = b.ravel()
    head[7], head[8], head[9] = size1, size2, HEADER + n_data
    if floor is not None:
        head[10], head[11] = 1.0, float(floor)
    if cutoff is not None:
        head[12], head[13] = 1.0, float(cutoff)
    return head


def pack_pce(
    bounds: npt.ArrayLike, multi_indices: npt.ArrayLike, coef: npt.ArrayLike,
    floor: float | None = None,
    cutoff: float | None = None,
) -> FloatArray:
    """Packed array of a 2-input orthonormal-Legendre PCE.

    Parameters
    ----------
    bounds : array_like, shape (2, 2), [N], [rad/s]
    multi_indices : array_like of int, shape (P, 2)
    coef : array_like, shape (P,), [N m]
        Coefficients of the *orthonormal* basis.
    floor : float or None, [N m]
        Output floor (``output_floor`` of the estimator).
    cutoff : float or None, [N]
        Input dead zone (``input_cutoff`` of the estimator): torque exactly 0 for
        ``force <= cutoff``.

    Returns
    -------
    ndarray, shape (14 + 3 P,)
    """
    _header(KIND_PCE, bounds, 0, 0, 0)  # bounds first: the 2-input contract
    alphas = np.asarray(multi_indices, dtype=np.int64)
    c = np.asarray(coef, dtype=np.float64)
    if alphas.ndim != 2 or alphas.shape[1] != 2 or c.shape != (alphas.shape[0],):
        raise ValueError(
            f"pack_pce: expected multi_indices (P, 2) and coef (P,), got {alphas.shape} and "
            f"{c.shape}"
        )
    order = np.lexsort((alphas[:, 1], alphas[:, 0]))
    a = alphas[order]
    scaled = c[order] * np.sqrt(2.0 * a[:, 0] + 1.0) * np.sqrt(2.0 * a[:, 1] + 1.0)
    data = np.column_stack([a.astype(np.float64), scaled]).ravel()
    degree = int(a.sum(axis=1).max()) if a.size else 0
    return np.concatenate([_header(KIND_PCE, bounds, a.shape[0], degree, data.size, floor,
                                   cutoff), data])


def pack_ffnn(
    bounds: npt.ArrayLike,
    y_range: tuple[float, float],
    w1: npt.ArrayLike,
    b1: npt.ArrayLike,
    w2: npt.ArrayLike,
    b2: float,
    floor: float | None = None,
    cutoff: float | None = None,
) -> FloatArray:
    """Packed array of a 2-input, one-hidden-layer tanh network with [-1, 1] scalings.

    Parameters
    ----------
    bounds : array_like, shape (2, 2), [N], [rad/s]
        Input scaling box (mapped to [-1, 1]) and clamp box.
    y_range : (float, float), [N m]
        Output scaling: the network output -1 maps to ``y_range[0]``, +1 to ``y_range[1]``.
    w1 : array_like, shape (H, 2); b1 : shape (H,); w2 : shape (H,); b2 : float
        Weights in scaled units.
    floor : float or None, [N m]
        Output floor (``output_floor`` of the estimator).
    cutoff : float or None, [N]
        Input dead zone (``input_cutoff`` of the estimator).

    Returns
    -------
    ndarray, shape (14 + 2 + 4 H + 1,)
    """
    _header(KIND_FFNN, bounds, 0, 0, 0)  # bounds first: the 2-input contract
    w1a = np.asarray(w1, dtype=np.float64)
    hidden = w1a.shape[0]
    b1a = np.asarray(b1, dtype=np.float64).reshape(-1)
    w2a = np.asarray(w2, dtype=np.float64).reshape(-1)
    if w1a.shape != (hidden, 2) or b1a.shape != (hidden,) or w2a.shape != (hidden,):
        raise ValueError(
            f"pack_ffnn: expected w1 (H, 2), b1 (H,), w2 (H,), got {w1a.shape}, {b1a.shape}, "
            f"{w2a.shape}"
        )
    data = np.concatenate(
        [np.asarray(y_range, dtype=np.float64).reshape(2), w1a.ravel(), b1a, w2a, [float(b2)]]
    )
    return np.concatenate([_header(KIND_FFNN, bounds, hidden, 0, data.size, floor, cutoff), data])


def check_packed(packed: npt.ArrayLike) -> FloatArray:
    """Validate a packed array's header and length; return it as contiguous float64.

    Raises
    ------
    ValueError
        Naming the header field, what was expected and what was found.
    """
    arr = np.ascontiguousarray(packed, dtype=np.float64)
    if arr.ndim != 1 or arr.size < HEADER:
        raise ValueError(
            f"packed ROM: expected a 1-D array of at least {HEADER} values, got shape {arr.shape}"
        )
    kind = int(arr[0])
    if kind not in KIND_NAMES or arr[0] != kind:
        raise ValueError(
            f"packed ROM: expected kind in {sorted(KIND_NAMES)}, got {float(arr[0])!r}"
        )
    if arr[1] != PACKED_VERSION:
        raise ValueError(
            f"packed ROM: expected layout version {PACKED_VERSION}, got {float(arr[1]):g}"
        )
    if arr[2] != 2:
        raise ValueError(f"packed ROM: expected n_inputs 2, got {float(arr[2]):g}")
    lo, hi = arr[3:7:2], arr[4:7:2]
    if not (np.all(np.isfinite(arr[3:7])) and np.all(hi > lo)):
        raise ValueError(
            f"packed ROM: expected finite bounds with lo < hi, got {arr[3:7].tolist()}"
        )
    size1 = int(arr[7])
    expected = HEADER + (3 * size1 if kind == KIND_PCE else 2 + 4 * size1 + 1)
    if arr[9] != arr.size or arr.size != expected:
        raise ValueError(
            f"packed ROM ({KIND_NAMES[kind]}): expected length {expected} (header says "
            f"{float(arr[9]):g}), got {arr.size}"
        )
    if not np.all(np.isfinite(arr[HEADER:])):
        raise ValueError(f"packed ROM ({KIND_NAMES[kind]}): non-finite values in the data")
    return arr


# ---------------------------------------------------------------------------------------------
# kernels
# ---------------------------------------------------------------------------------------------
@njit(cache=True)
def _pce_kernel(packed: FloatArray, u0: float, u1: float) -> float:
    n_terms = int(packed[7])
    acc = 0.0
    k0 = 0
    p0_prev = 0.0
    p0 = 1.0
    group = -1
    k1 = 0
    p1_prev = 0.0
    p1 = 1.0
    for t in range(n_terms):
        base = HEADER + 3 * t
        a = int(packed[base])
        b = int(packed[base + 1])
        while k0 < a:
            nxt = ((2 * k0 + 1) * u0 * p0 - k0 * p0_prev) / (k0 + 1)
            p0_prev = p0
            p0 = nxt
            k0 += 1
        if a != group:
            group = a
            k1 = 0
            p1_prev = 0.0
            p1 = 1.0
        while k1 < b:
            nxt = ((2 * k1 + 1) * u1 * p1 - k1 * p1_prev) / (k1 + 1)
            p1_prev = p1
            p1 = nxt
            k1 += 1
        acc += packed[base + 2] * p0 * p1
    return acc


@njit(cache=True)
def _ffnn_kernel(packed: FloatArray, u0: float, u1: float) -> float:
    hidden = int(packed[7])
    y_lo: float = packed[HEADER]
    y_hi: float = packed[HEADER + 1]
    w1 = HEADER + 2
    b1 = w1 + 2 * hidden
    w2 = b1 + hidden
    z: float = packed[w2 + hidden]
    for j in range(hidden):
        z += packed[w2 + j] * math.tanh(
            packed[b1 + j] + packed[w1 + 2 * j] * u0 + packed[w1 + 2 * j + 1] * u1
        )
    return y_lo + 0.5 * (z + 1.0) * (y_hi - y_lo)


@njit(cache=True)
def evaluate_packed(packed: FloatArray, force: float, omega: float) -> tuple[float, int]:
    """Brake torque of a packed ROM at one point.

    Parameters
    ----------
    packed : ndarray, shape (n_packed,)
        From ``PolynomialChaos.to_packed()`` or ``BayesianFFNN.to_packed()`` (not re-validated
        here: validate once with :func:`check_packed` / :class:`Evaluator`).
    force : float, [N]
        Brake force.
    omega : float, [rad/s]
        Wheel speed.

    Returns
    -------
    torque : float, [N m]
        NaN on a fault.
    clamped : int
        0 inside the design box, 1 if an input was clamped to it, -1 for a non-finite input.
    """
    if not (math.isfinite(force) and math.isfinite(omega)):
        return math.nan, -1
    clamped = 0
    f_lo = packed[3]
    f_hi = packed[4]
    w_lo = packed[5]
    w_hi = packed[6]
    if force < f_lo:
        force = f_lo
        clamped = 1
    elif force > f_hi:
        force = f_hi
        clamped = 1
    if omega < w_lo:
        omega = w_lo
        clamped = 1
    elif omega > w_hi:
        omega = w_hi
        clamped = 1
    if packed[12] != 0.0 and force <= packed[13]:
        return 0.0, clamped  # the released brake: exactly the FOM's dead zone
    u0 = (2.0 * force - (f_lo + f_hi)) / (f_hi - f_lo)
    u1 = (2.0 * omega - (w_lo + w_hi)) / (w_hi - w_lo)
    if packed[0] == KIND_PCE:
        torque = _pce_kernel(packed, u0, u1)
    else:
        torque = _ffnn_kernel(packed, u0, u1)
    if packed[10] != 0.0 and torque < packed[11]:
        torque = packed[11]
    return torque, clamped


@njit(cache=True)
def evaluate_packed_batch(
    packed: FloatArray, X: FloatArray, out: FloatArray, clamped: IntArray
) -> int:
    """Evaluate ``X[i] = (force [N], omega [rad/s])`` into ``out`` [N m] and ``clamped``.

    Returns the number of clamped points (faults, ``clamped == -1``, are not counted).
    """
    n_clamped = 0
    for i in range(X.shape[0]):
        t, c = evaluate_packed(packed, X[i, 0], X[i, 1])
        out[i] = t
        clamped[i] = c
        if c == 1:
            n_clamped += 1
    return n_clamped


# ---------------------------------------------------------------------------------------------
# Python wrapper
# ---------------------------------------------------------------------------------------------
class Evaluator:
    """Checked Python wrapper around :func:`evaluate_packed` (validates once, compiles once).

    Parameters
    ----------
    packed : array_like, shape (n_packed,)

    Examples
    --------
    >>> import numpy as np
    >>> from models.rom.evaluator import Evaluator, pack_ffnn
    >>> ev = Evaluator(pack_ffnn([[0, 50], [0, 51.3]], (0.0, 1.0), [[1.0, 0.0]], [0.0], [1.0], 0.0))
    >>> torque, clamped = ev(25.0, 10.0)
    >>> round(torque, 12), clamped
    (0.5, 0)
    """

    def __init__(self, packed: npt.ArrayLike) -> None:
        #: validated contiguous float64 packed array
        self.packed = check_packed(packed)
        self.packed.setflags(write=False)
        evaluate_packed(self.packed, float(self.packed[3]), float(self.packed[5]))  # compile

    @property
    def kind(self) -> str:
        """ROM kind, ``"pce"`` or ``"ffnn"``."""
        return KIND_NAMES[int(self.packed[0])]

    @property
    def bounds(self) -> FloatArray:
        """Design (clamp) box, shape (2, 2), [[F_lo, F_hi], [w_lo, w_hi]] in N and rad/s."""
        return self.packed[3:7].reshape(2, 2).copy()

    def __call__(self, force: float, omega: float) -> tuple[float, int]:
        """Torque [N m] and clamp flag (0, 1, or -1 on a non-finite input) at one point."""
        torque, clamped = evaluate_packed(self.packed, float(force), float(omega))
        return float(torque), int(clamped)

    def predict(
        self, X: npt.ArrayLike, *, return_clamped: bool = False
    ) -> FloatArray | tuple[FloatArray, IntArray]:
        """Batch evaluation.

        Parameters
        ----------
        X : array_like, shape (n, 2), [N], [rad/s]
        return_clamped : bool, default False
            Also return the per-point flags.

        Returns
        -------
        torque : ndarray, shape (n,), [N m]
        clamped : ndarray of int64, shape (n,), only if ``return_clamped``
        """
        x = np.ascontiguousarray(X, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 2:
            raise ValueError(f"Evaluator.predict: expected X of shape (n, 2), got {x.shape}")
        out = np.empty(x.shape[0])
        flags = np.empty(x.shape[0], dtype=np.int64)
        evaluate_packed_batch(self.packed, x, out, flags)
        return (out, flags) if return_clamped else out


def time_evaluator_us(
    packed: npt.ArrayLike, *, n_calls: int = 100_000, repeats: int = 7, seed: int = 0
) -> float:
    """Median cost of one :func:`evaluate_packed` call [us], measured inside a compiled loop.

    ``n_calls`` random points in the design box per repeat (``gc`` disabled while timing).
    """
    import gc  # noqa: PLC0415
    import time  # noqa: PLC0415

    arr = check_packed(packed)
    lo, hi = arr[3:7:2], arr[4:7:2]
    X = np.random.default_rng(seed).uniform(lo, hi, size=(int(n_calls), 2))
    out = np.empty(X.shape[0])
    flags = np.empty(X.shape[0], dtype=np.int64)
    evaluate_packed_batch(arr, X, out, flags)  # compile / warm
    per_call = []
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(int(repeats)):
            t0 = time.perf_counter_ns()
            evaluate_packed_batch(arr, X, out, flags)
            per_call.append((time.perf_counter_ns() - t0) / X.shape[0] / 1e3)
    finally:
        if was_enabled:
            gc.enable()
    return float(np.median(per_call))



# ---------------------------------------------------------------------------------------------
# NARX (dynamic) brake ROMs: packed layout in models.rom.narx; one compiled step with a state
# ---------------------------------------------------------------------------------------------
KIND_NARX_PCE = 3
KIND_NARX_FFNN = 4
NARX_KIND_NAMES = {KIND_NARX_PCE: "narx-pce", KIND_NARX_FFNN: "narx-ffnn"}
NARX_VERSION = 1
NARX_HEADER = 12
#: largest degree the compiled PCE step supports (scratch space in the state)
MAX_NARX_DEGREE = 6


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


def check_narx_packed(packed: npt.ArrayLike) -> FloatArray:
    """Validate a packed NARX array (header, length, finite data); return it contiguous."""
    arr = np.ascontiguousarray(packed, dtype=np.float64)
    if arr.ndim != 1 or arr.size < NARX_HEADER:
        raise ValueError(f"packed NARX ROM: expected a 1-D array of at least {NARX_HEADER} "
                         f"values, got shape {arr.shape}")
    kind = int(arr[0])
    if kind not in NARX_KIND_NAMES or arr[0] != kind or arr[1] != NARX_VERSION:
        raise ValueError(f"packed NARX ROM: expected kind in {sorted(NARX_KIND_NAMES)} and "
                         f"version {NARX_VERSION}, got {arr[:2].tolist()}")
    m, size, k = int(arr[7]), int(arr[8]), int(arr[11])
    n_reg = m + 1
    model = size * (n_reg + 1) if kind == KIND_NARX_PCE else size * (n_reg + 2) + 1
    expected = NARX_HEADER + m + 2 * k + model
    if arr[9] != arr.size or arr.size != expected:
        raise ValueError(f"packed NARX ROM: expected length {expected} (header says "
                         f"{float(arr[9]):g}), got {arr.size}")
    if not np.isfinite(arr).all():
        raise ValueError("packed NARX ROM: non-finite values")
    return arr


def narx_state(packed: FloatArray) -> FloatArray:
    """Zeroed state of one brake (the released brake at rest, never slid): m filter states,
    the held friction level (signed M of the last nonzero wheel speed [m]), scratch space."""
    m = int(packed[7])
    return np.zeros(m + 1 + (m + 1) * (MAX_NARX_DEGREE + 1))


@njit(cache=True)
def _pce_map(packed, base, size, n_reg, state, m):
    """PCE sum on the plain Legendre tables in the scratch space ``state[m:]``."""
    deg = MAX_NARX_DEGREE + 1
    total = 0.0
    for t in range(size):
        row = base + t * (n_reg + 1)
        prod = packed[row + n_reg]
        for j in range(n_reg):
            prod *= state[m + j * deg + int(packed[row + j])]
        total += prod
    return total


@njit(cache=True)
def _ffnn_map(packed, base, size, n_reg, z):
    """One-hidden-layer tanh network on the regressors ``z``."""
    w1 = base
    b1 = w1 + size * n_reg
    w2 = b1 + size
    out = packed[w2 + size]
    for h in range(size):
        a = packed[b1 + h]
        for j in range(n_reg):
            a += packed[w1 + h * n_reg + j] * z[j]
        out += packed[w2 + h] * math.tanh(a)
    return out


@njit(cache=True)
def narx_step(packed, state, force, omega):
    """One host step of a NARX brake ROM: update ``state`` in place with ``force`` [N] held,
    return ``(torque [N m], clamped)`` at wheel speed ``omega`` [rad/s].

    ``clamped`` is 1 when an input left the box (clamped to it), -1 for a non-finite input
    (torque NaN: a fault, state untouched), else 0. Allocates nothing.
    """
    if not (math.isfinite(force) and math.isfinite(omega)):
        return math.nan, -1
    clamped = 0
    f_lo, f_hi, w_hi = packed[3], packed[4], packed[6]
    if force < f_lo or force > f_hi:
        force = min(max(force, f_lo), f_hi)
        clamped = 1
    if abs(omega) > w_hi:
        clamped = 1
    m = int(packed[7])
    size = int(packed[8])
    k = int(packed[11])
    n_reg = m + 1
    r0 = force / f_hi
    scratch = state[m + 1:]
    for i in range(m):
        state[i] = packed[NARX_HEADER + i] * state[i] + (1.0 - packed[NARX_HEADER + i]) * r0
    base = NARX_HEADER + m + 2 * k
    if omega != 0.0:  # sliding: the friction level of this speed, kept for a later standstill
        nodes = packed[NARX_HEADER + m:NARX_HEADER + m + k]
        values = packed[NARX_HEADER + m + k:NARX_HEADER + m + 2 * k]
        state[m] = math.copysign(_friction(nodes, values, omega), omega)
    if packed[0] == KIND_NARX_FFNN:
        scratch[0] = 2.0 * r0 - 1.0
        for i in range(m):
            scratch[i + 1] = 2.0 * state[i] - 1.0
        y = _ffnn_map(packed, base, size, n_reg, scratch)
    else:
        last = base + (size - 1) * (n_reg + 1)  # rows are graded: the last has the top degree
        top = 0
        for j in range(n_reg):
            top += int(packed[last + j])
        _legendre_tables(scratch, state, m, r0, top)
        y = _pce_map(packed, base, size, n_reg, scratch, 0)
    if y <= 0.0:
        return 0.0, clamped
    return y * packed[10] * state[m], clamped


@njit(cache=True)
def _legendre_tables(scratch, state, m, r0, top):
    """Plain Legendre P_0..P_top of every regressor (r0, filter states) into ``scratch``."""
    deg = MAX_NARX_DEGREE + 1
    for j in range(m + 1):
        u = 2.0 * (r0 if j == 0 else state[j - 1]) - 1.0
        at = j * deg
        scratch[at] = 1.0
        scratch[at + 1] = u
        for n in range(1, top):
            scratch[at + n + 1] = ((2 * n + 1) * u * scratch[at + n]
                                   - n * scratch[at + n - 1]) / (n + 1)


@njit(cache=True)
def _simulate(packed, X, state, out, flags):
    for i in range(X.shape[0]):
        out[i], flags[i] = narx_step(packed, state, X[i, 0], X[i, 1])


def narx_simulate(packed: npt.ArrayLike, X: npt.ArrayLike,
                  return_clamped: bool = False) -> FloatArray | tuple[FloatArray, IntArray]:
    """Free-run torque [N m] over a sequence ``X`` (n, 2) [N, rad/s] from the released brake."""
    arr = check_narx_packed(packed)
    x = np.ascontiguousarray(X, dtype=np.float64)
    out = np.empty(x.shape[0])
    flags = np.empty(x.shape[0], dtype=np.int64)
    _simulate(arr, x, narx_state(arr), out, flags)
    return (out, flags) if return_clamped else out


def time_narx_us(packed: npt.ArrayLike, *, n_calls: int = 100_000, repeats: int = 7,
                 seed: int = 0, cpu: bool = False) -> float:
    """Median cost of one :func:`narx_step` [us] in a compiled loop, random box inputs.

    Wall-clock time like :func:`time_evaluator_us`; ``cpu=True``: this thread's CPU time
    instead (not inflated when other processes share the cores).
    """
    import gc  # noqa: PLC0415
    import time  # noqa: PLC0415

    arr = check_narx_packed(packed)
    X = np.random.default_rng(seed).uniform(arr[3:7:2], arr[4:7:2], size=(int(n_calls), 2))
    out = np.empty(X.shape[0])
    flags = np.empty(X.shape[0], dtype=np.int64)
    state = narx_state(arr)
    _simulate(arr, X, state, out, flags)
    per_call = []
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(int(repeats)):
            clock = time.thread_time_ns if cpu else time.perf_counter_ns
            t0 = clock()
            _simulate(arr, X, state, out, flags)
            per_call.append((clock() - t0) / X.shape[0] / 1e3)
    finally:
        if was_enabled:
            gc.enable()
    return float(np.median(per_call))
