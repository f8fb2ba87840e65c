"""Real-time evaluator of the static brake ROMs (PCE, FFNN): one flat float64 "packed" array and
one numba kernel. The dynamic (NARX) ROMs have their own format in
:mod:`models.rom.narx_evaluator`.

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
    [13] cutoff         force [N] at or below which the torque is exactly 0 (learned from the
                        design; ignored when has_cutoff is 0)
    [14] has_limits     1 if the output is bounded by the design's observed range, else 0
    [15] out_lo [16] out_hi  output limits [N m] (models.rom.floor.output_limits)
    [17:] data
        PCE:  P rows (a_F, a_w, c) sorted by (a_F, a_w); c = coef * sqrt(2 a_F + 1) sqrt(2 a_w + 1)
              multiplies the *plain* Legendre product P_aF(u_F) P_aw(u_w), evaluated by the
              three-term recurrence (k+1) P_{k+1} = (2k+1) u P_k - k P_{k-1}.
        FFNN: y_lo, y_hi, W1 (H x 2, row-major), b1 (H), W2 (H), b2 (1); inputs mapped to
              [-1, 1] on the design box, output mapped back from [-1, 1] to [y_lo, y_hi].

:func:`check_packed` bounds every field against the basis it describes before any kernel sees
the array (a degree, an index or a size out of range would make the kernel read or loop out of
bounds).

Out-of-box and fault conventions of :func:`evaluate_packed` (``flags``):

* an input outside the design box is clamped to it (bit ``CLAMPED_INPUT``): the ROM never
  extrapolates, the caller counts the clamped steps;
* an output beyond the limits is clamped to them (bit ``CLAMPED_OUTPUT``, a ROM excursion),
  counted by the caller too;
* a non-finite input (NaN, or +-Inf, which :class:`models.errors.NumericalFault` also treats as
  a fault) returns ``torque = NaN`` and ``flags = -1``: the caller must treat it as a
  numerical fault and stop, never continue silently.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
from numba import njit

from models._typing import FloatArray, IntArray
from models.rom.timing import median_call_us

KIND_PCE = 1
KIND_FFNN = 2
KIND_NAMES = {KIND_PCE: "pce", KIND_FFNN: "ffnn"}
PACKED_VERSION = 4
HEADER = 17
#: flag bits of :func:`evaluate_packed` (also of the NARX step)
CLAMPED_INPUT = 1
CLAMPED_OUTPUT = 2
#: largest total degree of a packed PCE (the automatic search stops at 25)
MAX_PCE_DEGREE = 40
#: largest hidden layer of a packed FFNN
MAX_HIDDEN = 1024
#: largest magnitude of any stored number: sums of bounded terms stay finite
MAX_MAGNITUDE = 1.0e100


# ---------------------------------------------------------------------------------------------
# packing (Python side)
# ---------------------------------------------------------------------------------------------
def _header(kind: int, bounds: npt.ArrayLike, size1: int, size2: int, n_data: int,
            floor: float | None = None, cutoff: float | None = None,
            limits: tuple[float, float] | None = None) -> FloatArray:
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
    if limits is not None:
        head[14], head[15], head[16] = 1.0, float(limits[0]), float(limits[1])
    return head


def pack_pce(
    bounds: npt.ArrayLike, multi_indices: npt.ArrayLike, coef: npt.ArrayLike,
    floor: float | None = None,
    cutoff: float | None = None,
    limits: tuple[float, float] | None = None,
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
    limits : (float, float) or None, [N m]
        Output limits (:func:`models.rom.floor.output_limits` of the design's range).

    Returns
    -------
    ndarray, shape (17 + 3 P,)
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
                                   cutoff, limits), data])


def pack_ffnn(
    bounds: npt.ArrayLike,
    y_range: tuple[float, float],
    w1: npt.ArrayLike,
    b1: npt.ArrayLike,
    w2: npt.ArrayLike,
    b2: float,
    floor: float | None = None,
    cutoff: float | None = None,
    limits: tuple[float, float] | None = None,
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
    floor, cutoff, limits :
        As :func:`pack_pce`.

    Returns
    -------
    ndarray, shape (17 + 2 + 4 H + 1,)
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
    return np.concatenate([_header(KIND_FFNN, bounds, hidden, 0, data.size, floor, cutoff,
                                   limits), data])


# ---------------------------------------------------------------------------------------------
# validation (shared with the NARX format)
# ---------------------------------------------------------------------------------------------
def as_real_array(packed: npt.ArrayLike, what: str) -> FloatArray:
    """``packed`` as a contiguous 1-D float64 array; refuses complex, object, bool and text
    dtypes instead of converting them (a complex array would silently lose its imaginary part)."""
    raw = np.asarray(packed)
    if raw.dtype.kind not in "fiu":
        raise ValueError(f"{what}: expected a real (float or integer) array, got dtype "
                         f"{raw.dtype}")
    arr = np.ascontiguousarray(raw, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{what}: expected a 1-D array, got shape {arr.shape}")
    return arr


def int_field(arr: FloatArray, index: int, name: str, lo: int, hi: int, what: str) -> int:
    """Header field ``arr[index]`` as an int, which must be an exact integer in [lo, hi]."""
    value = float(arr[index])
    if not (math.isfinite(value) and value == int(value) and lo <= value <= hi):
        raise ValueError(f"{what}: header field [{index}] {name}: expected an integer in "
                         f"[{lo}, {hi}], got {value!r}")
    return int(value)


def check_head(packed: npt.ArrayLike, what: str, header: int, kinds: Mapping[int, str],
               version: int) -> tuple[FloatArray, int]:
    """``packed`` as a real 1-D array of at least ``header`` values whose field [0] is a kind
    in the (contiguous) ``kinds`` and field [1] the layout ``version``: the checks every packed
    format starts with. Returns the array and its kind."""
    arr = as_real_array(packed, what)
    if arr.size < header:
        raise ValueError(f"{what}: expected a 1-D array of at least {header} values, got shape "
                         f"{arr.shape}")
    kind = int_field(arr, 0, "kind", min(kinds), max(kinds), what)
    if arr[1] != version:
        raise ValueError(f"{what}: expected layout version {version}, got {float(arr[1]):g}")
    return arr, kind


def check_length(arr: FloatArray, at: int, expected: int, what: str) -> None:
    """Header field ``arr[at]`` states the array's length, which must be ``expected`` (the
    length the other header fields imply)."""
    if arr[at] != arr.size or arr.size != expected:
        raise ValueError(f"{what}: expected length {expected} (header says {float(arr[at]):g}), "
                         f"got {arr.size}")


def map_size(arr: FloatArray, at: int, pce: bool, n_reg: int, max_degree: int, max_hidden: int,
             what: str) -> tuple[int, int]:
    """Header field ``arr[at]`` of a dynamic ROM's map of ``n_reg`` regressors: PCE terms (at
    most the total-degree basis up to ``max_degree``) or hidden units (at most ``max_hidden``).
    Returns it and the length of the map's data: rows (indices, coefficient), or W1, b1, W2, b2.
    """
    if pce:
        size = int_field(arr, at, "terms", 1, math.comb(n_reg + max_degree, n_reg), what)
        return size, size * (n_reg + 1)
    size = int_field(arr, at, "hidden units", 1, max_hidden, what)
    return size, size * (n_reg + 2) + 1


def check_magnitudes(values: FloatArray, name: str, what: str) -> None:
    """Every value finite and at most :data:`MAX_MAGNITUDE` in magnitude."""
    bad = ~(np.abs(values) <= MAX_MAGNITUDE)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{what}: {name}: non-finite or too large value "
                         f"{float(values[first])!r} at position {first}; expected finite values "
                         f"of magnitude <= {MAX_MAGNITUDE:g}")


def check_box(arr: FloatArray, what: str) -> None:
    """The design box ``arr[3:7]``: finite, lo < hi."""
    check_magnitudes(arr[3:7], "header fields [3:7] (design box)", what)
    if not (arr[4] > arr[3] and arr[6] > arr[5]):
        raise ValueError(f"{what}: header fields [3:7] (design box): expected lo < hi, got "
                         f"{arr[3:7].tolist()}")


def check_limits(arr: FloatArray, at: int, what: str) -> None:
    """Output limits ``arr[at]`` (flag 0/1), ``arr[at + 1] <= arr[at + 2]``, finite."""
    int_field(arr, at, "has_limits", 0, 1, what)
    check_magnitudes(arr[at + 1:at + 3], f"header fields [{at + 1}:{at + 3}] (output limits)",
                     what)
    if arr[at + 1] > arr[at + 2]:
        raise ValueError(f"{what}: output limits: expected lo <= hi, got "
                         f"{arr[at + 1:at + 3].tolist()}")


def _check_pce_rows(arr: FloatArray, n_terms: int, degree: int, what: str) -> None:
    rows = arr[HEADER:].reshape(n_terms, 3)
    alphas = rows[:, :2]
    if not (np.all(alphas == np.floor(alphas)) and np.all(alphas >= 0)
            and np.all(alphas.sum(axis=1) <= degree)):
        raise ValueError(f"{what}: PCE multi-indices: expected non-negative integers of total "
                         f"degree <= {degree} (header field [8]), got rows outside that set")
    if int(alphas.sum(axis=1).max()) != degree:
        raise ValueError(f"{what}: header field [8] degree {degree}: expected the largest "
                         f"total degree of the terms, got {int(alphas.sum(axis=1).max())}")
    key = alphas[:, 0] * (MAX_PCE_DEGREE + 1) + alphas[:, 1]
    if n_terms > 1 and not np.all(np.diff(key) > 0):
        raise ValueError(f"{what}: PCE multi-indices: expected distinct rows sorted by "
                         f"(a_F, a_w)")


def check_packed(packed: npt.ArrayLike) -> FloatArray:
    """Validate a static packed array completely; return it as contiguous float64.

    Every header field is bounded (kind, version, sizes against :data:`MAX_PCE_DEGREE` and
    :data:`MAX_HIDDEN`, the length they imply, flags 0/1), the PCE multi-indices against the
    degree, and every number against :data:`MAX_MAGNITUDE`.

    Raises
    ------
    ValueError
        Naming the header field, what was expected and what was found.
    """
    arr, kind = check_head(packed, "packed ROM", HEADER, KIND_NAMES, PACKED_VERSION)
    what = f"packed ROM ({KIND_NAMES[kind]})"
    int_field(arr, 2, "n_inputs", 2, 2, what)
    check_box(arr, what)
    if kind == KIND_PCE:
        degree = int_field(arr, 8, "degree", 0, MAX_PCE_DEGREE, what)
        size1 = int_field(arr, 7, "terms", 1, (degree + 1) * (degree + 2) // 2, what)
        expected = HEADER + 3 * size1
    else:
        size1 = int_field(arr, 7, "hidden units", 1, MAX_HIDDEN, what)
        int_field(arr, 8, "size2", 0, 0, what)
        expected = HEADER + 2 + 4 * size1 + 1
    check_length(arr, 9, expected, what)
    int_field(arr, 10, "has_floor", 0, 1, what)
    int_field(arr, 12, "has_cutoff", 0, 1, what)
    check_magnitudes(arr[10:14], "header fields [10:14] (floor, cut-off)", what)
    check_limits(arr, 14, what)
    check_magnitudes(arr[HEADER:], "data", what)
    if kind == KIND_PCE:
        _check_pce_rows(arr, size1, degree, what)
    elif not arr[HEADER + 1] > arr[HEADER]:
        raise ValueError(f"{what}: output scaling: expected y_lo < y_hi, got "
                         f"{arr[HEADER:HEADER + 2].tolist()}")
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
def limit_output(packed: FloatArray, at: int, value: float, flags: int) -> tuple[float, int]:
    """``value`` clamped to the output limits at ``packed[at:at + 3]`` (when set), with
    :data:`CLAMPED_OUTPUT` added to ``flags`` if it was beyond them."""
    if packed[at] != 0.0:
        if value < packed[at + 1]:
            return packed[at + 1], flags | CLAMPED_OUTPUT
        if value > packed[at + 2]:
            return packed[at + 2], flags | CLAMPED_OUTPUT
    return value, flags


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
    flags : int
        0 inside the design box and the output limits; else the bits :data:`CLAMPED_INPUT`
        (an input clamped to the box) and :data:`CLAMPED_OUTPUT` (the output clamped to the
        limits); -1 for a non-finite input.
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
        clamped = CLAMPED_INPUT
    elif force > f_hi:
        force = f_hi
        clamped = CLAMPED_INPUT
    if omega < w_lo:
        omega = w_lo
        clamped = CLAMPED_INPUT
    elif omega > w_hi:
        omega = w_hi
        clamped = CLAMPED_INPUT
    if packed[12] != 0.0 and force <= packed[13]:
        return 0.0, clamped  # the released brake: the design's dead zone, exactly
    u0 = (2.0 * force - (f_lo + f_hi)) / (f_hi - f_lo)
    u1 = (2.0 * omega - (w_lo + w_hi)) / (w_hi - w_lo)
    if packed[0] == KIND_PCE:
        torque = _pce_kernel(packed, u0, u1)
    else:
        torque = _ffnn_kernel(packed, u0, u1)
    if packed[10] != 0.0 and torque < packed[11]:
        torque = packed[11]
    return limit_output(packed, 14, torque, clamped)


@njit(cache=True)
def evaluate_packed_batch(
    packed: FloatArray, X: FloatArray, out: FloatArray, clamped: IntArray
) -> int:
    """Evaluate ``X[i] = (force [N], omega [rad/s])`` into ``out`` [N m] and ``clamped``.

    Returns the number of points with a clamped input (faults, ``clamped == -1``, are not
    counted).
    """
    n_clamped = 0
    for i in range(X.shape[0]):
        t, c = evaluate_packed(packed, X[i, 0], X[i, 1])
        out[i] = t
        clamped[i] = c
        if c > 0 and c & CLAMPED_INPUT:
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
        """Torque [N m] and flags (0, the clamp bits, or -1 on a non-finite input)."""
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
    """Median cost of one :func:`evaluate_packed` call [us], measured inside a compiled loop
    (:func:`models.rom.timing.median_call_us`), ``n_calls`` random points in the design box."""
    arr = check_packed(packed)
    X = np.random.default_rng(seed).uniform(arr[3:7:2], arr[4:7:2], size=(int(n_calls), 2))
    out = np.empty(X.shape[0])
    flags = np.empty(X.shape[0], dtype=np.int64)
    return median_call_us(lambda: evaluate_packed_batch(arr, X, out, flags), X.shape[0],
                          repeats=repeats)
