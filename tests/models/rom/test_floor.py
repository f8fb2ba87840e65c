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
