"""`hil latency --rate HZ --duration S [--json]`: wake-up lateness of a SCHED_FIFO loop here."""

from __future__ import annotations

import argparse
from typing import Any

from hil.commands._common import emit, positive_float
from hil.link.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("latency", help="platform probe: wake-up lateness of a SCHED_FIFO loop "
                                       "(the role of cyclictest)")
    p.add_argument("--rate", type=positive_float("--rate", 0.0, 20000.0), default=1000.0,
                   help="loop rate [Hz]")
    p.add_argument("--duration", type=positive_float("--duration", 0.0, 3600.0), default=10.0,
                   help="how long to measure [s]")
    p.add_argument("--spin-us", type=float, default=None,
                   help="the clock's spin window before each tick [us] (default: the nodes' "
                        "own, 100 us capped at a tenth of the period; 0: sleep only, the "
                        "overshoot the window must cover)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")


def one_line(s: dict[str, Any]) -> str:
    """The figures in one line (also what `hil demo` prints first)."""
    late, over = s["lateness_us"], s["over_ms"]
    return (f"latency {s['rate_hz']:g} Hz x {s['duration_s']:g} s ({s['sched']}): lateness p50 "
            f"{late['p50']:.1f} us, p99 {late['p99']:.1f} us, p999 {late['p999']:.0f} us, max "
            f"{late['max'] / 1e3:.2f} ms; > 1/3/10 ms: {over['1']}/{over['3']}/{over['10']}")


def run(args: argparse.Namespace) -> int:
    from hil.link.latency import probe

    try:
        report = probe(args.rate, args.duration, spin_us=args.spin_us)
    except ValueError as err:
        raise ConfigError(str(err)) from err
    s = report.summary()
    if args.json:
        emit(s)
    else:
        print(one_line(s))
    return 0
