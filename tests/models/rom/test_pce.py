"""Tests of models.rom.pce: basis, OLS against chaospy, LOO degree choice, moments, Sobol'."""

from __future__ import annotations

import math

import chaospy
import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from models.errors import NotFittedError
from models.rom.pce import PolynomialChaos, legendre_orthonormal, multi_indices
from tests.models.rom._smooth import BOUNDS, smooth_data


@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray]:
    return smooth_data(1, 120)


def test_legendre_orthonormal_under_uniform() -> None:
    u, w = np.polynomial.legendre.leggauss(20)
    table = legendre_orthonormal(u, 8)
    gram = (table * (w / 2.0)[:, None]).T @ table
    np.testing.assert_allclose(gram, np.eye(9), atol=1e-13)


def test_multi_indices_counts() -> None:
    assert multi_indices(2, 5).shape == (math.comb(7, 5), 2)
    assert multi_indices(3, 4).shape == (math.comb(7, 4), 3)
    assert np.all(multi_indices(3, 4)[0] == 0)
    hyper = multi_indices(3, 6, q_norm=0.5)
    assert hyper.shape[0] < math.comb(9, 6)
    assert np.all(np.sum(np.sqrt(hyper), axis=1) ** 2 <= 6 + 1e-9)


@pytest.mark.parametrize("order", [1, 3, 6])
def test_matches_chaospy_coefficients_and_predictions(data, order: int) -> None:
    X, y = data
    pce = PolynomialChaos(BOUNDS, degree=order).fit(X, y)
    dist = chaospy.J(*(chaospy.Uniform(lo, hi) for lo, hi in BOUNDS))
    expansion = chaospy.generate_expansion(order, dist, normed=True)
    model, coeffs = chaospy.fit_regression(expansion, X.T, y, retall=1)
    ours = {tuple(a): c for a, c in zip(pce.multi_indices_.tolist(), pce.coef_, strict=True)}
    assert len(ours) == len(expansion)
    for term, c in zip(expansion, np.asarray(coeffs), strict=True):
        exps = np.asarray(term.exponents)
        lead = tuple(int(v) for v in exps[np.argmax(exps.sum(axis=1))])
        assert ours[lead] == pytest.approx(float(c), rel=1e-8, abs=1e-10 * np.abs(y).max())
    Xt = np.random.default_rng(2).uniform(BOUNDS[:, 0], BOUNDS[:, 1], size=(50, 2))
    np.testing.assert_allclose(pce.predict(Xt), model(*Xt.T), rtol=1e-9, atol=1e-9)


def test_auto_degree_by_corrected_loo(data) -> None:
    X, y = data
    pce = PolynomialChaos(BOUNDS).fit(X, y)
    n_terms = pce.multi_indices_.shape[0]
    assert 2 <= pce.degree_ <= 14
    assert n_terms <= X.shape[0] / 2
    assert pce.loo_error_ == pytest.approx(np.min(pce.loo_path_))
    assert pce.loo_error_ < 1e-3
    capped = PolynomialChaos(BOUNDS, max_degree=2).fit(X, y)
    assert capped.degree_ <= 2


def test_moments_and_sobol_of_polynomial_exact() -> None:
    # y = 1 + 2 x1 + 3 x2^2 + x1 x2 on x1 ~ U(0, 2), x2 ~ U(-1, 3); reference by Gauss quadrature
    bounds = np.array([[0.0, 2.0], [-1.0, 3.0]])

    def f(x1, x2):
        return 1.0 + 2.0 * x1 + 3.0 * x2**2 + x1 * x2

    X = np.random.default_rng(3).uniform(bounds[:, 0], bounds[:, 1], size=(40, 2))
    pce = PolynomialChaos(bounds, degree=3).fit(X, f(X[:, 0], X[:, 1]))
    g, w = np.polynomial.legendre.leggauss(10)
    x1 = 1.0 + g
    x2 = 1.0 + 2.0 * g
    w = w / 2.0
    Y = f(x1[:, None], x2[None, :])
    mean = w @ Y @ w
    var = w @ (Y - mean) ** 2 @ w
    s1 = (w @ ((Y @ w) - mean) ** 2) / var
    s2 = (w @ ((w @ Y) - mean) ** 2) / var
    assert mean == pytest.approx(11.0, rel=1e-13)
    assert pce.mean_ == pytest.approx(mean, rel=1e-12)
    assert pce.variance_ == pytest.approx(var, rel=1e-12)
    np.testing.assert_allclose(pce.sobol_first_, [s1, s2], rtol=1e-11)
    np.testing.assert_allclose(pce.sobol_total_, 1.0 - pce.sobol_first_[::-1], rtol=1e-11)


