"""The study directory: a study of another configuration is refused without --overwrite, two
studies never write into one directory at once, and a report that cannot be written ends the
study with a one-line reason (exit 1) after its JSON summary."""

from __future__ import annotations

import json
import os
import re

import pytest

import hil.offline.simulate
import hil.offline.study
from hil.cli import main
from hil.offline.study_store import LOCK_FILE, STORE_FILE, StudyStore
from tests.hil.offline.test_study import fake_slots, make_fake_simulate


@pytest.fixture
def study(monkeypatch, tmp_path):
    """`hil study` on fake runs (2 prototypes x fom,pce, 1 s): argv -> (rc, stdout, stderr)."""
    monkeypatch.setattr(hil.offline.simulate, "simulate", make_fake_simulate(tmp_path / "log"))
    monkeypatch.setattr(hil.offline.study, "brake_slots",
                        lambda config, roms_dir, **kw: fake_slots(config))

    def run(*argv: str, capsys) -> tuple[int, str, str]:
        rc = main(["study", "--prototypes", "2", "--configs", "fom,pce", "--duration", "1",
                   "--out", str(tmp_path / "s"), "--jobs", "1", "--quiet", *argv])
        captured = capsys.readouterr()
        return rc, captured.out, captured.err.strip()

    return run


def _runs(tmp_path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((tmp_path / "s" / "runs").iterdir())}


@pytest.mark.slow  # four studies (~15 s); the refusal of another seed: the test below
def test_another_seed_is_refused_without_overwrite(study, tmp_path, capsys) -> None:
    assert study(capsys=capsys)[0] == 0
    before, report = _runs(tmp_path), (tmp_path / "s" / "report.md").read_bytes()
    rc, _, err = study("--seed", "1", capsys=capsys)
    assert rc == 2, err
    assert "--overwrite" in err and "seed 0 (now 1)" in err and len(err.splitlines()) == 1
    assert _runs(tmp_path) == before and (tmp_path / "s" / "report.md").read_bytes() == report
    rc, _, err = study("--seed", "1", "--overwrite", capsys=capsys)
    assert rc == 0, err
    assert "removed 4 run(s)" in err
    assert set(_runs(tmp_path)) == set(before) and _runs(tmp_path) != before
    assert json.loads((tmp_path / "s" / STORE_FILE).read_text())["seed"] == 1
    assert study("--seed", "1", capsys=capsys)[0] == 0  # the same study resumes as before


def test_a_directory_without_its_configuration_file_is_read_from_its_runs(study, tmp_path,
                                                                          capsys) -> None:
    assert study(capsys=capsys)[0] == 0
    (tmp_path / "s" / STORE_FILE).unlink()  # a directory written before the file existed
    rc, _, err = study("--seed", "1", capsys=capsys)
    assert rc == 2 and "from runs/p00-fom.h5" in err, err


@pytest.mark.slow  # two studies (~12 s); reuse: test_second_invocation_reuses_stored_runs
def test_an_added_configuration_resumes_the_stored_study(study, tmp_path, capsys) -> None:
    assert study(capsys=capsys)[0] == 0
    rc, out, err = study("--configs", "fom,pce,ffnn", capsys=capsys)
    assert rc == 0, err
    assert "2 runs computed, 4 reused" in out
    assert "speedup vs FOM 1.00" in out
    assert not re.search(r"\d\.\d{5,}", out), out  # console figures are formatted


def test_two_studies_on_one_directory(study, tmp_path, capsys) -> None:
    (tmp_path / "s").mkdir()
    with StudyStore(tmp_path / "s", {"seed": 0}):
        rc, _, err = study(capsys=capsys)
    assert rc == 2, err
    assert f"another hil study (pid {os.getpid()}) is writing into" in err
    assert not (tmp_path / "s" / "runs").exists() or not list((tmp_path / "s" / "runs").iterdir())
    assert (tmp_path / "s" / LOCK_FILE).exists()
    assert study(capsys=capsys)[0] == 0  # released


def test_a_report_that_cannot_be_written_ends_in_one_line(study, tmp_path, monkeypatch,
                                                          capsys) -> None:
    import hil.offline.report

    def read_only(result, out_dir):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(hil.offline.report, "write_report", read_only)
    rc, out, err = study("--json", capsys=capsys)
    assert rc == 1
    assert json.loads(out)["report"] is None and json.loads(out)["prototypes"] == 2
    assert err == f"hil: study incomplete: cannot write the report into {tmp_path / 's'}: " \
                  f"Read-only file system"


def test_a_read_only_directory_is_refused_before_any_run(study, tmp_path, capsys) -> None:
    import subprocess

    assert study(capsys=capsys)[0] == 0
    target = tmp_path / "s"
    if os.geteuid() != 0:
        pytest.skip("a read-only bind mount needs root")
    done = subprocess.run(["mount", "--bind", str(target), str(target)], capture_output=True,
                          check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot bind-mount: {done.stderr.decode().strip()}")
    try:
        subprocess.run(["mount", "-o", "remount,ro,bind", str(target)], check=True)
        rc, _, err = study("--json", capsys=capsys)
    finally:
        subprocess.run(["umount", "-l", str(target)], check=False)
    assert rc == 2, err
    assert "--out" in err and "not writable" in err and len(err.splitlines()) == 1, err
    assert "Traceback" not in err
