"""Tests of models.rom.builder: a black-box builder that learns the dead zone from data alone."""

from __future__ import annotations

import ast
import dataclasses
import inspect

import numpy as np
import pytest
import torch

import models.rom.builder as builder
import models.rom.floor as floor
from models.brake import FRONT_BRAKE, settled_torque
from models.rom.builder import fit_static_rom, sample_black_box
from models.rom.floor import learn_input_cutoff, learn_output_floor

torch.set_num_threads(1)

#: a small box around the released brake: 30 LHS points, one per 0.27 N of force
BOX = [[0.0, 8.0], [0.0, 51.3]]
N = 30


def _black_box(params):
    """The brake FOM as the builder sees it: inputs in, settled torques out."""
    return lambda X: [settled_torque(params, float(f), float(w)) for f, w in X]


@pytest.fixture(scope="module")
def designs():
    stiff = dataclasses.replace(FRONT_BRAKE, mc_preload=2.0 * FRONT_BRAKE.mc_preload)
    return {p.cutoff_force: sample_black_box(_black_box(p), BOX, n=N, seed=0)
            for p in (FRONT_BRAKE, stiff)}


def test_another_preload_gives_another_learned_cutoff(designs) -> None:
    learned = {}
    for truth, (X, y) in designs.items():
        fit = fit_static_rom(X, y, method="pce", bounds=BOX, seed=0)
        learned[truth] = fit.summary["input_cutoff"]
        assert fit.summary["dead_zone"] == "learned"
        # within one sampling interval of the FOM's cut-off (only this test knows it)
        assert abs(learned[truth] - truth) < (BOX[0][1] - BOX[0][0]) / N
        assert fit.estimator.input_cutoff == learned[truth]
        assert float(fit.estimator.to_packed()[13]) == learned[truth]
    low, high = sorted(designs)
    assert high - low == pytest.approx(0.6, rel=1e-9)  # preload x2: +0.6 N at the lever
    assert learned[high] > learned[low]


def test_the_builder_never_reads_a_model_parameter() -> None:
    for module in (builder, floor):
        tree = ast.parse(inspect.getsource(module))
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import)
                     for a in n.names}
        assert not any(name and name.startswith("models.brake") for name in imported)
        assert "cutoff_force" not in inspect.getsource(module)


def test_learn_input_cutoff_and_floor() -> None:
    X = np.column_stack([[0.0, 1.0, 2.0, 3.0, 4.0], np.zeros(5)])
    assert learn_input_cutoff(X, np.array([0.0, 0.0, 0.0, 1.0, 2.0])) == 2.5
    assert learn_input_cutoff(X[::-1], np.array([2.0, 1.0, 0.0, 0.0, 0.0])) == 2.5  # any order
    assert learn_input_cutoff(X, np.array([1.0, 0.0, 0.0, 1.0, 2.0])) is None  # live at the edge
    assert learn_input_cutoff(X, np.zeros(5)) is None  # no edge seen
    assert learn_output_floor(np.array([0.0, 0.0, 1.0])) == 0.0
    assert learn_output_floor(np.array([0.0, 0.5, 1.0])) is None  # a chance minimum


@pytest.mark.parametrize("method", ["pce", "ffnn"])
def test_fit_static_rom_on_a_callable(method) -> None:
    def fn(x):
        return np.maximum(0.0, x[:, 0] - 3.0) * (1.0 + 0.05 * x[:, 1])

    X, y = sample_black_box(fn, [[0.0, 10.0], [0.0, 5.0]], n=120, seed=1)
    small = {"hidden_range": (3, 5), "n_init": 1, "max_epochs": 60} if method == "ffnn" else {}
    fit = fit_static_rom(X, y, method=method, bounds=[[0.0, 10.0], [0.0, 5.0]], seed=0,
                         estimator_params=small)
    s = fit.summary
    assert 2.8 < s["input_cutoff"] < 3.2 and s["output_floor"] == 0.0
    assert s["n_train"] + s["n_val"] + s["n_test"] == 120 and s["test_nrmse_pct"] < 5.0
    none = fit_static_rom(X, y, method=method, bounds=[[0.0, 10.0], [0.0, 5.0]],
                          input_cutoff=None, output_floor=None, estimator_params=small)
    assert none.summary["dead_zone"] == "none" and none.estimator.input_cutoff is None
    with pytest.raises(ValueError, match="unknown static ROM method 'gp'"):
        fit_static_rom(X, y, method="gp")
    with pytest.raises(TypeError, match="unrecognized keyword"):
        fit_static_rom(X, y, method=method, estimator_params={"seed": 3})
    with pytest.raises(ValueError, match="'learned'"):
        fit_static_rom(X, y, method=method, input_cutoff="fom")  # type: ignore[arg-type]
