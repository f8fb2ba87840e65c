"""Output floor: a dead zone in the data comes out exactly zero, in predict and in the evaluator."""

from __future__ import annotations

import numpy as np
import pytest

from models.rom.evaluator import Evaluator
from models.rom.ffnn import BayesianFFNN
from models.rom.metrics import nrmse_pct
from models.rom.pce import PolynomialChaos

BOUNDS = np.array([[0.0, 50.0], [0.0, 50.0]])


def dead_zone_map(X: np.ndarray) -> np.ndarray:
    """Zero below a 2 N cut-off, then nearly affine in F with a mild speed dependence."""
    return np.maximum(0.0, 0.7 * (X[:, 0] - 2.0)) * (1.0 + 0.002 * X[:, 1])


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(3)
    X = BOUNDS[:, 0] + rng.random((200, 2)) * (BOUNDS[:, 1] - BOUNDS[:, 0])
    X[:8, 0] = rng.random(8) * 2.0  # a few points in the dead zone, as an LHS would give
    return X, dead_zone_map(X)


@pytest.mark.parametrize("make", [
    lambda floor: PolynomialChaos(bounds=BOUNDS, degree=3, output_floor=floor),
    lambda floor: BayesianFFNN(hidden=4, n_init=1, seed=0, bounds=BOUNDS, max_epochs=100,
                               output_floor=floor),
], ids=["pce", "ffnn"])
def test_floor_reproduces_the_dead_zone(data, make) -> None:
    X, y = data
    floored = make(0.0).fit(X, y)
    plain = make(None).fit(X, y)
    idle = np.column_stack([np.zeros(50), np.linspace(0.0, 50.0, 50)])  # F = 0: brake released
    assert np.all(floored.predict(idle) == 0.0)
    assert np.max(np.abs(plain.predict(idle))) > 1e-3  # without the floor the kink leaks
    grid = np.random.default_rng(9).random((2000, 2)) * 50.0
    assert nrmse_pct(dead_zone_map(grid), floored.predict(grid)) < nrmse_pct(
        dead_zone_map(grid), plain.predict(grid))
    evaluator = Evaluator(floored.to_packed())
    np.testing.assert_allclose(evaluator.predict(grid), floored.predict(grid), rtol=1e-12,
                               atol=1e-12)
    assert evaluator(0.0, 25.0) == (0.0, 0)


def test_floor_needs_samples_above_it() -> None:
    X = np.random.default_rng(0).random((20, 2)) * 50.0
    with pytest.raises(ValueError, match=r"output_floor=0: expected at least 2 samples above"):
        PolynomialChaos(bounds=BOUNDS, degree=1, output_floor=0.0).fit(X, np.zeros(20))


@pytest.mark.parametrize("make", [
    lambda: PolynomialChaos(bounds=BOUNDS, degree=3, output_floor=0.0, input_cutoff=2.0),
    lambda: BayesianFFNN(hidden=4, n_init=1, seed=0, bounds=BOUNDS, max_epochs=100,
                         output_floor=0.0, input_cutoff=2.0),
], ids=["pce", "ffnn"])
def test_input_cutoff_is_exact_in_predict_evaluator_and_torch(data, make) -> None:
    X, y = data
    rom = make().fit(X, y)
    dead = np.column_stack([np.repeat([0.0, 1.0, 2.0], 40), np.tile(np.linspace(0, 50, 40), 3)])
    assert np.all(rom.predict(dead) == 0.0)
    evaluator = Evaluator(rom.to_packed())
    assert np.all(evaluator.predict(dead) == 0.0)
    assert evaluator(-1.0, 0.5) == (0.0, 1)  # clamped into the box, still released
    grid = np.random.default_rng(9).random((2000, 2)) * 50.0
    np.testing.assert_allclose(evaluator.predict(grid), rom.predict(grid), rtol=1e-12,
                               atol=1e-12)
    live = grid[:, 0] > 2.0
    assert np.all(rom.predict(grid)[~live] == 0.0) and np.any(rom.predict(grid)[live] > 0.0)
    if isinstance(rom, BayesianFFNN):
        import torch

        out = rom.to_torch()(torch.from_numpy(grid)).detach().numpy()[:, 0]
        np.testing.assert_allclose(out, rom.predict(grid), rtol=1e-10, atol=1e-10)


def test_input_cutoff_fits_only_the_live_samples(data) -> None:
    """Samples in the dead zone carry no information: moving them must not move the fit."""
    X, y = data
    moved = y.copy()
    moved[X[:, 0] <= 2.0] = 99.0  # nonsense targets inside the dead zone
    a = PolynomialChaos(bounds=BOUNDS, degree=3, input_cutoff=2.0).fit(X, y)
    b = PolynomialChaos(bounds=BOUNDS, degree=3, input_cutoff=2.0).fit(X, moved)
    np.testing.assert_array_equal(a.coef_, b.coef_)
    with pytest.raises(ValueError, match="input_cutoff: expected None or a finite float"):
        PolynomialChaos(bounds=BOUNDS, degree=1, input_cutoff=float("nan")).fit(X, y)


def test_front_and_rear_cutoff_force_is_the_static_dead_zone() -> None:
    from models.brake import FRONT_BRAKE, REAR_BRAKE, steady_state_torque

    for params in (FRONT_BRAKE, REAR_BRAKE):
        c = params.cutoff_force
        assert 1.0 < c < 2.5
        for w in (0.1, 1.0, 30.0):
            assert steady_state_torque(params, c * (1 - 1e-9), w) == 0.0
            assert steady_state_torque(params, c * 1.01, w) > 0.0
