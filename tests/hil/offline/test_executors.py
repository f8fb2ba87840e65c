"""The study executors: registry, error capture, identical results local vs Dask, and a SIGTERM
that ends the study leaves no worker behind and the study resumes to the same stored runs."""

from __future__ import annotations

import multiprocessing.resource_tracker
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import as_completed
from pathlib import Path

import h5py
import numpy as np
import pytest

from hil.offline.executors import executor_names, open_executor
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
    with open_executor("dask", jobs=1) as (ex, _):
        assert ex.submit(abs, -1).result() == 1


def test_registry_names_and_unknown() -> None:
    assert {"local", "dask"} <= set(executor_names())
    with pytest.raises(ValueError, match=r"unknown executor 'slurm'; expected one of \['dask', "
                                         r"'local'"):
        open_executor("slurm")


def test_local_rejects_scheduler_and_bad_jobs() -> None:
    with pytest.raises(ValueError, match="scheduler"), open_executor(
            "local", scheduler="tcp://127.0.0.1:8786"):
        pass
    with pytest.raises(ValueError, match="jobs >= 1"):
        open_executor("local", jobs=0)


def test_local_captures_errors_without_stopping_others() -> None:
    with open_executor("local", jobs=2) as (ex, info):
        futures = {ex.submit(_square_or_fail, x): x for x in [1, 2, 3, 4]}
        out = {futures[f]: (f.exception() or f.result()) for f in as_completed(futures)}
        assert info == {"executor": "local", "jobs": 2}
    assert [out[x] for x in (1, 2, 4)] == [1, 4, 16]
    assert isinstance(out[3], ArithmeticError)


def _children(pid: int) -> set[int]:
    kids: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        text = (task / "children").read_text() if (task / "children").exists() else ""
        kids |= {int(k) for k in text.split()}
    return kids


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.slow  # three `hil study` processes: ~100 s on the shared 2-core VM
def test_sigterm_ends_workers_and_the_study_resumes(tmp_path) -> None:
    """SIGTERM to `hil study --jobs 2`: exit 143, no worker left, resume = uninterrupted runs."""
    args = [sys.executable, "-m", "hil.cli", "study", "--configs", "fom",
            "--prototypes", "4", "--duration", "10", "--jobs", "2", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[3])}
    proc = subprocess.Popen([*args, "--out", str(tmp_path / "cut")], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    workers: set[int] = set()
    deadline = time.monotonic() + 120.0
    while (time.monotonic() < deadline and proc.poll() is None
           and not list((tmp_path / "cut").glob("runs/*.h5"))):
        workers |= _children(proc.pid)
        time.sleep(0.05)
    workers |= _children(proc.pid)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err.decode()
    assert len(workers) >= 2
    time.sleep(0.5)
    assert [w for w in workers if _alive(w)] == []  # no orphaned worker
    resumed = subprocess.run([*args, "--out", str(tmp_path / "cut")], env=env,
                             capture_output=True, timeout=300, check=False)
    assert resumed.returncode == 0, resumed.stderr.decode()
    whole = subprocess.run([*args, "--out", str(tmp_path / "whole")], env=env,
                           capture_output=True, timeout=300, check=False)
    assert whole.returncode == 0, whole.stderr.decode()
    a, b = _stored(tmp_path / "cut"), _stored(tmp_path / "whole")
    assert sorted(a) == sorted(b) and len(a) == 4
    for name in a:
        for key in a[name]:
            np.testing.assert_array_equal(a[name][key], b[name][key],
                                          err_msg=name)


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
        for signal_name in a[name]:
            np.testing.assert_array_equal(a[name][signal_name], b[name][signal_name], err_msg=name)
    assert local.nrmse_pct == dask.nrmse_pct


def test_dask_executor_closes_its_cluster() -> None:
    with open_executor("dask", jobs=1) as (ex, info):
        assert ex.submit(_square_or_fail, 2).result() == 4
        client = ex._client  # the executor's own client: closed with it
    assert info["local_cluster"] and client.status == "closed"


def test_dask_executor_ends_its_cluster_on_interrupt() -> None:
    with pytest.raises(KeyboardInterrupt), open_executor("dask", jobs=1) as (ex, _):
        client = ex._client
        ex.submit(time.sleep, 30.0)
        raise KeyboardInterrupt
    assert client.status == "closed"
