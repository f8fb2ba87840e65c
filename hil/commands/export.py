"""`hil export RUN.h5 --to RUN.mf4`: an HDF5 recording as ASAM MDF 4 (asammdf, CANape, CANoe)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.commands._common import add_overwrite_argument, check_outputs, emit
from hil.link.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="convert an HDF5 recording to ASAM MDF 4",
                       description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("run", type=Path, help="the HDF5 recording (hil simulate / hil-host --out)")
    p.add_argument("--to", type=Path, required=True,
                   help="the MF4 file to write (signals with units and comments, the delays on "
                        "their own master, the run metadata in the header)")
    add_overwrite_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")


def run(args: argparse.Namespace) -> int:
    from hil.offline.export import export_mf4

    if not args.run.is_file():
        raise ConfigError(f"expected an HDF5 recording, got {args.run} (no such file)",
                          field="run")
    if args.to.suffix.lower() != ".mf4":
        raise ConfigError(f"expected a .mf4 file, got {args.to}", field="--to")
    check_outputs({"--to": args.to}, overwrite=args.overwrite, inputs={"run": args.run})
    try:
        summary = export_mf4(args.run, args.to)
    except (OSError, ValueError) as err:
        raise ConfigError(f"cannot export {args.run}: {err}", field="run") from err
    if args.json:
        emit(summary)
    else:
        print(f"{summary['mf4']}: {summary['rows']} rows, {summary['channels']} channels, "
              f"complete={summary['complete']}")
    return 0
