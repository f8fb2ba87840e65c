"""`--scenario NAME|FILE` on hil simulate and hil-host: bad input exits 2 naming line and column."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main
from hil.commands.host import main as host_main


@pytest.mark.parametrize("entry", ["simulate", "host"])
def test_bad_csv_exits_2_naming_line_and_column(entry: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,thr,F_br\n0,0,0\n1,0,70\n")
    argv = ["--scenario", str(bad), "--brakes", "fom"]
    code = main(["simulate", *argv]) if entry == "simulate" else host_main(argv)
    assert code == 2
    err = capsys.readouterr().err
    assert "--scenario" in err and "line 3, column 3 (F_br): 70 outside [0, 50]" in err


def test_unknown_name_and_too_long_duration_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--scenario", "nope"]) == 2
    assert "abs-modulation" in capsys.readouterr().err
    assert main(["simulate", "--scenario", "creep-stop", "--duration", "26"]) == 2
    assert "--duration" in capsys.readouterr().err


def test_simulate_runs_a_csv_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = tmp_path / "short.csv"
    csv.write_text("t,thr,F_br_front,F_br_rear\n0,0.3,0,0\n0.05,0.3,20,10\n")
    assert main(["simulate", "--scenario", str(csv), "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["duration_s"] == pytest.approx(0.05) and summary["complete"]


def test_excel_csv_utf8_with_byte_order_mark_runs(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    csv = tmp_path / "excel.csv"
    csv.write_bytes(b'\xef\xbb\xbf"t","thr","F_br"\r\n0,0.3,0\r\n0.05,0.3,20\r\n')
    assert main(["simulate", "--scenario", str(csv), "--json", "--quiet"]) == 0
    assert json.loads(capsys.readouterr().out)["complete"]


@pytest.mark.parametrize("encoding", ["utf-16", "latin-1"])
def test_not_utf8_is_refused_naming_the_file(encoding: str, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    csv = tmp_path / "other.csv"
    csv.write_text("t,thr,F_br\n0,0,0\n1,0,10 \u00b0\n", encoding=encoding)
    assert main(["simulate", "--scenario", str(csv), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--scenario" in err and str(csv) in err and "UTF-8" in err, err
    assert len(err.splitlines()) == 1, err


def test_an_oversized_file_is_refused_before_it_is_read(tmp_path: Path, monkeypatch,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    from models import scenario

    csv = tmp_path / "huge.csv"
    with csv.open("wb") as f:  # sparse: a 65 MiB file that costs no disk
        f.write(b"t,thr,F_br\n0,0,0\n")
        f.truncate(scenario.MAX_SCENARIO_BYTES + 2**20)

    def unread(*args: object, **kwargs: object) -> None:
        raise AssertionError("the oversized file was parsed")

    monkeypatch.setattr(scenario, "parse_scenario_csv", unread)
    assert main(["simulate", "--scenario", str(csv), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--scenario" in err and "65.0 MiB" in err and "at most 64 MiB" in err, err
