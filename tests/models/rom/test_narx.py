"""NARX brake ROMs: exact limits, compiled step = Python map, free-run stability, hybrid slot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sklearn.base import clone

from models.brake import FRONT_BRAKE, FRONT_DESIGN_BOUNDS, steady_state_torque
from models.hybrid import HybridModel
from models.parameters import PrototypeParameters
from models.rom.dynamic_design import (
    build_dynamic_design,
    force_sequence,
    omega_sequence,
    run_fom,
)
from models.rom.metrics import nrmse_pct
from models.rom.narx import NarxFFNN, NarxPCE, friction_nodes
from models.rom.narx_evaluator import check_narx_packed, narx_simulate, narx_state, narx_step


@pytest.fixture(scope="module")
def design():
    return build_dynamic_design("front", 6.0, 3)


@pytest.fixture(scope="module", params=["narx-pce", "narx-ffnn"])
def rom(request, design):
    X = np.column_stack([design.force, design.omega])
    # sizes for the 6 s design: the production degree 3 (84 terms) needs the 60 s design
    # (on 6 s it is unsupported between the samples; bench/narx_accuracy.py checks degree 3)
    est = (NarxPCE(FRONT_DESIGN_BOUNDS, degree=2, stride=2) if request.param == "narx-pce"
           else NarxFFNN(FRONT_DESIGN_BOUNDS, hidden=8, max_iter=60, stride=2))
    return est.fit(X, design.torque, clamp=design.clamp)


def test_design_is_seeded_and_covers_the_box() -> None:
    a = force_sequence(5.0, 50.0, 1)
    assert np.array_equal(a, force_sequence(5.0, 50.0, 1))
    assert not np.array_equal(a, force_sequence(5.0, 50.0, 2))
    long_f = force_sequence(60.0, 50.0, 0)
    long_w = omega_sequence(60.0, 51.3, 0)
    assert long_f.min() == 0.0 and long_f.max() > 48.0
    assert long_w.min() < 1e-2 and long_w.max() > 45.0


def test_dynamic_design_cache_round_trip(tmp_path) -> None:
    a = build_dynamic_design("rear", 1.0, 5, tmp_path)
    b = build_dynamic_design("rear", 1.0, 5, tmp_path)
    assert a.hash == b.hash and np.array_equal(a.torque, b.torque)
    assert len(list(tmp_path.glob("dyn-rear-*.npz"))) == 1


def test_released_brake_is_exactly_zero(rom) -> None:
    n = 4000
    f = np.zeros(n)
    f[500:1500] = 40.0  # apply, then release for 0.25 s
    X = np.column_stack([f, np.full(n, 30.0)])
    tau = rom.predict(X)
    assert np.all(tau[:500] == 0.0)
    assert tau[1400] > 10.0
    assert np.all(tau[-500:] == 0.0)


def test_standstill_from_the_released_brake_is_exactly_zero(rom) -> None:
    X = np.column_stack([np.full(2000, 50.0), np.zeros(2000)])
    assert np.all(rom.predict(X) == 0.0)


def test_stop_while_braked_holds_the_friction_level_like_the_fom(rom) -> None:
    n = 3000
    w = np.concatenate([np.linspace(2.0, 0.0, 1000), np.zeros(n - 1000)])
    f = np.full(n, 30.0)
    ref, _ = run_fom(FRONT_BRAKE, f, w)
    tau = rom.predict(np.column_stack([f, w]))
    assert ref[-1] > 5.0  # the FOM's bristles keep the stiction torque at rest
    assert tau[-1] == pytest.approx(ref[-1], rel=0.05)


def test_compiled_step_equals_the_python_map(rom) -> None:
    X = np.column_stack([force_sequence(2.0, 50.0, 11), omega_sequence(2.0, 51.3, 11)])
    X[5000:6000, 1] = 0.0  # a standstill while braked
    from models.rom.narx import _hat_matrix

    m = np.sign(X[:, 1]) * (_hat_matrix(X[:, 1], rom.nodes_) @ rom.friction_)
    last = np.maximum.accumulate(np.where(X[:, 1] != 0.0, np.arange(len(m)), 0))
    m = np.where(X[:, 1] != 0.0, m, m[last] * (X[last, 1] != 0.0))  # held at standstill
    assert np.count_nonzero(X[:, 1] == 0.0) > 100
    np.testing.assert_allclose(rom.predict(X), rom.predict_clamp(X) * m, rtol=1e-9, atol=1e-9)


def test_free_run_is_bounded_far_outside_the_design(rom) -> None:
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(-20.0, 80.0, 50_000), rng.uniform(-80.0, 80.0, 50_000)])
    tau, flags = narx_simulate(rom.to_packed(), X, return_clamped=True)
    # |P_k| <= 1 on [-1, 1] and |tanh| <= 1: the map is bounded on the box by its coefficients
    if isinstance(rom, NarxPCE):
        f_max = np.sum(np.abs(rom.coef_) * np.prod(np.sqrt(2.0 * rom.alphas_ + 1.0), axis=1))
    else:
        f_max = abs(rom.b2_[0]) + np.sum(np.abs(rom.W2_))
    assert np.isfinite(tau).all()
    assert np.abs(tau).max() <= rom.scale_ * f_max * rom.friction_.max()
    lo, hi = rom.to_packed()[13:15]  # the output limits: the design's range, widened
    assert lo <= tau.min() and tau.max() <= hi
    assert set(np.unique(flags)) <= {0, 1, 2, 3} and (flags & 1).max() == 1 and flags.min() == 0
    assert np.all(np.sign(tau[tau != 0.0]) == np.sign(X[tau != 0.0, 1]))


def test_tracks_the_fom_on_a_held_out_braking_sequence(rom) -> None:
    t = np.arange(0.0, 1.5, 1e-4)
    f = np.clip(25.0 + 25.0 * np.sin(2 * np.pi * 2.0 * t), 0.0, 50.0)
    w = 40.0 - 20.0 * t
    ref, _ = run_fom(FRONT_BRAKE, f, w)
    err = nrmse_pct(ref, rom.predict(np.column_stack([f, w])))
    assert err < 5.0, err


def test_friction_curve_matches_the_settled_fom(rom) -> None:
    est = rom
    for w in (0.5, 5.0, 20.0, 45.0):
        ratio = steady_state_torque(FRONT_BRAKE, 50.0, w) / steady_state_torque(FRONT_BRAKE,
                                                                                 50.0, 45.0)
        got = np.interp(w, est.nodes_, est.friction_) / np.interp(45.0, est.nodes_,
                                                                  est.friction_)
        assert got == pytest.approx(ratio, rel=5e-3)


def test_packed_check_names_the_problem(rom) -> None:
    packed = rom.to_packed()
    assert np.array_equal(check_narx_packed(packed), packed)
    with pytest.raises(ValueError, match="expected length"):
        check_narx_packed(packed[:-1])
    bad = packed.copy()
    bad[0] = 1.0
    with pytest.raises(ValueError, match=r"\[0\] kind: expected an integer in \[3, 4\]"):
        check_narx_packed(bad)


def test_non_finite_input_is_a_fault(rom) -> None:
    packed = rom.to_packed()
    state = narx_state(packed)
    tau, flag = narx_step(packed, state, math.nan, 10.0)
    assert math.isnan(tau) and flag == -1


def test_sklearn_conventions(rom) -> None:
    copy = clone(rom)
    assert copy.get_params().keys() == rom.get_params().keys()
    assert not hasattr(copy, "coef_") and not hasattr(copy, "W1_")
    with pytest.raises(ValueError, match="expected X of shape"):
        rom.predict(np.zeros((3, 3)))


def test_hybrid_runs_narx_slots(rom) -> None:
    packed = rom.to_packed()
    m = HybridModel(PrototypeParameters.nominal(), ("narx", packed), ("narx", packed))
    rec = m.run(0.05)
    assert np.isfinite(rec).all()
    with pytest.raises(ValueError, match="invalid packed NARX ROM"):
        HybridModel(PrototypeParameters.nominal(), ("narx", packed[:-2]), ("fom", None))


def test_pce_moments_and_sobol(rom) -> None:
    if not isinstance(rom, NarxPCE):
        pytest.skip("Sobol' indices come from PCE coefficients")
    assert rom.sobol_first_.shape == (rom.poles_.size + 1,)
    assert np.all(rom.sobol_first_ <= rom.sobol_total_ + 1e-12)
    assert rom.sobol_total_.sum() >= 1.0 - 1e-9


def test_friction_nodes_start_at_standstill() -> None:
    nodes = friction_nodes(51.3)
    assert nodes[0] == 0.0 and nodes[-1] == 51.3 and np.all(np.diff(nodes) > 0)


def test_the_tanh_layer_fit_is_the_same_for_the_same_seed_on_any_thread_count() -> None:
    """The fit runs on one intra-op thread whatever torch was set to, and gives its seed's
    weights back bit for bit (a threaded reduction had two fits of one seed disagree)."""
    import torch

    from models.rom.narx_common import fit_tanh_layer

    rng = np.random.default_rng(3)
    Z = rng.uniform(-1.0, 1.0, (150_000, 6))  # a design's size: reductions split over threads
    target = np.tanh(Z @ rng.normal(size=6)) + 0.1 * Z[:, 0] ** 2
    before = torch.get_num_threads()
    fits = []
    for threads in (2, 1, 2):
        torch.set_num_threads(threads)
        fits.append(fit_tanh_layer(Z, target, hidden=6, max_iter=60, seed=5, floor=None))
        assert torch.get_num_threads() == threads  # restored
    torch.set_num_threads(before)
    for other in fits[1:]:
        for a, b in zip(fits[0], other, strict=True):
            assert np.array_equal(a, b)