def test_sobol_ishigami() -> None:
    a, b = 7.0, 0.1
    pi = math.pi
    v1 = 0.5 * (1.0 + b * pi**4 / 5.0) ** 2
    v2 = a**2 / 8.0
    v13 = 8.0 * b**2 * pi**8 / 225.0
    var = v1 + v2 + v13
    bounds = np.array([[-pi, pi]] * 3)
    X = np.random.default_rng(4).uniform(-pi, pi, size=(1500, 3))
    y = np.sin(X[:, 0]) + a * np.sin(X[:, 1]) ** 2 + b * X[:, 2] ** 4 * np.sin(X[:, 0])
    pce = PolynomialChaos(bounds, degree=12).fit(X, y)
    assert pce.mean_ == pytest.approx(a / 2.0, rel=1e-3)
    assert pce.variance_ == pytest.approx(var, rel=1e-3)
    np.testing.assert_allclose(pce.sobol_first_[:2], [v1 / var, v2 / var], rtol=5e-3)
    np.testing.assert_allclose(pce.sobol_total_, [(v1 + v13) / var, v2 / var, v13 / var], rtol=5e-3)
    assert abs(pce.sobol_first_[2]) < 1e-4


def test_sobol_against_chaospy_sens(data) -> None:
    X, y = data
    pce = PolynomialChaos(BOUNDS, degree=4).fit(X, y)
    dist = chaospy.J(*(chaospy.Uniform(lo, hi) for lo, hi in BOUNDS))
    model = chaospy.fit_regression(chaospy.generate_expansion(4, dist, normed=True), X.T, y)
    np.testing.assert_allclose(pce.sobol_first_, chaospy.Sens_m(model, dist), rtol=1e-8)
    np.testing.assert_allclose(pce.sobol_total_, chaospy.Sens_t(model, dist), rtol=1e-8)
    assert pce.mean_ == pytest.approx(float(chaospy.E(model, dist)), rel=1e-10)
    assert pce.variance_ == pytest.approx(float(chaospy.Var(model, dist)), rel=1e-8)


def test_hyperbolic_truncation_fits(data) -> None:
    X, y = data
    full = PolynomialChaos(BOUNDS, degree=8).fit(X, y)
    hyper = PolynomialChaos(BOUNDS, degree=8, q_norm=0.6).fit(X, y)
    assert hyper.multi_indices_.shape[0] < full.multi_indices_.shape[0]


def test_invalid_parameters_listed_together(data) -> None:
    X, y = data
    with pytest.raises(ValueError, match=r"solver.*q_norm.*degree.*bounds"):
        PolynomialChaos(np.zeros((3, 2)), degree=-1, q_norm=2.0, solver="lars").fit(X, y)
    with pytest.raises(ValueError, match="more than n_samples = 5"):
        PolynomialChaos(BOUNDS, degree=4).fit(X[:5], y[:5])


def test_not_fitted_and_width_checks(data) -> None:
    X, y = data
    with pytest.raises(NotFittedError):
        PolynomialChaos(BOUNDS).predict(X)
    pce = PolynomialChaos(BOUNDS, degree=2).fit(X, y)
    with pytest.raises(ValueError, match="features"):
        pce.predict(np.zeros((3, 3)))


@parametrize_with_checks([PolynomialChaos(), PolynomialChaos(degree=2, q_norm=0.8)])
def test_sklearn_compatible(estimator, check) -> None:
    check(estimator)
