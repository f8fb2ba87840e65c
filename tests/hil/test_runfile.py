"""Run files: `--config RUN.toml` gives any option, the command line overrides it, a bad key or
value is refused naming it (exit 2), and the resolved configuration is stored in the recording
and printed back as a run file by `hil config show`."""

from __future__ import annotations

import json
import tomllib

from hil import cli
from hil.commands.host import build_parser as host_parser
from hil.commands.runfile import parse_with_run_file
from hil.host.recording.hdf5 import read_recording


def _write(path, text: str):
    path.write_text(text)
    return path


def test_file_options_the_command_line_overrides_and_the_verdict_table(tmp_path,
                                                                      capsys) -> None:
    run = _write(tmp_path / "run.toml", 'brakes = "fom"\nduration = 3.0\nexchange_period = '
                 '0.0005\nquiet = true\n\n[verdict]\nrom_outside_warn = 10.0\n')
    out = tmp_path / "run.h5"
    assert cli.main(["simulate", "--config", str(run), "--duration", "0.5", "--out", str(out),
                     "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["duration_s"] == 0.5 and summary["steps"] == 1000  # 0.5 s at 0.5 ms
    config = read_recording(out)[1]["config"]
    assert config["duration"] == 0.5 and config["exchange-period"] == 0.0005
    assert config["verdict"] == {"rom_outside_warn": 10.0}
    assert "quiet" not in config and "json" not in config


def test_config_show_prints_a_run_file_that_gives_the_same_run(tmp_path, capsys) -> None:
    out = tmp_path / "run.h5"
    assert cli.main(["simulate", "--duration", "0.2", "--prototype", "3", "--out", str(out),
                     "--quiet"]) == 0
    capsys.readouterr()
    assert cli.main(["config", "show", str(out)]) == 0
    shown = capsys.readouterr().out
    parsed = tomllib.loads(shown)
    assert parsed["prototype"] == "3" and parsed["duration"] == 0.2
    again = _write(tmp_path / "again.toml", shown.replace(str(out), str(tmp_path / "b.h5")))
    assert cli.main(["simulate", "--config", str(again), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 200
    assert read_recording(tmp_path / "b.h5")[1]["prototype_label"] == "3"


def test_unknown_keys_and_bad_values_are_refused_by_name(tmp_path, capsys) -> None:
    bad = _write(tmp_path / "bad.toml", 'brakes = "fom"\nsolver = 1\ncolour = "red"\n')
    assert cli.main(["simulate", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'solver'" in err and "unknown key 'colour'" in err
    assert "exchange-period" in err  # the keys it takes
    value = _write(tmp_path / "value.toml", "exchange-period = 0.5\n")
    try:
        cli.main(["simulate", "--config", str(value)])
    except SystemExit as exc:  # argparse's own refusal, the option named
        assert exc.code == 2
    assert "--exchange-period: expected a value in (0, 0.1], got 0.5" in capsys.readouterr().err
    assert cli.main(["simulate", "--config", str(tmp_path / "none.toml")]) == 2
    assert "no such run file" in capsys.readouterr().err
    broken = _write(tmp_path / "broken.toml", "brakes = \n")
    assert cli.main(["simulate", "--config", str(broken)]) == 2


def test_config_show_of_a_recording_without_one(tmp_path, capsys) -> None:
    import numpy as np

    from tests.hil.offline.test_compare import _recording

    _recording(tmp_path / "old.h5", np.arange(3) * 1e-3, v=np.zeros(3))
    assert cli.main(["config", "show", str(tmp_path / "old.h5")]) == 2
    assert "holds no resolved configuration" in capsys.readouterr().err


def test_study_takes_a_run_file(tmp_path) -> None:
    study = _write(tmp_path / "study.toml", "prototypes = 4\n")
    args = cli._parse(["study", "--config", str(study), "--jobs", "1"])
    assert args.prototypes == 4 and args.run_config["prototypes"] == 4


def test_host_takes_a_run_file(tmp_path) -> None:
    host = _write(tmp_path / "host.toml", 'exchange-rate = 500.0\ncompensate = "linear"\n')
    args = parse_with_run_file(host_parser(), ["--config", str(host), "--compensate", "none"])
    assert args.rate == 500.0 and args.compensate == "none"
