"""Tests of models.rom.evaluator: packed kernels == estimators, clamping, faults, cost."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import torch

from models.rom.evaluator import (
    PACKED_VERSION,
    Evaluator,
    check_packed,
    evaluate_packed,
    evaluate_packed_batch,
    pack_pce,
    time_evaluator_us,
)
from models.rom.ffnn import BayesianFFNN
from models.rom.pce import PolynomialChaos
from tests.models.rom._smooth import BOUNDS, smooth_data

torch.set_num_threads(1)

@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray]:
    return smooth_data(7, 200)


@pytest.fixture(scope="module", params=["pce", "pce_hyper", "ffnn"])
def estimator(request, data):
    X, y = data
    if request.param == "pce":
        return PolynomialChaos(BOUNDS).fit(X, y)
    if request.param == "pce_hyper":
        return PolynomialChaos(BOUNDS, degree=9, q_norm=0.7).fit(X, y)
    return BayesianFFNN(hidden=8, n_init=1, max_epochs=40, bounds=BOUNDS).fit(X, y)


def test_packed_equals_predict(estimator) -> None:
    ev = Evaluator(estimator.to_packed())
    Xt = np.random.default_rng(8).uniform(BOUNDS[:, 0], BOUNDS[:, 1], size=(500, 2))
    ref = estimator.predict(Xt)
    out, flags = ev.predict(Xt, return_clamped=True)
    scale = np.max(np.abs(ref))
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * scale)
    assert np.all(flags == 0)
    for x, r in zip(Xt[:20], ref[:20], strict=True):
        torque, clamped = ev(*x)
        assert torque == pytest.approx(r, rel=1e-12, abs=1e-12 * scale)
        assert clamped == 0


def test_clamping_counts(estimator) -> None:
    packed = estimator.to_packed()
    X = np.array([[-5.0, 10.0], [60.0, 10.0], [20.0, -1.0], [20.0, 99.0], [70.0, 99.0],
                  [20.0, 10.0], [0.0, 51.3], [np.inf, 10.0]])
    out = np.empty(len(X))
    flags = np.empty(len(X), dtype=np.int64)
    n_clamped = evaluate_packed_batch(packed, X, out, flags)
    assert flags.tolist() == [1, 1, 1, 1, 1, 0, 0, -1]
    assert n_clamped == 5
    boxed = np.clip(X[:7], BOUNDS[:, 0], BOUNDS[:, 1])
    np.testing.assert_allclose(out[:7], estimator.predict(boxed), rtol=1e-12,
                               atol=1e-12 * np.max(np.abs(out[:7])))


def test_nan_is_a_fault(estimator) -> None:
    packed = estimator.to_packed()
    for f, w in [(math.nan, 1.0), (1.0, math.nan), (math.nan, math.nan), (-math.inf, 1.0)]:
        torque, clamped = evaluate_packed(packed, f, w)
        assert math.isnan(torque)
        assert clamped == -1


def test_check_packed_rejects_bad_arrays(estimator) -> None:
    packed = estimator.to_packed()
    with pytest.raises(ValueError, match="length"):
        check_packed(packed[:-1])
    bad = packed.copy()
    bad[0] = 7
    with pytest.raises(ValueError, match="kind"):
        check_packed(bad)
    bad = packed.copy()
    bad[1] = 99
    with pytest.raises(ValueError, match=f"layout version {PACKED_VERSION}, got 99"):
        check_packed(bad)
    with pytest.raises(ValueError, match="exactly 2 inputs"):
        pack_pce(np.zeros((3, 2)), np.zeros((1, 3), dtype=int), [1.0])
    with pytest.raises(ValueError, match=r"shape \(n, 2\)"):
        Evaluator(packed).predict(np.zeros((3, 3)))


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="timing needs the JIT")
def test_single_call_cost(estimator) -> None:
    # median cost per call inside a compiled loop; generous bound for a shared 2-core CI box
    # (targets PCE <= 1 us, FFNN <= 2 us: measured ~0.15-0.8 us, see docs/rom.md)
    assert time_evaluator_us(estimator.to_packed(), n_calls=20_000, repeats=5) < 10.0
