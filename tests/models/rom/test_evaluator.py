"""Tests of models.rom.evaluator: packed kernels == estimators, clamping, faults, cost."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from models.rom.evaluator import (
    CLAMPED_INPUT,
    CLAMPED_OUTPUT,
    HEADER,
    KIND_PCE,
    MAX_HIDDEN,
    PACKED_VERSION,
    Evaluator,
    check_packed,
    evaluate_packed,
    evaluate_packed_batch,
    pack_ffnn,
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


def test_timing_harness_reports_a_cost(estimator) -> None:
    # the figure itself belongs to bench/bench_rom_eval.py; here only that the harness runs
    cost = time_evaluator_us(estimator.to_packed(), n_calls=2_000, repeats=2)
    assert math.isfinite(cost) and cost > 0.0


def _pce_packed() -> np.ndarray:
    return pack_pce(BOUNDS, [[0, 0], [1, 0], [0, 1], [2, 0]], [3.0, 1.0, 0.5, 0.2],
                    floor=0.0, cutoff=1.0, limits=(-1.0, 8.0))


@pytest.mark.parametrize(("index", "value", "message"), [
    (8, 2e9, r"\[8\] degree: expected an integer in \[0, 40\]"),
    (8, 3.0, r"\[8\] degree 3: expected the largest total degree"),
    (7, 1e7, r"\[7\] terms"),
    (7, -1.0, r"\[7\] terms"),
    (7, 2.5, r"\[7\] terms"),
    (0, math.nan, r"\[0\] kind"),
    (10, 7.0, r"\[10\] has_floor"),
    (14, 0.5, r"\[14\] has_limits"),
    (15, 9.0, r"output limits: expected lo <= hi"),
    (4, -1.0, r"design box"),
    (HEADER, 2e9, r"multi-indices"),  # a term degree far beyond the basis: a 10-minute loop
    (HEADER + 1, -1.0, r"multi-indices"),
    (HEADER + 3, 0.5, r"multi-indices"),
    (HEADER + 2, 1e300, r"magnitude"),
])
def test_check_packed_bounds_every_field(index, value, message) -> None:
    bad = _pce_packed()
    check_packed(bad)
    bad[index] = value
    with pytest.raises(ValueError, match=message):
        check_packed(bad)


def test_check_packed_refuses_unsorted_terms_and_other_dtypes() -> None:
    bad = _pce_packed()
    bad[HEADER:HEADER + 6] = np.concatenate([bad[HEADER + 3:HEADER + 6], bad[HEADER:HEADER + 3]])
    with pytest.raises(ValueError, match="sorted"):
        check_packed(bad)
    with pytest.raises(ValueError, match="complex128"):  # no ComplexWarning, a refusal
        check_packed(_pce_packed().astype(np.complex128))
    with pytest.raises(ValueError, match="object"):
        check_packed(_pce_packed().astype(object))
    ffnn = pack_ffnn(BOUNDS, (0.0, 1.0), [[1.0, 0.0]], [0.0], [1.0], 0.0)
    ffnn[7] = MAX_HIDDEN + 1
    with pytest.raises(ValueError, match=r"\[7\] hidden units"):
        check_packed(ffnn)


def test_outputs_beyond_the_limits_are_clamped_and_flagged(estimator) -> None:
    packed = estimator.to_packed()
    lo, hi = packed[15:17]
    y_lo, y_hi = estimator.output_range_
    assert lo < y_lo <= y_hi < hi  # the design's range, widened
    Xt = np.random.default_rng(3).uniform(BOUNDS[:, 0], BOUNDS[:, 1], size=(300, 2))
    _, flags = Evaluator(packed).predict(Xt, return_clamped=True)
    assert np.all(flags == 0)  # inside the box, the fitted ROM stays inside its limits
    tampered = packed.copy()  # coefficients / output weights x100: a 4000 N m brake
    if packed[0] == KIND_PCE:
        tampered[HEADER + 2::3] *= 100.0
    else:
        tampered[HEADER + 2 + 3 * int(packed[7]):] *= 100.0
    out, flags = Evaluator(tampered).predict(Xt, return_clamped=True)
    assert np.all((lo <= out) & (out <= hi))
    assert np.count_nonzero(flags & CLAMPED_OUTPUT) > 0 and np.all(flags & CLAMPED_INPUT == 0)


def test_rom_excursions_reach_the_run_counters() -> None:
    from models.hybrid import HybridModel
    from models.parameters import PrototypeParameters

    good = pack_pce([[0.0, 50.0], [0.0, 52.0]], [[0, 0], [1, 0]], [20.0, 17.0 / math.sqrt(3)],
                    limits=(0.0, 40.0))
    wild = good.copy()
    wild[HEADER + 2::3] *= 100.0  # x100: 300-3700 N m without the limits
    model = HybridModel(PrototypeParameters.nominal(), ("rom", wild), ("rom", good))
    rec = model.run(0.01)
    counters = model.counter_dict()
    assert counters["rom_excursions_front"] == 100 and counters["rom_excursions_rear"] == 0
    assert np.all(rec[:, 10] <= 40.0)  # tau_fw held at the limit
