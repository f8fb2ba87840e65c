"""`hil compare A.h5 B.h5`: NRMSE, max error and its time per signal, a difference plot;
`hil compare RUN.h5 --split`: the ROM error apart from the real-time coupling error."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.commands._common import DEFAULT_ROMS_DIR, emit
from hil.link.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare", help="compare two recordings signal by signal (B against the reference A), "
                        "or split a hybrid run's error (--split)",
        description="NRMSE = RMSE(reference, other) / (max - min of the reference) x 100 on the "
                    "common grid (the reference's samples both runs cover; the other "
                    "interpolated onto them)")
    p.add_argument("recordings", nargs="+", type=Path, metavar="RUN.h5",
                   help="A.h5 B.h5 (B against the reference A), or RUN.h5 with --split")
    p.add_argument("--signals", nargs="+", default=None, metavar="NAME",
                   help="signals to compare (default: Table 4 and Table 3 signals)")
    p.add_argument("--window", default=None, metavar="T0:T1",
                   help="compare only t in [T0, T1] [s] (20:37 the braking; 20: to the end)")
    p.add_argument("--split", action="store_true",
                   help="RUN.h5 alone: coupling error (run vs the offline run with the same "
                        "brakes) and ROM error (that offline run vs the offline FOM)")
    p.add_argument("--fom-reference", type=Path, default=None, metavar="FOM.h5",
                   help="with --split: an offline FOM run of the same run to reuse")
    p.add_argument("--roms", type=Path, default=DEFAULT_ROMS_DIR,
                   help="with --split: the ROM artifacts of the offline run")
    p.add_argument("--plot", type=Path, default=None, metavar="OUT.png",
                   help="difference plot (other - reference per signal)")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")


def run(args: argparse.Namespace) -> int:
    import math

    from hil.offline.compare import compare_recordings, parse_window, split_errors

    window = parse_window(args.window) if args.window else (-math.inf, math.inf)
    for path in [*args.recordings, *filter(None, [args.fom_reference])]:
        if not path.is_file():
            raise ConfigError(f"no such recording: {path}", field="RUN.h5")
    if args.split:
        if len(args.recordings) != 1:
            raise ConfigError(f"--split takes one recording, got {len(args.recordings)}",
                              field="--split")
        split = split_errors(args.recordings[0], roms_dir=args.roms, signals=args.signals,
                             window=window, fom_reference=args.fom_reference,
                             progress=sys.stderr.isatty())
        comparisons = [split.coupling, split.rom, split.total]
        document, lines = split.to_dict(), split.lines()
    else:
        if len(args.recordings) != 2:
            raise ConfigError(f"expected two recordings A.h5 B.h5 (or one with --split), got "
                              f"{len(args.recordings)}", field="RUN.h5")
        cmp = compare_recordings(*args.recordings, signals=args.signals, window=window)
        comparisons, document, lines = [cmp], cmp.to_dict(), cmp.lines()
    if args.plot is not None:
        from hil.offline.plot import plot_comparison

        document["plot"] = str(plot_comparison(comparisons, args.plot))
    if args.json:
        emit(document)
    else:
        print("\n".join(lines))
        if args.plot is not None:
            print(f"difference plot: {document['plot']}")
    return 0
