"""`hil study --exchange-periods`: the exchange-period sensitivity, from the project."""

from __future__ import annotations

import json

import pytest

from hil import cli
from hil.link.errors import ConfigError
from hil.offline.sensitivity import parse_periods


@pytest.mark.parametrize(("text", "words"), [
    ("0.001", "at least two periods"),
    ("0.001,abc", "comma-separated periods"),
    ("0.001,0.00015", "0.00015 s: expected a whole multiple of the 0.1 ms host step"),
    ("0.002,0.003", "whole multiple of the smallest (0.002 s), got 0.003 s"),
])
def test_bad_periods_are_named(text, words) -> None:
    with pytest.raises(ConfigError, match="--exchange-periods") as info:
        parse_periods(text)
    assert words in str(info.value) and info.value.field == "--exchange-periods"


def test_the_table_compares_each_period_with_the_smallest(tmp_path, capsys) -> None:
    """The FOM at 1, 2 and 4 ms over the paper scenario's first 10 s: each coarser period moves
    the coupled responses, more at 4 ms than at 2 ms (the zero-order hold's first-order error);
    the brake torque, 0 before braking starts, is not moved at all."""
    code = cli.main(["study", "--exchange-periods", "0.004,0.001,0.002", "--configs", "fom",
                     "--duration", "10", "--out", str(tmp_path), "--quiet", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["periods_s"] == [0.001, 0.002, 0.004] and summary["complete"]
    two, four = (row["nrmse_pct"] for row in summary["rows"])
    for name in ("v", "w_en", "tau_vd"):
        assert 0.0 < two[name] < four[name], name
    assert two["tau_fw"] == four["tau_fw"] == 0.0
    table = (tmp_path / "sensitivity.md").read_text()
    assert "| FOM (efficient) | 2 ms |" in table and "| FOM (efficient) | 4 ms |" in table
    assert "hil study --exchange-periods 0.001,0.002,0.004 --configs fom" in table


def test_bad_periods_end_the_command_with_one_line(tmp_path, capsys) -> None:
    code = cli.main(["study", "--exchange-periods", "0.001", "--configs", "fom",
                     "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--exchange-periods" in err
