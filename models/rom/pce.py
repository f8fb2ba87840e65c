"""Polynomial chaos expansion on uniform inputs: orthonormal Legendre basis, OLS, corrected LOO."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import numpy.typing as npt
from sklearn.base import BaseEstimator, RegressorMixin

from models._typing import FloatArray, IntArray
from models.rom.box import bounds_problems, resolve_bounds, to_unit_box
from models.rom.floor import active_mask, apply_floor, check_cutoff, live_mask, output_limits
from models.rom.validation import check_fitted, validated_x, validated_xy

#: hard ceiling on the automatic degree search when ``max_degree`` is None
DEFAULT_MAX_DEGREE = 25
#: the automatic search admits a degree only while ``P <= n_samples * MAX_TERMS_RATIO``
MAX_TERMS_RATIO = 0.5
#: the automatic search stops after this many degrees in a row without improvement
PATIENCE = 2


# ---------------------------------------------------------------------------------------------
# basis
# ---------------------------------------------------------------------------------------------
def _compositions(n_dims: int, max_total: int) -> Iterator[tuple[int, ...]]:
    """All multi-indices of ``n_dims`` non-negative ints with sum <= ``max_total``."""
    if n_dims == 1:
        for k in range(max_total + 1):
            yield (k,)
        return
    for k in range(max_total + 1):
        for rest in _compositions(n_dims - 1, max_total - k):
            yield (k, *rest)


def multi_indices(n_dims: int, degree: int, q_norm: float = 1.0) -> IntArray:
    """Truncation set ``{alpha : ||alpha||_q <= degree}``, graded then lexicographic.

    Parameters
    ----------
    n_dims : int
        Number of inputs M.
    degree : int
        Total degree p (``q_norm = 1`` gives the standard ``P = C(M+p, p)`` terms).
    q_norm : float, default 1.0
        Hyperbolic truncation ``(sum alpha_i^q)^(1/q) <= p`` with ``0 < q <= 1``.

    Returns
    -------
    ndarray of int64, shape (P, n_dims)
        Row 0 is the constant term (all zeros).
    """
    rows = [
        a
        for a in _compositions(n_dims, degree)
        if q_norm >= 1.0 or sum(float(ai) ** q_norm for ai in a) ** (1.0 / q_norm) <= degree + 1e-9
    ]
    rows.sort(key=lambda a: (sum(a), tuple(-ai for ai in a)))
    return np.asarray(rows, dtype=np.int64).reshape(-1, n_dims)


def legendre_orthonormal(u: FloatArray, degree: int) -> FloatArray:
    """Orthonormal Legendre polynomials ``sqrt(2k+1) P_k(u)`` for ``k = 0..degree``.

    Orthonormal with respect to the uniform probability density on [-1, 1].

    Parameters
    ----------
    u : ndarray, shape (n,), [-]
        Standardised abscissas.
    degree : int
        Highest degree.

    Returns
    -------
    ndarray, shape (n, degree + 1)
    """
    u = np.asarray(u, dtype=np.float64)
    out = np.empty((u.shape[0], degree + 1))
    out[:, 0] = 1.0
    if degree >= 1:
        out[:, 1] = u
    for k in range(1, degree):
        # (k+1) P_{k+1} = (2k+1) u P_k - k P_{k-1}
        out[:, k + 1] = ((2 * k + 1) * u * out[:, k] - k * out[:, k - 1]) / (k + 1)
    out *= np.sqrt(2.0 * np.arange(degree + 1) + 1.0)
    return out


def design_matrix(u: FloatArray, alphas: IntArray) -> FloatArray:
    """Basis matrix ``Psi[j, k] = prod_i L_{alpha_k,i}(u_j,i)``, shape (n, P)."""
    degree = int(alphas.max()) if alphas.size else 0
    psi = np.ones((u.shape[0], alphas.shape[0]))
    for i in range(u.shape[1]):
        table = legendre_orthonormal(u[:, i], degree)
        psi *= table[:, alphas[:, i]]
    return psi


def _ols_with_loo(
    psi: FloatArray, y: FloatArray
) -> tuple[FloatArray, float, float, int]:
    """OLS coefficients, relative LOO error, corrected relative LOO error, numerical rank.

    The LOO residuals are analytic, ``(y - Psi c) / (1 - h)`` with ``h`` the hat-matrix diagonal;
    the correction is Chapelle et al. (2002) as used by Blatman & Sudret (2011):
    ``T(P, N) = N / (N - P) * (1 + tr((Psi^T Psi)^-1))``.
    """
    n, n_terms = psi.shape
    u_mat, s, vt = np.linalg.svd(psi, full_matrices=False)
    tol = s[0] * max(n, n_terms) * np.finfo(np.float64).eps if s.size else 0.0
    keep = s > tol
    rank = int(np.count_nonzero(keep))
    u_k, s_k, vt_k = u_mat[:, keep], s[keep], vt[keep]
    coef = vt_k.T @ ((u_k.T @ y) / s_k)
    resid = y - psi @ coef
    h = np.einsum("ij,ij->i", u_k, u_k)
    var_y = float(np.var(y))
    denom = var_y if var_y > 0.0 else 1.0
    one_minus_h = 1.0 - h
    if rank < n_terms or n <= n_terms or np.any(one_minus_h <= 1e-12):
        return coef, math.inf, math.inf, rank
    loo = float(np.mean((resid / one_minus_h) ** 2)) / denom
    correction = n / (n - n_terms) * (1.0 + float(np.sum(1.0 / s_k**2)))
    return coef, loo, loo * correction, rank


def sobol_indices(
    coef: FloatArray, alphas: IntArray
) -> tuple[float, float, FloatArray, FloatArray]:
    """Mean, variance, first-order and total Sobol' indices from orthonormal coefficients.

    Exact for an orthonormal basis: the variance is the sum of the squared non-constant
    coefficients, a first-order index the share of the terms in one input only, a total index
    the share of every term the input appears in.
    """
    const = np.all(alphas == 0, axis=1)
    mean = float(np.sum(coef[const]))
    c2 = np.where(const, 0.0, coef**2)
    variance = float(np.sum(c2))
    n_dims = alphas.shape[1]
    first = np.zeros(n_dims)
    total = np.zeros(n_dims)
    if variance > 0.0:
        active = alphas > 0
        only = active & (np.sum(active, axis=1, keepdims=True) == 1)
        for i in range(n_dims):
            first[i] = np.sum(c2[only[:, i]]) / variance
            total[i] = np.sum(c2[active[:, i]]) / variance
    return mean, variance, first, total


# ---------------------------------------------------------------------------------------------
# estimator
# ---------------------------------------------------------------------------------------------
class PolynomialChaos(RegressorMixin, BaseEstimator):
    """Regression PCE on independent uniform inputs (orthonormal Legendre basis, OLS).

    Parameters
    ----------
    bounds : array_like of shape (n_features, 2) or None, default None
        ``[[lo_0, hi_0], ...]`` of the uniform marginals, in the inputs' units (for the brakes
        ``[[F_lo, F_hi], [w_lo, w_hi]]`` in N and rad/s). This is also the design box that the
        compiled evaluator clamps to. None takes the column-wise range of the training ``X``.
    degree : int or None, default None
        Total degree p. None picks p by the smallest corrected leave-one-out error among the
        degrees with ``P <= n_samples / 2`` terms (and ``p <= max_degree``).
    q_norm : float, default 1.0
        Hyperbolic truncation ``||alpha||_q <= p``; 1.0 is the standard total-degree set.
    max_degree : int or None, default None
        Upper bound of the automatic search (None: 25). Ignored when ``degree`` is given.
    solver : {"ols"}, default "ols"
        Coefficient solver: ordinary least squares (SVD-based ``lstsq``).
    output_floor : float or None, default None
        Fit only the samples with ``y > output_floor`` and predict ``max(output_floor, PCE)``
        (a dead zone reproduced exactly, see :mod:`models.rom.floor`). The moments and Sobol'
        indices are then those of the polynomial, i.e. of the active map.
    input_cutoff : float or None, default None
        Dead zone on the first input [its unit, N for the brakes]: where ``X[:, 0] <=
        input_cutoff`` the output is exactly 0 and those samples are not fitted (the released
        brake; :func:`models.rom.floor.learn_input_cutoff` learns it from the design).

    Attributes
    ----------
    coef_ : ndarray, shape (P,), [unit of y]
        Coefficients of the orthonormal basis, in the order of ``multi_indices_``.
    multi_indices_ : ndarray of int64, shape (P, n_features)
    degree_ : int
        Selected (or given) total degree.
    loo_error_ : float
        Corrected leave-one-out error relative to ``var(y)`` (absolute if y is constant).
    loo_path_ : ndarray, shape (n_degrees_tried,)
        Corrected relative LOO error per degree 0, 1, ... (inf where inadmissible).
    bounds_ : ndarray, shape (n_features, 2)
    n_features_in_ : int
    mean_ : float
        Mean of the model output under the uniform input distribution, ``coef_[0]``.
    variance_ : float
        Output variance, sum of the squared non-constant coefficients.
    sobol_first_ : ndarray, shape (n_features,)
        First-order Sobol' indices.
    sobol_total_ : ndarray, shape (n_features,)
        Total Sobol' indices.
    output_range_ : ndarray, shape (2,), [unit of y]
        Observed output range of the training data; the packed evaluator clamps to it widened
        by :data:`models.rom.floor.OUTPUT_MARGIN` and counts the clamped calls.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform([0.0, 0.0], [50.0, 51.3], size=(60, 2))
    >>> y = 0.1 * X[:, 0] * (1.0 + 0.01 * X[:, 1])
    >>> pce = PolynomialChaos([[0.0, 50.0], [0.0, 51.3]], degree=2).fit(X, y)
    >>> bool(np.allclose(pce.predict(X), y))
    True
    """

    def __init__(
        self,
        bounds: npt.ArrayLike | None = None,
        degree: int | None = None,
        q_norm: float = 1.0,
        max_degree: int | None = None,
        solver: str = "ols",
        output_floor: float | None = None,
        input_cutoff: float | None = None,
    ) -> None:
        self.bounds = bounds
        self.degree = degree
        self.q_norm = q_norm
        self.max_degree = max_degree
        self.solver = solver
        self.output_floor = output_floor
        self.input_cutoff = input_cutoff

    # -- validation ---------------------------------------------------------------------------
    def _check_params(self, n_features: int) -> list[str]:
        problems = []
        if self.solver != "ols":
            problems.append(f"solver: expected 'ols', got {self.solver!r}")
        if not (isinstance(self.q_norm, (int, float)) and 0.0 < float(self.q_norm) <= 1.0):
            problems.append(f"q_norm: expected a float in (0, 1], got {self.q_norm!r}")
        for name in ("degree", "max_degree"):
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0
            ):
                problems.append(f"{name}: expected None or an int >= 0, got {value!r}")
        problems += bounds_problems(self.bounds, n_features)
        return problems

    def _standardise(self, X: FloatArray) -> FloatArray:
        return to_unit_box(X, self.bounds_)

    # -- sklearn API ----------------------------------------------------------------------------
    def fit(self, X: npt.ArrayLike, y: npt.ArrayLike) -> PolynomialChaos:
        """Fit the coefficients (and the degree when ``degree`` is None).

        Parameters
        ----------
        X : array_like, shape (n_samples, n_features), [input units]
        y : array_like, shape (n_samples,), [output unit]

        Returns
        -------
        self

        Raises
        ------
        ValueError
            Invalid parameters (all listed at once), bad data, or a fixed ``degree`` with more
            terms than samples.
        """
        X, y = validated_xy(self, X, y)
        n, m = X.shape
        problems = self._check_params(m)
        if problems:
            raise ValueError("PolynomialChaos: invalid parameters: " + "; ".join(problems))
        check_cutoff(self.input_cutoff, "PolynomialChaos")
        self.bounds_ = resolve_bounds(self.bounds, X)
        active = active_mask(y, self.output_floor, "PolynomialChaos",
                             live_mask(X, self.input_cutoff))
        self.output_range_ = np.array([float(y.min()), float(y.max())])
        X, y = X[active], y[active]
        n = X.shape[0]
        u = self._standardise(X)
        q = float(self.q_norm)
        if self.degree is not None:
            alphas = multi_indices(m, int(self.degree), q)
            if alphas.shape[0] > n:
                raise ValueError(
                    f"PolynomialChaos: degree={self.degree} gives P={alphas.shape[0]} terms, "
                    f"more than n_samples = {n}; lower the degree or add samples"
                )
            coef, _, loo_c, _ = _ols_with_loo(design_matrix(u, alphas), y)
            path = [loo_c]
            degree = int(self.degree)
        else:
            cap = DEFAULT_MAX_DEGREE if self.max_degree is None else int(self.max_degree)
            alphas = multi_indices(m, 0, q)
            coef, _, loo_c, _ = _ols_with_loo(design_matrix(u, alphas), y)
            path, degree, since_best = [loo_c], 0, 0
            for p in range(1, cap + 1):
                alphas_p = multi_indices(m, p, q)
                if alphas_p.shape[0] > MAX_TERMS_RATIO * n:
                    break
                coef_p, _, loo_p, _ = _ols_with_loo(design_matrix(u, alphas_p), y)
                path.append(loo_p)
                if loo_p < loo_c:
                    loo_c, degree, coef, alphas, since_best = loo_p, p, coef_p, alphas_p, 0
                else:
                    since_best += 1
                    if since_best >= PATIENCE:
                        break
        self.coef_ = np.asarray(coef, dtype=np.float64)
        self.multi_indices_ = alphas
        self.degree_ = degree
        self.loo_error_ = float(loo_c)
        self.loo_path_ = np.asarray(path, dtype=np.float64)
        self._set_sensitivity()
        return self

    def _set_sensitivity(self) -> None:
        mean, var, first, total = sobol_indices(self.coef_, self.multi_indices_)
        self.mean_ = mean
        self.variance_ = var
        self.sobol_first_ = first
        self.sobol_total_ = total

    def predict(self, X: npt.ArrayLike) -> FloatArray:
        """Evaluate the expansion.

        Parameters
        ----------
        X : array_like, shape (n_samples, n_features), [input units]

        Returns
        -------
        ndarray, shape (n_samples,), [output unit]

        Raises
        ------
        models.rom.validation.RomNotFittedError
            Before ``fit`` (a :class:`models.errors.NotFittedError`).
        """
        check_fitted(self)
        X = validated_x(self, X)
        raw = design_matrix(self._standardise(X), self.multi_indices_) @ self.coef_
        return apply_floor(raw, self.output_floor, live_mask(X, self.input_cutoff))

    def to_packed(self) -> FloatArray:
        """Flat float64 array for :func:`models.rom.evaluator.evaluate_packed` (2 inputs only)."""
        from models.rom.evaluator import pack_pce  # noqa: PLC0415  (evaluator owns the format)

        check_fitted(self)
        return pack_pce(self.bounds_, self.multi_indices_, self.coef_, self.output_floor,
                        self.input_cutoff, output_limits(self.output_range_))
