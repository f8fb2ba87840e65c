"""Dynamic brake ROMs ``narx-pce`` and ``narx-ffnn``: a nonlinear map of filtered input lags
for the pad clamp force, times an identified friction curve (docs/rom.md, dynamic ROMs).

Structure (both methods; only the nonlinear map differs)::

    r_0,k = F_k / F_hi                                  lever force, scaled to [0, 1]
    e_i,k = a_i e_i,k-1 + (1 - a_i) r_0,k               i = 1..m, a_i = exp(-h / T_i)
    c_k   = s max(0, f(2 r_k - 1))                      clamp force [N], r_k = (r_0,k, e_k)
    tau_k = c_k mu_k,  mu_k = sign(w_k) M(|w_k|)        M: piecewise-linear friction curve [m]
                       mu_k = mu_k-1 at w_k = 0          (standstill: the level is held)

* ``f`` is a total-degree orthonormal-Legendre expansion (``narx-pce``: the PC-NARX basis of
  Mai, Spiridonova & Sudret 2016, on the regressors instead of raw lags) or a one-hidden-layer
  tanh network (``narx-ffnn``: a NARX network). Its regressors are the input lags compressed
  into a bank of first-order filters (time constants ``T_i`` from 0.3 to 30 ms: the line and
  contact modes to the clearance take-up), so the model's memory is a handful of numbers.
* There is no output feedback: the filters are stable (``0 < a_i < 1``) and ``f`` is evaluated
  on a bounded box, so free-run simulation cannot diverge, and the one-step-ahead fit is the
  free-run fit. The hidden take-up of the running clearance (torque 0 while the piston moves)
  is carried by the filter states, which an output-feedback NARX on the torque cannot see.
* ``max(0, .)`` is the pad's one-sided contact; the fit is censored accordingly (samples with
  a zero clamp force count only where the model predicts a positive one), so the released
  brake is exactly 0 N m: :meth:`fit` checks that ``f`` is negative at the released state.
* ``M`` is fitted by least squares from the design's torque / clamp-force pairs (the FOM's
  LuGre friction settles in tens of microseconds away from standstill, so ``tau = c M(w)`` to
  0.04 %). At standstill (``w = 0`` exactly) the FOM's bristles keep the deflection of the
  last sliding: from the released brake that is none (exactly 0 N m), after a stop while
  braked the stiction torque. The ROM holds the signed friction level of the last nonzero
  speed (initially 0), which reproduces both limits exactly (one more state number).

Training data: :mod:`models.rom.dynamic_design` (the FOM's torque and its pad clamp force,
an internal signal a simulation provides; the ROM then predicts both from the inputs only).
``X`` of :meth:`NarxPCE.fit` / :meth:`predict` is one time-ordered sequence, shape (n, 2):
force [N] and wheel speed [rad/s] held per ``step`` [s]; ``predict`` simulates in free run from
the released brake.

Packed layout and the compiled step :func:`models.rom.narx_evaluator.narx_step`: see
:mod:`models.rom.narx_evaluator`. Filter bank, packed map body, censored fit and tanh-layer fit
are shared with the black-box NARX ROMs (:mod:`models.rom.narx_common`); the force scaling, the
clamp force and the friction curve are the brake's own.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt
from sklearn.base import BaseEstimator, RegressorMixin

from models._typing import FloatArray
from models.rom.floor import output_limits
from models.rom.narx_common import (
    MAX_NARX_DEGREE,
    censored_fit,
    ffnn_body,
    filter_poles,
    filter_regressors,
    fit_tanh_layer,
    legendre_sensitivity,
    pce_body,
)
from models.rom.narx_evaluator import (
    KIND_NARX_FFNN,
    KIND_NARX_PCE,
    NARX_HEADER,
    NARX_VERSION,
    narx_simulate,
)
from models.rom.pce import design_matrix, multi_indices
from models.rom.validation import check_fitted

#: default filter time constants [s]
DEFAULT_TIME_CONSTANTS = (3.0e-4, 1.0e-3, 3.0e-3, 1.0e-2, 3.0e-2)
#: clamp-force samples below this fraction of the scale do not enter the friction-curve fit
_FRICTION_FIT_FRACTION = 0.01


# ---------------------------------------------------------------------------------------------
# the brake's own pieces: friction curve, input checks
# ---------------------------------------------------------------------------------------------
def friction_nodes(w_hi: float) -> FloatArray:
    """Speed nodes of the friction curve [rad/s]: 0, 25 log-spaced to 2 rad/s (Stribeck),
    20 linear to ``w_hi``."""
    return np.concatenate([[0.0], np.geomspace(1.0e-3, 2.0, 25),
                           np.linspace(2.5, w_hi, 20)])


def _hat_matrix(w: FloatArray, nodes: FloatArray) -> FloatArray:
    """Linear-interpolation weights (n, K) of |w| on the nodes (held beyond the last)."""
    a = np.minimum(np.abs(w), nodes[-1])
    i = np.clip(np.searchsorted(nodes, a, side="right") - 1, 0, nodes.size - 2)
    f = (a - nodes[i]) / (nodes[i + 1] - nodes[i])
    out = np.zeros((a.size, nodes.size))
    rows = np.arange(a.size)
    out[rows, i] = 1.0 - f
    out[rows, i + 1] += f
    return out


def fit_friction_curve(omega: FloatArray, clamp: FloatArray, torque: FloatArray,
                       nodes: FloatArray) -> FloatArray:
    """Least-squares node values [m] of ``torque ~ clamp M(omega)`` (samples with a clamp force
    above 1 % of its maximum); nodes never reached keep the nearest fitted value."""
    use = clamp > _FRICTION_FIT_FRACTION * clamp.max()
    A = _hat_matrix(omega[use], nodes) * clamp[use, None]
    values, *_ = np.linalg.lstsq(A, np.abs(torque[use]), rcond=None)
    seen = A.any(axis=0)
    if not seen.any():
        raise ValueError("friction curve: no sample with a clamp force in the design")
    idx = np.flatnonzero(seen)
    curve: FloatArray = np.interp(nodes, nodes[idx], values[idx])
    return curve


def _lstsq(psi: FloatArray, target: FloatArray) -> FloatArray:
    """Plain least squares for the brake's map (the black-box map solves with a ridge instead:
    :class:`models.rom.blackbox_narx.BlackBoxNarxPCE`)."""
    return np.asarray(np.linalg.lstsq(psi, target, rcond=None)[0], dtype=np.float64)


def _check_sequence(X: npt.ArrayLike, owner: str) -> FloatArray:
    x = np.asarray(X, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2 or x.shape[0] < 2:
        raise ValueError(f"{owner}: expected X of shape (n >= 2, 2) [force N, omega rad/s], "
                         f"got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{owner}: X must be finite")
    return x


class _NarxBase(BaseEstimator, RegressorMixin):
    """Shared fit/predict of the two NARX ROMs; subclasses fit and pack the map ``f``."""

    _kind = 0

    def _check_params(self) -> None:
        b = np.asarray(self.bounds, dtype=float)
        if b.shape != (2, 2) or not (np.isfinite(b).all() and np.all(b[:, 1] > b[:, 0])):
            raise ValueError(f"bounds: expected [[F_lo, F_hi], [w_lo, w_hi]], got {self.bounds!r}")
        T = np.asarray(self.time_constants, dtype=float)
        if T.ndim != 1 or T.size < 1 or not np.all(T > 0.0):
            raise ValueError(f"time_constants: expected positive seconds, got "
                             f"{self.time_constants!r}")
        if not (isinstance(self.stride, int) and self.stride >= 1):
            raise ValueError(f"stride: expected an int >= 1, got {self.stride!r}")
        if not (isinstance(self.step, float) and self.step > 0.0):
            raise ValueError(f"step: expected a positive float [s], got {self.step!r}")

    def _regressors(self, force: FloatArray) -> FloatArray:
        """Scaled regressors on [-1, 1], shape (n, m + 1)."""
        lo, hi = self.bounds_[0]
        r0 = np.clip(force, lo, hi) / hi
        scaled: FloatArray = filter_regressors(self.poles_,
                                               np.ascontiguousarray(r0).reshape(-1, 1))
        return scaled

    def fit(self, X: npt.ArrayLike, y: npt.ArrayLike, *, clamp: npt.ArrayLike) -> _NarxBase:
        """Fit on one time-ordered design sequence.

        Parameters
        ----------
        X : array_like, shape (n, 2)
            Force [N] and wheel speed [rad/s], held per ``step``.
        y : array_like, shape (n,)
            FOM brake torque at the end of each step [N m].
        clamp : array_like, shape (n,)
            FOM pad clamp force [N] (the identified internal signal).
        """
        self._check_params()
        x = _check_sequence(X, type(self).__name__ + ".fit")
        tau = np.asarray(y, dtype=float).ravel()
        c = np.asarray(clamp, dtype=float).ravel()
        if tau.shape != (x.shape[0],) or c.shape != (x.shape[0],):
            raise ValueError("fit: y and clamp must have one value per row of X")
        self.bounds_ = np.asarray(self.bounds, dtype=float)
        self.poles_ = filter_poles(self.step, self.time_constants)
        self.scale_ = float(c.max())
        self.output_range_ = np.array([float(tau.min()), float(tau.max())])
        self.nodes_ = friction_nodes(float(self.bounds_[1, 1]))
        self.friction_ = fit_friction_curve(x[:, 1], c, tau, self.nodes_)
        t0 = time.perf_counter()
        rows = slice(None, None, int(self.stride))  # filters run on every sample
        self._fit_map(self._regressors(x[:, 0])[rows], c[rows] / self.scale_)
        self.fit_s_ = time.perf_counter() - t0
        released = float(self._map(-np.ones((1, self.poles_.size + 1)))[0])
        if released >= 0.0:
            raise ValueError(f"{type(self).__name__}.fit: the map is {released:g} >= 0 at the "
                             "released state, so the released brake would not be exact")
        self.n_features_in_ = 2
        return self

    def predict(self, X: npt.ArrayLike) -> FloatArray:
        """Free-run torque [N m] from the released brake (the compiled step, in a loop)."""
        check_fitted(self)
        x = _check_sequence(X, type(self).__name__ + ".predict")
        tau, _ = narx_simulate(self.to_packed(), x, return_clamped=True)
        return tau

    def predict_clamp(self, X: npt.ArrayLike) -> FloatArray:
        """Clamp force [N] of the map, vectorised (for diagnostics)."""
        check_fitted(self)
        x = _check_sequence(X, type(self).__name__ + ".predict_clamp")
        return self.scale_ * np.maximum(0.0, self._map(self._regressors(x[:, 0])))

    def _pack_head(self, size: int, data: FloatArray) -> FloatArray:
        m = self.poles_.size
        k = self.nodes_.size
        head = np.zeros(NARX_HEADER)
        head[0], head[1], head[2] = self._kind, NARX_VERSION, 2
        head[3:7] = self.bounds_.ravel()
        head[7], head[8] = m, size
        head[10], head[11] = self.scale_, k
        head[12] = 1.0
        head[13:15] = output_limits(self.output_range_)
        body = np.concatenate([self.poles_, self.nodes_, self.friction_, data])
        head[9] = NARX_HEADER + body.size
        return np.concatenate([head, body])

    def _fit_map(self, R: FloatArray, target: FloatArray) -> None:
        raise NotImplementedError

    def _map(self, R: FloatArray) -> FloatArray:
        raise NotImplementedError


# ---------------------------------------------------------------------------------------------
# narx-pce
# ---------------------------------------------------------------------------------------------
class NarxPCE(_NarxBase):
    """PC-NARX brake ROM: Legendre expansion of the filtered input lags (module docstring).

    Parameters
    ----------
    bounds : array_like, shape (2, 2)
        ``[[F_lo, F_hi], [w_lo, w_hi]]`` [N], [rad/s].
    degree : int
        Total degree of the expansion (1..6). 3 (84 terms in 6 regressors), chosen on held-out
        validation sequences by ``bench/narx_selection.py`` (free-run torque NRMSE on dynamic
        sequences of seeds 101-103, disjoint from every reported manoeuvre and test sequence;
        mean over both brakes 2.70 %, degree 2 3.05 %, degree 4 2.73 % at 2.9x the fit time).
    time_constants : tuple of float
        Filter time constants [s].
    step : float
        Sample time [s] (the host step).
    censor_iterations : int
        Active-set iterations of the censored least squares.
    stride : int
        The map is fitted on every ``stride``-th sample (the filters see every sample).

    Attributes
    ----------
    alphas_ : ndarray of int, shape (P, m + 1)
    coef_ : ndarray, shape (P,)
        Orthonormal-Legendre coefficients of the scaled clamp force.
    poles_, nodes_, friction_ : ndarray
        Filter poles, friction-curve nodes [rad/s] and values [m].
    scale_ : float
        Clamp-force scale [N].
    output_range_ : ndarray, shape (2,), [N m]
        Observed torque range of the design (the packed step's limits, widened by
        :data:`models.rom.floor.OUTPUT_MARGIN`).
    mean_, variance_, sobol_first_, sobol_total_ :
        Moments and Sobol' indices of the map under uniform regressors on [-1, 1].
    """

    _kind = KIND_NARX_PCE

    def __init__(self, bounds: npt.ArrayLike = ((0.0, 50.0), (0.0, 51.3)), degree: int = 3,
                 time_constants: tuple[float, ...] = DEFAULT_TIME_CONSTANTS, step: float = 1e-4,
                 censor_iterations: int = 8, stride: int = 4) -> None:
        self.bounds = bounds
        self.degree = degree
        self.time_constants = time_constants
        self.step = step
        self.censor_iterations = censor_iterations
        self.stride = stride

    def _fit_map(self, R: FloatArray, target: FloatArray) -> None:
        if not (isinstance(self.degree, int) and 1 <= self.degree <= MAX_NARX_DEGREE):
            raise ValueError(f"degree: expected an int in [1, {MAX_NARX_DEGREE}], got "
                             f"{self.degree!r}")
        self.alphas_ = multi_indices(R.shape[1], self.degree)
        # the pad's contact: a released sample (target 0) is on the floor 0 of max(0, f)
        self.coef_ = censored_fit(design_matrix(R, self.alphas_), target, 0.0,
                                  int(self.censor_iterations), _lstsq)
        self.mean_, self.variance_, self.sobol_first_, self.sobol_total_ = \
            legendre_sensitivity(self.coef_, self.alphas_)

    def _map(self, R: FloatArray) -> FloatArray:
        return design_matrix(R, self.alphas_) @ self.coef_

    def to_packed(self) -> FloatArray:
        """Packed array for :func:`models.rom.narx_evaluator.narx_step`."""
        check_fitted(self)
        return self._pack_head(self.alphas_.shape[0], pce_body(self.alphas_, self.coef_))


# ---------------------------------------------------------------------------------------------
# narx-ffnn
# ---------------------------------------------------------------------------------------------
class NarxFFNN(_NarxBase):
    """NARX-network brake ROM: one tanh hidden layer on the filtered input lags.

    Parameters
    ----------
    bounds, time_constants, step :
        As :class:`NarxPCE`.
    hidden : int
        Hidden tanh units. 8 with ``max_iter`` 400, chosen on held-out validation sequences by
        ``bench/narx_selection.py`` (as :class:`NarxPCE`: mean free-run torque NRMSE 2.83 %;
        16 units / 400 iterations 2.87 % at 1.7x the fit time, 200 iterations 3.05 % (8 units)
        and 3.10 % (16)).
    max_iter : int
        L-BFGS iterations on the censored squared error (400: see ``hidden``).
    seed : int
        Initial weights.
    stride : int
        As :class:`NarxPCE`.

    Attributes
    ----------
    W1_ (H, m + 1), b1_ (H,), W2_ (H,), b2_ (scalar array) : ndarray
        Network of the scaled clamp force.
    poles_, nodes_, friction_, scale_ :
        As :class:`NarxPCE`.
    """

    _kind = KIND_NARX_FFNN

    def __init__(self, bounds: npt.ArrayLike = ((0.0, 50.0), (0.0, 51.3)), hidden: int = 8,
                 time_constants: tuple[float, ...] = DEFAULT_TIME_CONSTANTS, step: float = 1e-4,
                 max_iter: int = 400, seed: int = 0, stride: int = 4) -> None:
        self.bounds = bounds
        self.hidden = hidden
        self.time_constants = time_constants
        self.step = step
        self.max_iter = max_iter
        self.seed = seed
        self.stride = stride

    def _fit_map(self, R: FloatArray, target: FloatArray) -> None:
        # censored at the pad's contact: the clamp force is max(0, f)
        self.W1_, self.b1_, self.W2_, self.b2_ = fit_tanh_layer(
            R, target, self.hidden, self.max_iter, self.seed, 0.0)

    def _map(self, R: FloatArray) -> FloatArray:
        mapped: FloatArray = np.tanh(R @ self.W1_.T + self.b1_) @ self.W2_ + self.b2_[0]
        return mapped

    def to_packed(self) -> FloatArray:
        """Packed array for :func:`models.rom.narx_evaluator.narx_step`."""
        check_fitted(self)
        return self._pack_head(self.hidden, ffnn_body(self.W1_, self.b1_, self.W2_, self.b2_))
