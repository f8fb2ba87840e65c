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
    with pytest.raises(ValueError, match="hidden_range.*n_init.*val_fraction.*mu_max"):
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


def _trainbr_reference(u, t, w1, b1, w2, b2, epochs):
    """Plain per-network numpy transcription of MATLAB trainbr's loop (for cross-checking)."""
    h, m = w1.shape
    x = np.concatenate([w1.ravel(), b1, w2, [b2]])
    n_w, n = x.size, t.size

    def outputs(x):
        a = np.tanh(u @ x[: h * m].reshape(h, m).T + x[h * m : h * m + h])
        return a @ x[h * m + h : h * m + 2 * h] + x[-1], a

    def jacobian(x, a):
        d = (1.0 - a**2) * x[h * m + h : h * m + 2 * h]
        return np.hstack([(d[:, :, None] * u[:, None, :]).reshape(n, h * m), d, a, np.ones((n, 1))])

    alpha, beta, mu, gamma = 0.0, 1.0, 0.005, float(n_w)
    out, a = outputs(x)
    e = out - t
    perf = beta * e @ e + alpha * x @ x
    for _ in range(epochs):
        jac = jacobian(x, a)
        jj, je = jac.T @ jac, jac.T @ e
        while mu <= 1e10:
            dx = -np.linalg.solve(beta * jj + (mu + alpha) * np.eye(n_w), beta * je + alpha * x)
            x2 = x + dx
            out2, a2 = outputs(x2)
            e2 = out2 - t
            perf2 = beta * e2 @ e2 + alpha * x2 @ x2
            if perf2 < perf:
                mu = max(mu * 0.1, 1e-20)
                break
            mu *= 10.0
        else:
            break
        if alpha > 0:
            gamma = n_w - alpha * np.trace(np.linalg.inv(beta * jj + alpha * np.eye(n_w)))
        x, a, e = x2, a2, e2
        alpha = gamma / (2.0 * x @ x)
        beta = (n - gamma) / (2.0 * e @ e)
        perf = beta * e @ e + alpha * x @ x
    return x, alpha, beta, gamma


def test_batched_trainer_equals_reference_trainbr(data) -> None:
    from models.rom import ffnn

    X, y = data
    u = 2.0 * X[:60] / BOUNDS[:, 1] - 1.0
    t = 2.0 * (y[:60] - y[:60].min()) / np.ptp(y[:60]) - 1.0
    rng = np.random.default_rng(0)
    inits = [ffnn._nguyen_widrow(rng, h, 2) for h in (2, 4)]
    est = BayesianFFNN(max_epochs=25)
    nets = est._train_bucket([2, 4], inits, torch.from_numpy(u), torch.from_numpy(t))
    for net, (w1, b1, w2, b2) in zip(nets, inits, strict=True):
        x, alpha, beta, gamma = _trainbr_reference(u, t, w1, b1, w2, b2, 25)
        h = w1.shape[0]
        got = np.concatenate([net["w1"].ravel(), net["b1"], net["w2"], [net["b2"]]])
        np.testing.assert_allclose(got, x, rtol=1e-7, atol=1e-9)
        assert net["alpha"] == pytest.approx(alpha, rel=1e-7)
        assert net["beta"] == pytest.approx(beta, rel=1e-7)
        assert net["gamma"] == pytest.approx(gamma, rel=1e-7)
        assert 0.0 < net["gamma"] < 4 * h + 1
