"""Tests of models.rom.ffnn: trainbr accuracy, gamma, reproducibility, sklearn API."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.utils.estimator_checks import parametrize_with_checks

from models.errors import NotFittedError
from models.rom.ffnn import BayesianFFNN
from models.rom.metrics import nrmse_pct
from tests.models.rom._smooth import BOUNDS, smooth, smooth_data

torch.set_num_threads(1)

@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray]:
    return smooth_data(5, 200)


@pytest.fixture(scope="module")
def fitted(data) -> BayesianFFNN:
    X, y = data
    return BayesianFFNN(hidden_range=(3, 8), n_init=2, max_epochs=150, bounds=BOUNDS).fit(X, y)


def test_recovers_smooth_function(fitted) -> None:
    Xt = np.random.default_rng(6).uniform(BOUNDS[:, 0], BOUNDS[:, 1], size=(2000, 2))
    assert nrmse_pct(smooth(Xt), fitted.predict(Xt)) < 1.0
    assert fitted.test_error_ < 1.0
    assert fitted.val_error_ < 1.0
    assert fitted.hidden_ in range(3, 9)
    assert fitted.val_errors_.shape == (6, 2)
    assert fitted.val_error_ == pytest.approx(np.min(fitted.val_errors_))


def test_bayesian_hyperparameters(fitted) -> None:
    assert 0.0 < fitted.gamma_ < fitted.n_weights_
    assert fitted.n_weights_ == fitted.hidden_ * 4 + 1
    assert fitted.alpha_ > 0.0
    assert fitted.beta_ > 0.0
    assert 1 <= fitted.epochs_ <= 150


def test_reproducible_with_seed(data) -> None:
    X, y = data
    kw = {"hidden": 4, "n_init": 2, "max_epochs": 40, "seed": 3}
    a = BayesianFFNN(**kw).fit(X, y)
    b = BayesianFFNN(**kw).fit(X, y)
    np.testing.assert_array_equal(a.W1_, b.W1_)
    np.testing.assert_array_equal(a.predict(X), b.predict(X))
    c = BayesianFFNN(**{**kw, "seed": 4}).fit(X, y)
    assert not np.array_equal(a.W1_, c.W1_)


def test_fixed_hidden_size(data) -> None:
    X, y = data
    m = BayesianFFNN(hidden=5, n_init=1, max_epochs=20).fit(X, y)
    assert m.hidden_ == 5
    assert m.W1_.shape == (5, 2)
    assert m.hidden_candidates_.tolist() == [5]


def test_padding_does_not_change_a_network(data) -> None:
    # trained alone or padded next to a larger network: the same trajectory
    X, y = data
    alone = BayesianFFNN(hidden=3, n_init=1, max_epochs=30).fit(X, y)
    est = BayesianFFNN(hidden_range=(3, 6), n_init=1, max_epochs=30)
    est.fit(X, y)
    assert est.val_errors_[0, 0] == pytest.approx(alone.val_error_, rel=1e-6)


def test_torch_module_matches_predict(fitted, data) -> None:
    X, _ = data
    with torch.no_grad():
        out = fitted.to_torch()(torch.from_numpy(X)).numpy()[:, 0]
    np.testing.assert_allclose(out, fitted.predict(X), rtol=1e-12, atol=1e-12)


def test_invalid_parameters_listed_together(data) -> None:
    X, y = data
    with pytest.raises(ValueError, match=r"hidden_range.*n_init.*val_fraction.*mu_max"):
        BayesianFFNN(hidden_range=(5, 2), n_init=0, val_fraction=0.8, test_fraction=0.5,
                     mu_max=-1.0).fit(X, y)
    with pytest.raises(ValueError, match="n_samples = 2"):
        BayesianFFNN(hidden=2).fit(X[:2], y[:2])


def test_not_fitted() -> None:
    with pytest.raises(NotFittedError):
        BayesianFFNN().predict(np.zeros((2, 2)))


@parametrize_with_checks([BayesianFFNN(hidden=3, n_init=1, max_epochs=30)])
def test_sklearn_compatible(estimator, check) -> None:
    check(estimator)


def _foresee_hagan_1997(u, t, w1, b1, w2, b2, epochs):
    """Bayesian regularisation as published, transcribed step by step (for cross-checking).

    Foresee & Hagan 1997, "Gauss-Newton approximation to Bayesian learning", section 3, with
    MacKay 1992's re-estimation formulas and MATLAB trainbr's documented choices:

    0. F(w) = beta E_D + alpha E_W, E_D = sum of squared errors, E_W = sum of squared weights.
       Initialise as trainbr: gamma = N, alpha = gamma / (2 E_W(w0)), beta = (n - gamma) /
       (2 E_D(w0)) (the paper starts from alpha = 0, beta = 1; trainbr does not).
    1. One Levenberg-Marquardt step on F: the gradient g = 2 beta J^T e + 2 alpha w and the
       Gauss-Newton Hessian H = 2 beta J^T J + 2 alpha I at the current weights; the trial
       w - (H + 2 mu I)^-1 g is accepted when F falls (mu /= 10), else mu *= 10 and retried.
    2. At the accepted weights: H(w) = 2 beta J(w)^T J(w) + 2 alpha I (J recomputed there),
       gamma = N - 2 alpha tr(H^-1).
    3. alpha = gamma / (2 E_W(w)), beta = (n - gamma) / (2 E_D(w)); back to 1.
    """
    hid, m = w1.shape
    w = np.concatenate([w1.ravel(), b1, w2, [b2]])
    big_n, n = w.size, t.size

    def errors(w):
        hidden = np.tanh(u @ w[: hid * m].reshape(hid, m).T + w[hid * m : hid * m + hid])
        return hidden @ w[hid * m + hid : hid * m + 2 * hid] + w[-1] - t, hidden

    def jacobian(w):  # finite differences would do too; the chain rule written out
        _, hidden = errors(w)
        v = w[hid * m + hid : hid * m + 2 * hid]
        cols = []
        for k in range(hid):  # d e / d W1[k, :]
            for i in range(m):
                cols.append((1.0 - hidden[:, k] ** 2) * v[k] * u[:, i])
        cols += [(1.0 - hidden[:, k] ** 2) * v[k] for k in range(hid)]  # d e / d b1
        cols += [hidden[:, k] for k in range(hid)]  # d e / d W2
        cols.append(np.ones(n))  # d e / d b2
        return np.column_stack(cols)

    def objective(w, alpha, beta):
        e, _ = errors(w)
        return beta * float(e @ e) + alpha * float(w @ w)

    e, _ = errors(w)
    gamma = float(big_n)
    alpha = gamma / (2.0 * float(w @ w))
    beta = (n - gamma) / (2.0 * float(e @ e))
    mu = 0.005
    for _ in range(epochs):
        e, _ = errors(w)
        jac = jacobian(w)
        g = 2.0 * beta * jac.T @ e + 2.0 * alpha * w
        hess = 2.0 * beta * jac.T @ jac + 2.0 * alpha * np.eye(big_n)
        f_now = objective(w, alpha, beta)
        while mu <= 1e10:
            trial = w - np.linalg.solve(hess + 2.0 * mu * np.eye(big_n), g)
            if objective(trial, alpha, beta) < f_now:
                mu = max(mu / 10.0, 1e-20)
                break
            mu *= 10.0
        else:
            break
        w = trial
        jac = jacobian(w)
        hess = 2.0 * beta * jac.T @ jac + 2.0 * alpha * np.eye(big_n)
        gamma = big_n - 2.0 * alpha * np.trace(np.linalg.inv(hess))
        e, _ = errors(w)
        alpha = gamma / (2.0 * float(w @ w))
        beta = (n - gamma) / (2.0 * float(e @ e))
    return w, alpha, beta, gamma


def test_batched_trainer_equals_reference_trainbr(data) -> None:
    from models.rom import ffnn

    X, y = data
    u = 2.0 * X[:60] / BOUNDS[:, 1] - 1.0
    t = 2.0 * (y[:60] - y[:60].min()) / np.ptp(y[:60]) - 1.0
    rng = np.random.default_rng(0)
    inits = [ffnn._nguyen_widrow(rng, h, 2) for h in (2, 4)]
    est = BayesianFFNN(max_epochs=25)
    nets = est._train_bucket([2, 4], inits, torch.from_numpy(u), torch.from_numpy(t),
                             torch.zeros(u.shape[0], dtype=torch.bool))
    for net, (w1, b1, w2, b2) in zip(nets, inits, strict=True):
        x, alpha, beta, gamma = _foresee_hagan_1997(u, t, w1, b1, w2, b2, 25)
        h = w1.shape[0]
        got = np.concatenate([net["w1"].ravel(), net["b1"], net["w2"], [net["b2"]]])
        np.testing.assert_allclose(got, x, rtol=1e-7, atol=1e-9)
        assert net["alpha"] == pytest.approx(alpha, rel=1e-7)
        assert net["beta"] == pytest.approx(beta, rel=1e-7)
        assert net["gamma"] == pytest.approx(gamma, rel=1e-7)
        assert 0.0 < net["gamma"] < 4 * h + 1
