"""Values that cannot work are refused before anything starts, naming the option.

Without these checks ``--seed -1 --prototype 3`` and ``simulate --duration 1e-9`` end in
tracebacks, ``--duration 0.0001`` runs zero exchanges and calls it complete, ``--seed -1 --inject
...`` blames ``--inject``, ``--rate`` 10..20 Hz passes although the control frame's 16-bit
``period_us`` cannot carry the period, ``--exchange-rate 0`` / ``nan`` end in tracebacks and the
refusal of 5 and 20000 names the old flag ``--rate``.
"""

from __future__ import annotations

import signal

import pytest

from hil import cli
from hil.commands import host as host_cli
from hil.link.contract import load_contract


@pytest.fixture(autouse=True)
def _keep_signals():
    handlers = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)}
    yield
    for s, h in handlers.items():
        signal.signal(s, h)


def _run(main, argv, capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: exit 2 with "argument --x: ..."
        code = exc.code
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize(("argv", "field", "allowed"), [
    (["--seed", "-1", "--prototype", "3"], "--seed", "[0, 2**63 - 1]"),
    (["--seed", "-1", "--inject", "drop=0.1"], "--seed", "[0, 2**63 - 1]"),
    (["--seed", str(2**64)], "--seed", "[0, 2**63 - 1]"),
    (["--rate", "10"], "--exchange-rate", "[20, 10000]"),
    (["--rate", "16"], "--exchange-rate", "[20, 10000]"),
    (["--exchange-rate", "0"], "--exchange-rate", "[20, 10000], got 0"),
    (["--exchange-rate", "nan"], "--exchange-rate", "[20, 10000], got nan"),
    (["--exchange-rate", "-5"], "--exchange-rate", "[20, 10000], got -5"),
    (["--exchange-rate", "5"], "--exchange-rate", "[20, 10000], got 5"),
    (["--exchange-rate", "20000"], "--exchange-rate", "[20, 10000], got 20000"),
    (["--exchange-rate", "inf"], "--exchange-rate", "[20, 10000], got inf"),
    (["--duration", "0.0001"], "--duration", "at least one exchange period"),
    (["--rate", "20", "--duration", "0.04"], "--duration", "at least one exchange period"),
])
def test_hil_host_refuses(argv, field, allowed, capsys):
    code, err = _run(host_cli.main, [*argv, "--bus", "virtual:values", "--quiet"], capsys)
    assert code == 2, err
    last = err.splitlines()[-1]  # the one-line message (after argparse's usage, if any)
    assert field in last and allowed in last, err
    assert "--rate:" not in last.replace("--exchange-rate/--rate:", ""), err  # the old name
    assert "Traceback" not in err and "--inject" not in last


@pytest.mark.parametrize(("argv", "field", "allowed"), [
    (["--seed", "-1", "--prototype", "3"], "--seed", "[0, 2**63 - 1]"),
    (["--duration", "1e-9"], "--duration", "at least one exchange period"),
    (["--duration", "0.0001"], "--duration", "at least one exchange period"),
    (["--exchange-period", "0.01", "--duration", "0.005"], "--duration", "at least one exchange"),
])
def test_hil_simulate_refuses(argv, field, allowed, capsys):
    code, err = _run(cli.main, ["simulate", *argv, "--quiet"], capsys)
    assert code == 2, err
    assert field in err and allowed in err and "Traceback" not in err, err


@pytest.mark.parametrize("argv", [["study", "--seed", "-1"], ["rom", "build", "front", "pce",
                                                                 "--seed", "-3"]])
def test_other_seeds_refused(argv, capsys):
    code, err = _run(cli.main, argv, capsys)
    assert code == 2 and "--seed" in err, err


def test_slowest_rate_is_what_the_contract_carries():
    lay = load_contract().control.layouts["period_us"]
    assert lay.length == 16 and lay.maximum == 50_000  # 1 / 50 ms = 20 Hz
    assert load_contract().period_range_s == pytest.approx((50e-6, 0.05))
