"""The study executors: registry, error capture, and identical results local vs Dask."""

from __future__ import annotations

import multiprocessing.resource_tracker
from pathlib import Path

import h5py
import numpy as np
import pytest

from hil.offline.executors import DaskExecutor, LocalExecutor, executor_names, get_executor
from hil.offline.study import StudyConfig, run_study


def _square_or_fail(x: int) -> int:
    if x == 3:
        raise ArithmeticError(f"bad item {x}")
    return x * x


def _test_pce_slot() -> np.ndarray:
    from models.rom.pce import PolynomialChaos

    rng = np.random.default_rng(0)
    bounds = [[0.0, 50.0], [0.0, 51.3]]
    X = rng.uniform([0.0, 0.0], [50.0, 51.3], size=(40, 2))
    y = 0.3 * X[:, 0] * np.tanh(X[:, 1] / 5.0)
    return PolynomialChaos(bounds, degree=3).fit(X, y).to_packed()


def _slots(config: str):
    if config == "fom":
        return ("fom", None), ("fom", None)
    packed = _test_pce_slot()
    return ("rom", packed), ("rom", packed)


@pytest.fixture(scope="module", autouse=True)
def _process_wide_helpers() -> None:
    # Dask's spawned workers start multiprocessing's resource tracker, and distributed starts its
    # process-wide offload thread pool, once per interpreter: start both before the per-test leak
    # guard takes its snapshot, so neither is counted as leaked (or waited for) by one test.
    multiprocessing.resource_tracker.ensure_running()
    with DaskExecutor(jobs=1) as ex:
        assert [r for _, r, _ in ex.map_unordered(abs, [-1])] == [1]


def test_registry_names_and_unknown() -> None:
    assert {"local", "dask"} <= set(executor_names())
    with pytest.raises(ValueError, match=r"unknown executor 'slurm'; expected one of \['dask', "
                                         r"'local'"):
        get_executor("slurm")


def test_local_rejects_scheduler_and_bad_jobs() -> None:
    with pytest.raises(ValueError, match="scheduler"):
        LocalExecutor(scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(ValueError, match="jobs >= 1"):
        LocalExecutor(jobs=0)


def test_local_captures_errors_without_stopping_others() -> None:
    with get_executor("local", jobs=2) as ex:
        out = {i: (r, e) for i, r, e in ex.map_unordered(_square_or_fail, [1, 2, 3, 4])}
        assert ex.describe() == {"executor": "local", "jobs": 2}
    assert [out[i][0] for i in (0, 1, 3)] == [1, 4, 16]
    assert isinstance(out[2][1], ArithmeticError)
    ex.close()  # idempotent


def _stored(out: Path) -> dict[str, dict[str, np.ndarray]]:
    data = {}
    for path in sorted((out / "runs").glob("*.h5")):
        with h5py.File(path, "r") as f:
            assert bool(f.attrs["complete"])
            data[path.name] = {k: f[k][()] for k in f if isinstance(f[k], h5py.Dataset)}
    return data


def test_local_and_dask_store_identical_runs(tmp_path) -> None:
    common = {"prototypes": 2, "seed": 3, "configs": ("fom", "pce"), "duration": 0.5,
              "jobs": 2}
    local = run_study(StudyConfig(out=tmp_path / "local", executor="local", **common),
                      build_slots=_slots)
    dask = run_study(StudyConfig(out=tmp_path / "dask", executor="dask", **common),
                     build_slots=_slots)
    assert local.complete and dask.complete
    assert dask.executor["executor"] == "dask" and dask.executor["local_cluster"]
    assert dask.executor["scheduler"].startswith("tcp://127.0.0.1:")
    a, b = _stored(tmp_path / "local"), _stored(tmp_path / "dask")
    assert sorted(a) == ["p00-fom.h5", "p00-pce.h5", "p01-fom.h5", "p01-pce.h5"]
    assert sorted(a) == sorted(b)
    for name in a:
        assert sorted(a[name]) == sorted(b[name])
        for signal in a[name]:
            np.testing.assert_array_equal(a[name][signal], b[name][signal], err_msg=name)
    assert local.nrmse_pct == dask.nrmse_pct


def test_dask_executor_closes_its_cluster() -> None:
    ex = DaskExecutor(jobs=1)
    with ex:
        assert [r for _, r, _ in ex.map_unordered(_square_or_fail, [2])] == [4]
    assert ex.client.status == "closed"
    ex.close()
