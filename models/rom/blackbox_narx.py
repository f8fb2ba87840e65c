"""Dynamic ROMs of any black box: a nonlinear map of filtered input histories (no output feedback).

The brake NARX ROMs (:mod:`models.rom.narx`) are grey: they use the brake's pad clamp force and
friction-curve structure. These use nothing but the inputs and the output of a sequence::

    r_i,k  = clip((u_i,k - lo_i) / (hi_i - lo_i), 0, 1)        every input, scaled to the box
    e_ij,k = a_j e_ij,k-1 + (1 - a_j) r_i,k                    a_j = exp(-h / T_j), j = 1..m
    y_k    = max(floor, y_lo + (f(z_k) + 1) (y_hi - y_lo) / 2)   z_k = 2 (r_k, e_k) - 1

``f`` is a total-degree orthonormal-Legendre expansion (``narx-pce``) or a one-hidden-layer tanh
network (``narx-ffnn``). The filter states start at 0 (every input at its lower bound, held
since ever). Without output feedback a free run cannot diverge and the one-step fit is the
free-run fit. The floor (when the design's output sits exactly at its minimum often enough)
is reproduced exactly, with a censored fit as in :mod:`models.rom.narx`.

Packed layout (float64) for the compiled step :func:`blackbox_narx_step`::

    [0] kind 5 narx-pce / 6 narx-ffnn   [1] BB_NARX_VERSION   [2] d inputs   [3] m filters
    [4] size: PCE terms P / hidden units H   [5] total length   [6] has_floor   [7] floor
    [8] y_lo  [9] y_hi  [10] PCE top degree (0 for FFNN)  [11] 0
    [12:12+2d] lo_0, hi_0, lo_1, hi_1, ...    then the m poles a_j, then
    PCE: P rows (alpha_0..alpha_{n-1}, c) with c scaled for plain Legendre products, n = d(m+1)
    FFNN: W1 (H x n, row-major), b1 (H), W2 (H), b2
Regressor order: input i occupies ``z[i(m+1)]`` (r_i) and ``z[i(m+1) + 1 + j]`` (e_ij).
The state is ``blackbox_narx_state(packed)``: d m filter states, then scratch space. Filter
bank, compiled map, packed map body, censored fit and tanh-layer fit are shared with the brake
NARX ROMs (:mod:`models.rom.narx_common`); the box scaling, the ridge and the floor are these
ROMs' own.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import numpy.typing as npt
from numba import njit
from sklearn.base import BaseEstimator, RegressorMixin

from models._typing import FloatArray, IntArray
from models.rom.evaluator import check_head, check_length, check_magnitudes, int_field, map_size
from models.rom.narx_common import (
    MAX_NARX_DEGREE,
    TABLE,
    censored_fit,
    ffnn_body,
    ffnn_sum,
    filter_poles,
    filter_regressors,
    filter_step,
    fit_tanh_layer,
    free_run,
    legendre_sensitivity,
    legendre_tables,
    pce_body,
    pce_sum,
)
from models.rom.pce import check_fitted, design_matrix, multi_indices

KIND_BB_NARX_PCE = 5
KIND_BB_NARX_FFNN = 6
BB_NARX_KIND_NAMES = {KIND_BB_NARX_PCE: "narx-pce", KIND_BB_NARX_FFNN: "narx-ffnn"}
BB_NARX_VERSION = 1
BB_HEADER = 12
#: filter time constants [s]: from one host step's neighbourhood to a tenth of a second
DEFAULT_TIME_CONSTANTS = (1.0e-3, 1.0e-2, 1.0e-1)
#: the floor is the design minimum when at least this share of the samples sits exactly on it
FLOOR_SHARE = 0.01
#: the most inputs, filters and hidden units a packed array may declare (the state, the
#: scratch space and the exported C are sized by them)
BB_MAX_INPUTS, BB_MAX_FILTERS, BB_MAX_HIDDEN = 64, 16, 256


def floor_from_data(y: FloatArray, share: float = FLOOR_SHARE) -> float | None:
    """The output floor the data shows: its minimum when at least ``share`` of the samples (and
    2) are exactly at it, else None."""
    lo = float(np.min(y))
    hits = int(np.count_nonzero(y == lo))
    return lo if hits >= max(2, math.ceil(share * y.size)) else None


def blackbox_narx_state(packed: FloatArray) -> FloatArray:
    """Zeroed state: d m filter states, then scratch (Legendre tables or regressors)."""
    d, m = int(packed[2]), int(packed[3])
    n_reg = d * (m + 1)
    return np.zeros(d * m + n_reg * TABLE)


@njit(cache=True)
def blackbox_narx_step(packed, state, u):
    """One step: update ``state`` with the inputs ``u`` (d,) held, return ``(y, clamped)``.

    ``clamped`` is 1 when an input left the box (clamped to it), -1 for a non-finite input
    (``y`` NaN, state untouched), else 0. Allocates nothing.
    """
    d = int(packed[2])
    m = int(packed[3])
    size = int(packed[4])
    for i in range(d):
        if not math.isfinite(u[i]):
            return math.nan, -1
    clamped = 0
    n_reg = d * (m + 1)
    poles = BB_HEADER + 2 * d
    scratch = d * m
    for i in range(d):
        lo = packed[BB_HEADER + 2 * i]
        hi = packed[BB_HEADER + 2 * i + 1]
        r = (u[i] - lo) / (hi - lo)
        if r < 0.0:
            r = 0.0
            clamped = 1
        elif r > 1.0:
            r = 1.0
            clamped = 1
        filter_step(packed, poles, m, r, state, i * m, state, scratch + i * (m + 1) * TABLE)
    base = poles + m
    if packed[0] == KIND_BB_NARX_PCE:
        legendre_tables(state, scratch, n_reg, int(packed[10]))
        f = pce_sum(packed, base, size, n_reg, state, scratch)
    else:
        f = ffnn_sum(packed, base, size, n_reg, state, scratch)
    y = packed[8] + 0.5 * (f + 1.0) * (packed[9] - packed[8])
    if packed[6] != 0.0 and y < packed[7]:
        y = packed[7]
    return y, clamped


@njit(cache=True)
def _simulate(packed, U, state, out, flags):
    for k in range(U.shape[0]):
        out[k], flags[k] = blackbox_narx_step(packed, state, U[k])


def check_blackbox_narx_packed(packed: npt.ArrayLike) -> FloatArray:
    """Validate a packed black-box NARX array completely; return it contiguous.

    Neither the compiled step nor its C port checks an index, so every field they index with is
    bounded here: kind, version, inputs <= :data:`BB_MAX_INPUTS`, filters <=
    :data:`BB_MAX_FILTERS`, terms or hidden units, the length they imply, the PCE top degree
    and multi-indices against :data:`MAX_NARX_DEGREE` (the state's scratch space); then the flags,
    the box (lo < hi), the poles in [0, 1] (a stable filter) and every number finite and
    bounded.

    Raises
    ------
    ValueError
        At the first field out of its range: its name, what was expected and what was found.
    """
    what = "packed black-box NARX ROM"
    arr, kind = check_head(packed, what, BB_HEADER, BB_NARX_KIND_NAMES, BB_NARX_VERSION)
    d = int_field(arr, 2, "inputs", 1, BB_MAX_INPUTS, what)
    m = int_field(arr, 3, "filters", 1, BB_MAX_FILTERS, what)
    n_reg = d * (m + 1)
    pce = kind == KIND_BB_NARX_PCE
    size, body = map_size(arr, 4, pce, n_reg, MAX_NARX_DEGREE, BB_MAX_HIDDEN, what)
    check_length(arr, 5, BB_HEADER + 2 * d + m + body, what)
    top = int_field(arr, 10, "top degree", 0, MAX_NARX_DEGREE if pce else 0, what)
    int_field(arr, 6, "has_floor", 0, 1, what)
    int_field(arr, 11, "reserved", 0, 0, what)
    check_magnitudes(arr[6:], "values from field [6]", what)
    _check_blackbox_fields(arr, d, m, what)
    if pce:
        _check_blackbox_rows(arr, BB_HEADER + 2 * d + m, size, n_reg, top, what)
    return arr


def _check_blackbox_fields(arr: FloatArray, d: int, m: int, what: str) -> None:
    """Output scaling y_lo < y_hi, every input box lo < hi, every pole in [0, 1]."""
    if not arr[9] > arr[8]:
        raise ValueError(f"{what}: header fields [8:10] (output scaling): expected y_lo < y_hi, "
                         f"got {arr[8:10].tolist()}")
    box = arr[BB_HEADER:BB_HEADER + 2 * d].reshape(d, 2)
    if not np.all(box[:, 1] > box[:, 0]):
        raise ValueError(f"{what}: input box: expected lo < hi for every input, got "
                         f"{box.tolist()}")
    poles = arr[BB_HEADER + 2 * d:BB_HEADER + 2 * d + m]
    if not np.all((poles >= 0.0) & (poles <= 1.0)):
        raise ValueError(f"{what}: filter poles: expected values in [0, 1], got "
                         f"{poles.tolist()}")


def _check_blackbox_rows(arr: FloatArray, base: int, size: int, n_reg: int, top: int,
                         what: str) -> None:
    """PCE multi-indices: non-negative integers, total degree at most the top degree [10]
    (which the largest one reaches), so every index stays inside the Legendre tables."""
    alphas = arr[base:].reshape(size, n_reg + 1)[:, :n_reg]
    degree = alphas.sum(axis=1)
    if not (np.all(alphas == np.floor(alphas)) and np.all(alphas >= 0)
            and np.all(degree <= top)):
        raise ValueError(f"{what}: PCE multi-indices: expected non-negative integers of total "
                         f"degree <= {top} (header field [10]), got rows outside that set")
    if int(degree.max()) != top:
        raise ValueError(f"{what}: header field [10] top degree {top}: expected the largest "
                         f"total degree of the terms, got {int(degree.max())}")


def blackbox_narx_simulate(packed: npt.ArrayLike, U: npt.ArrayLike, return_clamped: bool = False
                           ) -> FloatArray | tuple[FloatArray, IntArray]:
    """Free-run output over the input sequence ``U`` (n, d) from the zero state."""
    arr = check_blackbox_narx_packed(packed)
    u = np.ascontiguousarray(U, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != int(arr[2]):
        raise ValueError(f"blackbox_narx_simulate: expected U of shape (n, {int(arr[2])}), got "
                         f"{u.shape}")
    return free_run(_simulate, arr, u, blackbox_narx_state(arr), return_clamped)


class _BlackBoxNarx(BaseEstimator, RegressorMixin):
    """Shared fit/predict; subclasses fit and pack the map ``f``."""

    _kind = 0

    def _check(self, X: npt.ArrayLike, owner: str) -> FloatArray:
        x = np.asarray(X, dtype=np.float64)
        b = np.asarray(self.bounds, dtype=np.float64)
        if b.ndim != 2 or b.shape[1] != 2 or not (np.isfinite(b).all() and
                                                  np.all(b[:, 1] > b[:, 0])) \
                or not 1 <= b.shape[0] <= BB_MAX_INPUTS:
            raise ValueError(f"{owner}: bounds: expected 1 to {BB_MAX_INPUTS} rows [lo, hi] "
                             f"with lo < hi, got {self.bounds!r}")
        if x.ndim != 2 or x.shape[1] != b.shape[0] or x.shape[0] < 2 or not np.isfinite(x).all():
            raise ValueError(f"{owner}: expected a finite sequence X of shape (n >= 2, "
                             f"{b.shape[0]}), got {x.shape}")
        T = np.asarray(self.time_constants, dtype=np.float64)
        if T.ndim != 1 or not 1 <= T.size <= BB_MAX_FILTERS or not np.all(T > 0.0):
            raise ValueError(f"{owner}: time_constants: expected 1 to {BB_MAX_FILTERS} positive "
                             f"seconds, got {self.time_constants!r}")
        if not (isinstance(self.step, float) and self.step > 0.0):
            raise ValueError(f"{owner}: step: expected a positive float [s], got {self.step!r}")
        return x

    def _regressors(self, X: FloatArray) -> FloatArray:
        lo, hi = self.bounds_[:, 0], self.bounds_[:, 1]
        r = np.clip((X - lo) / (hi - lo), 0.0, 1.0)
        z: FloatArray = filter_regressors(self.poles_, np.ascontiguousarray(r))
        return z

    def fit(self, X: npt.ArrayLike, y: npt.ArrayLike) -> _BlackBoxNarx:
        """Fit on one time-ordered sequence: inputs ``X`` (n, d) held per ``step``, outputs
        ``y`` (n,) at the step ends, from the box's initial state."""
        x = self._check(X, type(self).__name__ + ".fit")
        t = np.asarray(y, dtype=np.float64).ravel()
        if t.shape != (x.shape[0],) or not np.isfinite(t).all():
            raise ValueError(f"{type(self).__name__}.fit: expected y finite of shape "
                             f"({x.shape[0]},), got {t.shape}")
        self.bounds_ = np.asarray(self.bounds, dtype=np.float64)
        self.poles_ = filter_poles(self.step, self.time_constants)
        lo, hi = float(t.min()), float(t.max())
        self.y_range_ = np.array([lo, hi if hi > lo else lo + 1.0])
        self.floor_ = np.array([np.nan]) if (f := floor_from_data(t)) is None else np.array([f])
        target = 2.0 * (t - self.y_range_[0]) / (self.y_range_[1] - self.y_range_[0]) - 1.0
        t_floor = None if np.isnan(self.floor_[0]) else -1.0 + 2.0 * (
            self.floor_[0] - self.y_range_[0]) / (self.y_range_[1] - self.y_range_[0])
        rows = slice(None, None, int(self.stride))
        self._fit_map(self._regressors(x)[rows], target[rows], t_floor)
        self.n_features_in_ = x.shape[1]
        return self

    def predict(self, X: npt.ArrayLike) -> FloatArray:
        """Free-run output from the zero state (the compiled step, in a loop)."""
        check_fitted(self)
        x = self._check(X, type(self).__name__ + ".predict")
        return cast(FloatArray, blackbox_narx_simulate(self.to_packed(), x))

    def _pack(self, size: int, top: int, data: FloatArray) -> FloatArray:
        d, m = self.bounds_.shape[0], self.poles_.size
        head = np.zeros(BB_HEADER)
        head[0], head[1], head[2], head[3], head[4] = self._kind, BB_NARX_VERSION, d, m, size
        if not np.isnan(self.floor_[0]):
            head[6], head[7] = 1.0, self.floor_[0]
        head[8], head[9], head[10] = self.y_range_[0], self.y_range_[1], top
        body = np.concatenate([self.bounds_.ravel(), self.poles_, data])
        head[5] = BB_HEADER + body.size
        return np.concatenate([head, body])

    def _fit_map(self, Z: FloatArray, target: FloatArray, t_floor: float | None) -> None:
        raise NotImplementedError

    def to_packed(self) -> FloatArray:
        raise NotImplementedError


def _ridge_solve(psi: FloatArray, target: FloatArray, ridge: float) -> FloatArray:
    """Least squares with a Tikhonov term ``ridge * mean(diag(psi^T psi))``."""
    gram = psi.T @ psi
    gram[np.diag_indices_from(gram)] += ridge * float(np.mean(np.diag(gram)))
    return np.asarray(np.linalg.solve(gram, psi.T @ target), dtype=np.float64)


class BlackBoxNarxPCE(_BlackBoxNarx):
    """Legendre expansion of the filtered input histories of any box (module docstring).

    Parameters
    ----------
    bounds : array_like, shape (d, 2)
        Input box ``[[lo, hi], ...]`` in the inputs' units.
    degree : int, default 2
        Total degree (1..6). 2 with ``ridge`` 1e-4: the filtered histories of one input are
        strongly correlated, and an unregularised degree-3 fit that is fine on its design can
        explode on an unseen sequence (measured on a first-order lag: 4.5 % NRMSE on the design,
        2e5 % on the test sequence; degree 2 with ridge 1e-4: 5.9 % and 6.4 %). These defaults
        are for any box; for the brake torque ``bench/narx_selection.py`` chose degree 3 on the
        grey-box filter bank (5 filters, 0.3-30 ms) on held-out validation sequences (mean
        free-run NRMSE 3.46 %, these defaults 5.34 %), and ``bench/narx_accuracy.py`` uses that.
    ridge : float, default 1e-4
        Tikhonov weight relative to the mean diagonal of the normal matrix.
    time_constants : tuple of float, [s]
    step : float, [s]
        Sample time of the sequences (the host step).
    censor_iterations : int
        Active-set iterations of the censored least squares (with a floor).
    stride : int
        The map is fitted on every ``stride``-th sample (the filters see every sample).

    Attributes
    ----------
    alphas_ : ndarray of int64, shape (P, d (m + 1)); coef_ : ndarray, shape (P,)
    bounds_, poles_, y_range_, floor_ (NaN: none) : ndarray
    mean_, variance_, sobol_first_, sobol_total_ :
        Of the map under uniform regressors on [-1, 1] (per regressor).
    """

    _kind = KIND_BB_NARX_PCE

    def __init__(self, bounds: npt.ArrayLike = ((0.0, 1.0),), degree: int = 2,
                 time_constants: tuple[float, ...] = DEFAULT_TIME_CONSTANTS,
                 step: float = 1.0e-4, censor_iterations: int = 8, stride: int = 8,
                 ridge: float = 1.0e-4) -> None:
        self.bounds = bounds
        self.degree = degree
        self.ridge = ridge
        self.time_constants = time_constants
        self.step = step
        self.censor_iterations = censor_iterations
        self.stride = stride

    def _fit_map(self, Z: FloatArray, target: FloatArray, t_floor: float | None) -> None:
        if not (isinstance(self.degree, int) and 1 <= self.degree <= MAX_NARX_DEGREE):
            raise ValueError(f"degree: expected an int in [1, {MAX_NARX_DEGREE}], got "
                             f"{self.degree!r}")
        self.alphas_ = multi_indices(Z.shape[1], self.degree)
        ridge = float(self.ridge)
        self.coef_ = censored_fit(design_matrix(Z, self.alphas_), target, t_floor,
                                  int(self.censor_iterations),
                                  lambda a, b: _ridge_solve(a, b, ridge))
        self.mean_, self.variance_, self.sobol_first_, self.sobol_total_ = \
            legendre_sensitivity(self.coef_, self.alphas_)

    def to_packed(self) -> FloatArray:
        """Packed array for :func:`blackbox_narx_step` (module docstring)."""
        check_fitted(self)
        top = int(self.alphas_.sum(axis=1).max())
        return self._pack(self.alphas_.shape[0], top, pce_body(self.alphas_, self.coef_))


class BlackBoxNarxFFNN(_BlackBoxNarx):
    """One tanh hidden layer on the filtered input histories of any box (module docstring).

    Parameters
    ----------
    bounds, time_constants, step, stride :
        As :class:`BlackBoxNarxPCE`.
    hidden : int, default 16
    max_iter : int, default 400
        L-BFGS iterations on the (censored) squared error. For the brake torque these defaults
        are also the held-out choice of ``bench/narx_selection.py`` (hidden 8, 16 x iterations
        200, 400 on validation sequences: mean free-run NRMSE 4.53 %, the grid's best).
    seed : int, default 0

    Attributes
    ----------
    W1_ (H, n), b1_ (H,), W2_ (H,), b2_ (1,) : ndarray
    bounds_, poles_, y_range_, floor_ : ndarray
    """

    _kind = KIND_BB_NARX_FFNN

    def __init__(self, bounds: npt.ArrayLike = ((0.0, 1.0),), hidden: int = 16,
                 time_constants: tuple[float, ...] = DEFAULT_TIME_CONSTANTS,
                 step: float = 1.0e-4, max_iter: int = 400, seed: int = 0,
                 stride: int = 8) -> None:
        self.bounds = bounds
        self.hidden = hidden
        self.time_constants = time_constants
        self.step = step
        self.max_iter = max_iter
        self.seed = seed
        self.stride = stride

    def _fit_map(self, Z: FloatArray, target: FloatArray, t_floor: float | None) -> None:
        if not (isinstance(self.hidden, int) and 1 <= self.hidden <= BB_MAX_HIDDEN):
            raise ValueError(f"hidden: expected an int in [1, {BB_MAX_HIDDEN}], got "
                             f"{self.hidden!r}")
        self.W1_, self.b1_, self.W2_, self.b2_ = fit_tanh_layer(
            Z, target, self.hidden, self.max_iter, self.seed, t_floor)

    def to_packed(self) -> FloatArray:
        """Packed array for :func:`blackbox_narx_step` (module docstring)."""
        check_fitted(self)
        return self._pack(self.W1_.shape[0], 0,
                          ffnn_body(self.W1_, self.b1_, self.W2_, self.b2_))
