"""`hil contract --rate R [--bitrate B] [--fd]`: the contract's frames and the bus load they make.

Worst-case frame lengths with bit stuffing on a real CAN bus (hil.link.busload): classic CAN at
the bit rate, or CAN FD with the data phase at ``--data-bitrate``. The other kind is printed
too, so the choice is visible: at 5 kHz classic CAN at 1 Mbit/s cannot carry the exchange and
CAN FD can. On CAN FD each node's status rides with its exchange frame in one container frame
(hil.link.container), as the nodes send them; ``--separate`` prints the frames each apart.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from typing import Any

from hil.commands._common import emit, positive_float


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("contract", help="the CAN contract's frames and their bus load at an "
                                        "exchange rate (classic CAN or CAN FD)")
    p.add_argument("--rate", type=positive_float("--rate", 0.0, 20000.0), required=True,
                   help="exchange rate [Hz]")
    p.add_argument("--bitrate", type=positive_float("--bitrate", 0.0, 1e6), default=1e6,
                   help="nominal (arbitration) bit rate [bit/s], at most 1e6 (default 1e6)")
    p.add_argument("--fd", action="store_true",
                   help="CAN FD with bit-rate switch (data phase at --data-bitrate)")
    p.add_argument("--data-bitrate", type=positive_float("--data-bitrate", 0.0, 8e6),
                   default=5e6, help="CAN FD data-phase bit rate [bit/s] (default 5e6)")
    p.add_argument("--separate", action="store_true",
                   help="CAN FD: every frame in its own, no container frames")
    p.add_argument("--auth", action="store_true",
                   help="authenticated mode: every frame 20 bytes (CAN FD only)")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")


def _budgets(args: argparse.Namespace) -> tuple[Any, Any]:
    from hil.link.auth import AUTH_FRAME_LENGTH
    from hil.link.busload import budget
    from hil.link.contract import load_contract

    contract = load_contract()
    fd = budget(contract, args.rate, bitrate=args.bitrate, data_bitrate=args.data_bitrate,
                n_bytes=AUTH_FRAME_LENGTH if args.auth else None, containers=not args.separate)
    classic = None if args.auth else budget(contract, args.rate, bitrate=args.bitrate)
    return (fd, classic) if args.fd or args.auth else (classic, fd)


def run(args: argparse.Namespace) -> int:
    chosen, other = _budgets(args)
    if args.json:
        emit({"chosen": {**asdict(chosen), "kind": chosen.kind, "verdict": chosen.verdict()},
              "other": None if other is None else {"kind": other.kind, "load": other.load,
                                                   "verdict": other.verdict()}})
        return 0
    print(f"frames on {chosen.kind} at {args.rate:g} exchanges/s (worst-case bit stuffing):")
    width = max(14, *(len(f.name) + 1 for f in chosen.frames))
    print(f"  {'frame':<{width}}{'id':>6}{'bytes':>7}{'per s':>9}{'us each':>9}{'load':>8}")
    for f in chosen.frames:
        print(f"  {f.name:<{width}}{f'0x{f.frame_id:03X}':>6}{f.n_bytes:>7}{f.per_s:>9.0f}"
              f"{f.time_us:>9.1f}{f.load * 100:>7.1f}%")
    print(chosen.verdict())
    if other is not None:
        print(f"(for comparison: {other.verdict()})")
    return 0
