"""Tests of models.rom.design: LHS, parallel evaluation, hash, cache, the real brake (small)."""

from __future__ import annotations

import numpy as np
import pytest

from models.brake import FRONT_BRAKE, FRONT_DESIGN_BOUNDS, REAR_BRAKE, settled_torque
from models.rom import design as design_mod
from models.rom.design import (
    build_design,
    design_hash,
    design_points,
    evaluate_design,
    split_design,
)

BOUNDS = np.array([[0.0, 50.0], [0.0, 51.3]])


def fake_torque(params, force: float, omega: float) -> float:
    """Picklable stand-in for settled_torque: cheap and deterministic."""
    return 0.3 * force * np.tanh(omega / 5.0)


def failing_torque(params, force: float, omega: float) -> float:
    if force > 25.0:
        raise RuntimeError("did not settle")
    return force


def test_design_points_lhs_seeded() -> None:
    X = design_points(BOUNDS, n=50, seed=3)
    assert X.shape == (50, 2)
    assert np.all((X >= BOUNDS[:, 0]) & (X <= BOUNDS[:, 1]))
    # one point per stratum in each dimension (Latin hypercube)
    for j in range(2):
        strata = np.floor((X[:, j] - BOUNDS[j, 0]) / (BOUNDS[j, 1] - BOUNDS[j, 0]) * 50)
        assert sorted(strata.astype(int)) == list(range(50))
    np.testing.assert_array_equal(X, design_points(BOUNDS, n=50, seed=3))
    assert not np.array_equal(X, design_points(BOUNDS, n=50, seed=4))
    with pytest.raises(ValueError, match="lo < hi"):
        design_points([[1.0, 0.0], [0.0, 1.0]])


def test_evaluate_design_serial_and_parallel() -> None:
    X = design_points(BOUNDS, n=12, seed=0)
    expected = np.array([fake_torque(None, f, w) for f, w in X])
    serial = evaluate_design(X, None, jobs=1, progress=False, torque_fn=fake_torque)
    parallel = evaluate_design(X, None, jobs=2, progress=False, torque_fn=fake_torque)
    np.testing.assert_array_equal(serial, expected)
    np.testing.assert_array_equal(parallel, expected)


@pytest.mark.parametrize("jobs", [1, 2])
def test_evaluate_design_error_names_the_point(jobs: int) -> None:
    X = np.array([[10.0, 1.0], [30.0, 2.0]])
    with pytest.raises(RuntimeError, match="did not settle") as info:
        evaluate_design(X, None, jobs=jobs, progress=False, torque_fn=failing_torque)
    assert any("design point 1" in note for note in info.value.__notes__)


def test_design_hash_canonical() -> None:
    h = design_hash(FRONT_BRAKE, FRONT_DESIGN_BOUNDS, 0, 200)
    assert len(h) == 64
    assert h == design_hash(FRONT_BRAKE, FRONT_DESIGN_BOUNDS.tolist(), 0, 200)
    assert h != design_hash(REAR_BRAKE, FRONT_DESIGN_BOUNDS, 0, 200)
    assert h != design_hash(FRONT_BRAKE, FRONT_DESIGN_BOUNDS, 1, 200)
    assert h != design_hash(FRONT_BRAKE, FRONT_DESIGN_BOUNDS, 0, 201)
    assert h != design_hash(FRONT_BRAKE, FRONT_DESIGN_BOUNDS * 1.0000001, 0, 200)


def test_build_design_cache(tmp_path, monkeypatch) -> None:
    calls = []

    def counting(params, force, omega):
        calls.append(force)
        return fake_torque(params, force, omega)

    monkeypatch.setattr(design_mod, "_default_torque_fn", lambda: counting)
    d1 = build_design("front", n=10, seed=1, cache_dir=tmp_path, jobs=1, progress=False)
    assert len(calls) == 10
    assert (tmp_path / f"{d1.hash}.npz").is_file()
    assert d1.hash == design_hash(FRONT_BRAKE, FRONT_DESIGN_BOUNDS, 1, 10)
    d2 = build_design("front", n=10, seed=1, cache_dir=tmp_path, jobs=1, progress=False)
    assert len(calls) == 10  # served from the cache: no FOM evaluation (speed is for bench/)
    np.testing.assert_array_equal(d1.X, d2.X)
    np.testing.assert_array_equal(d1.y, d2.y)
    assert d2.brake == "front"
    # a corrupt cache file is rebuilt, not trusted
    (tmp_path / f"{d1.hash}.npz").write_bytes(b"garbage")
    d3 = build_design("front", n=10, seed=1, cache_dir=tmp_path, jobs=1, progress=False)
    assert len(calls) == 20
    np.testing.assert_array_equal(d3.y, d1.y)
    with pytest.raises(ValueError, match="unknown brake 'middle'"):
        build_design("middle", cache_dir=tmp_path)


def test_real_brake_small_design() -> None:
    X = design_points(FRONT_DESIGN_BOUNDS, n=4, seed=0)
    y = evaluate_design(X, FRONT_BRAKE, jobs=2, progress=False)
    expected = [settled_torque(FRONT_BRAKE, f, w) for f, w in X]
    np.testing.assert_allclose(y, expected, rtol=1e-12)
    assert np.all(y >= 0.0)


def test_design_hash_by_brake_name() -> None:
    by_name = design_hash("front", n=200, seed=0)
    assert by_name == design_hash(FRONT_BRAKE, FRONT_DESIGN_BOUNDS, 0, 200)
    with pytest.raises(ValueError, match="unknown brake 'middle'"):
        design_hash("middle")
    with pytest.raises(ValueError, match="bounds are required"):
        design_hash(FRONT_BRAKE)


def test_split_design_shared_with_ffnn() -> None:
    from models.rom.ffnn import BayesianFFNN

    train, val, test = split_design(200, 3, 0.15, 0.15)
    assert (len(train), len(val), len(test)) == (140, 30, 30)
    assert sorted(np.concatenate([train, val, test]).tolist()) == list(range(200))
    for got, ref in zip(BayesianFFNN(seed=3)._split(200), (train, val, test), strict=True):
        np.testing.assert_array_equal(got, ref)
    assert [len(a) for a in split_design(5, 0, 0.15, 0.0)] == [4, 1, 0]
