"""Scenarios as data: the paper table reproduces the trapezoids bit for bit, manoeuvres, CSV."""

from __future__ import annotations

import numpy as np
import pytest

from models import scenario
from models.errors import ParameterError
from models.hybrid import S_F_BR, S_THR, HybridModel
from models.parameters import PrototypeParameters


def test_paper_table_is_the_trapezoids_to_the_last_bit() -> None:
    breakpoints = [0.0, 5.0, 9.0, 13.0, 17.0, 20.0, 25.0, 32.0, 37.0, 45.0]
    t = np.concatenate([np.arange(0.0, 45.0 + 1e-9, 1e-4), breakpoints,
                        np.nextafter(breakpoints, 50.0), np.nextafter(breakpoints, -1.0)])
    got = scenario.paper_scenario().inputs(t)
    thr = scenario.throttle_series(t)
    force = scenario.brake_force_series(t)
    assert np.array_equal(got[:, 0], thr)
    assert np.array_equal(got[:, 1], force)
    assert np.array_equal(got[:, 2], force)


def test_hybrid_default_scenario_is_paper_and_records_it() -> None:
    m = HybridModel(PrototypeParameters.nominal(), scenario=scenario.paper_scenario())
    rec = m.run(0.02)
    assert m.scenario.name == "paper"
    assert np.array_equal(rec[:, S_THR], scenario.throttle_series(rec[:, 0]))
    assert np.array_equal(rec[:, S_F_BR], scenario.brake_force_series(rec[:, 0]))


def test_emergency_stop_reaches_the_box_maximum_within_50_ms() -> None:
    sc = scenario.named_scenario("emergency-stop")
    t = np.arange(17.9, 18.2, 1e-4)
    f = sc.inputs(t)[:, 1]
    start = t[np.argmax(f > 0.0)]
    full = t[np.argmax(f >= scenario.BRAKE_FORCE_PLATEAU_N)]
    assert 0.0 < full - start <= 0.05
    assert sc.inputs([sc.duration])[0, 1] == scenario.BRAKE_FORCE_PLATEAU_N


def test_abs_modulation_pulses_between_5_and_10_hz() -> None:
    sc = scenario.named_scenario("abs-modulation")
    t = np.arange(18.0, 22.0, 1e-4)
    f = sc.inputs(t)[:, 1]
    rising = np.flatnonzero((f[1:] >= 30.0) & (f[:-1] < 30.0))
    freq = 1.0 / np.median(np.diff(t[rising]))
    assert 5.0 <= freq <= 10.0
    assert f.max() == 50.0 and np.min(f[rising[0]:rising[-1]]) == 10.0


def test_creep_stop_brakes_lightly_to_the_end() -> None:
    sc = scenario.named_scenario("creep-stop")
    values = sc.inputs(np.linspace(0.0, sc.duration, 2000))
    assert values[:, 0].max() <= 0.2
    assert values[-1, 1] > 0.0 and values[-1, 0] == 0.0


def test_unknown_name_lists_the_choices() -> None:
    with pytest.raises(ParameterError, match="abs-modulation"):
        scenario.named_scenario("nope")


def test_csv_single_force_column_serves_both_brakes() -> None:
    sc = scenario.parse_scenario_csv("t,thr,F_br\n0,0,0\n1,0.5,10\n3,0,50\n", "x.csv")
    np.testing.assert_allclose(sc.inputs([0.5, 2.0, 9.0]),
                               [[0.25, 5.0, 5.0], [0.25, 30.0, 30.0], [0.0, 50.0, 50.0]])
    assert sc.duration == 3.0


def test_csv_front_and_rear_columns_in_any_order() -> None:
    sc = scenario.parse_scenario_csv("F_br_rear,t,F_br_front,thr\n0,0,0,0\n20,2,40,1\n")
    np.testing.assert_allclose(sc.inputs([1.0])[0], [0.5, 20.0, 10.0])


@pytest.mark.parametrize(
    ("text", "match"),
    [("t,thr\n0,0\n1,0\n", r"line 1: missing column 'F_br'"),
     ("t,thr,F_br\n0,0,0\n2,0,1\n1,0,1\n", r"line 4, column 1 \(t\).*time must increase"),
     ("t,thr,F_br\n0,0,0\n1,0,nan\n", r"line 3, column 3 \(F_br\): not finite"),
     ("t,thr,F_br\n0,0,0\n1,0,60\n", r"line 3, column 3 \(F_br\): 60 outside \[0, 50\]"),
     ("t,thr,F_br\n0,0,0\n1,1.5,0\n", r"line 3, column 2 \(thr\): 1.5 outside \[0, 1\]"),
     ("t,thr,F_br\n0,0,0\n1,0\n", r"line 3, column 3 \(F_br\): missing value"),
     ("t,thr,F_br\n0,0,0\n1,0,abc\n", r"line 3, column 3 \(F_br\): not a number"),
     ("t,thr,F_br\n0.5,0,0\n1,0,0\n", r"line 2, column 1 \(t\): expected 0"),
     ("t,thr,F_br\n0,0,0\n3601,0,0\n", r"line 3, column 1 \(t\): 3601 outside \[0, 3600\]"),
     ("t,thr,F_br\n0,0,0\n", r"at least 2 data rows")],
)
def test_bad_csv_is_refused_naming_line_and_column(text: str, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        scenario.parse_scenario_csv(text, "bad.csv")


def test_table_checks_on_direct_construction() -> None:
    with pytest.raises(ParameterError, match="increase strictly"):
        scenario.Scenario("x", np.array([0.0, 1.0, 1.0]), np.zeros((3, 3)))
    with pytest.raises(ParameterError, match="F_br_rear must lie in"):
        scenario.Scenario("x", np.array([0.0, 1.0]), np.array([[0, 0, 0], [0, 0, 51.0]]))


@pytest.mark.parametrize("text", [
    '"t","thr","F_br"\n0,0,0\n1,0.5,10\n',       # a spreadsheet's quoted header
    "\ufefft,thr,F_br\n0,0,0\n1,0.5,10\n",        # a byte-order mark left in the text
    't,thr,F_br\r\n0,"0",0\r\n1,0.5,10\r\n',     # CRLF lines, a quoted cell
])
def test_csv_as_spreadsheets_write_it(text: str) -> None:
    sc = scenario.parse_scenario_csv(text, "sheet.csv")
    np.testing.assert_array_equal(sc.times, [0.0, 1.0])
    np.testing.assert_array_equal(sc.values[1], [0.5, 10.0, 10.0])


@pytest.mark.parametrize("cell", ["1_0", "\u0661\u0660", "0x10"])
def test_csv_numbers_are_plain_decimal(cell: str) -> None:
    with pytest.raises(ParameterError, match=rf"line 3, column 3 \(F_br\): not a number: "
                                             rf"'{cell}'"):
        scenario.parse_scenario_csv(f"t,thr,F_br\n0,0,0\n1,0,{cell}\n", "bad.csv")


def test_csv_over_limit_names_the_value_as_written() -> None:
    with pytest.raises(ParameterError, match=r"line 3, column 1 \(t\): 3600.0004 outside "
                                             r"\[0, 3600\]"):
        scenario.parse_scenario_csv("t,thr,F_br\n0,0,0\n3600.0004,0,0\n", "bad.csv")


def test_csv_is_read_as_a_stream_and_stops_at_the_row_cap(monkeypatch) -> None:
    import itertools

    monkeypatch.setattr(scenario, "MAX_SCENARIO_ROWS", 100)
    endless = itertools.chain(["t,thr,F_br\n"], (f"{k},0,0\n" for k in itertools.count()))
    with pytest.raises(ParameterError, match=r"line 102: more than 100 data rows"):
        scenario.parse_scenario_csv(endless, "endless.csv")
