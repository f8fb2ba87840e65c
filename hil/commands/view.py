"""`hil view RUN.h5`: re-log an HDF5 recording into Rerun (for runs made without --rerun)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.commands._common import add_overwrite_argument, check_outputs
from hil.link.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="show an HDF5 recording in Rerun (viewer, stream or .rrd)",
                       description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("run", type=Path, help="the HDF5 recording")
    p.add_argument("--save", type=Path, default=None,
                   help="write a .rrd instead of opening a viewer")
    p.add_argument("--connect", default=None,
                   help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    add_overwrite_argument(p)


def run(args: argparse.Namespace) -> int:
    from hil.offline.view import display_missing, view_recording

    if not args.run.is_file():
        raise ConfigError(f"expected an HDF5 recording, got {args.run} (no such file)",
                          field="run")
    if args.save is not None and args.save.suffix.lower() != ".rrd":
        raise ConfigError(f"expected a .rrd file, got {args.save}", field="--save")
    check_outputs({"--save": args.save}, overwrite=args.overwrite, inputs={"run": args.run})
    if args.save is None and args.connect is None and display_missing():
        raise ConfigError(f"no display to open a Rerun viewer on ({display_missing()}); write a "
                          f"file with --save RUN.rrd (then open it with `rerun RUN.rrd` where "
                          f"there is a display) or stream to a running viewer with --connect "
                          f"rerun+http://HOST:9876/proxy", field="--save")
    rows = view_recording(args.run, save=args.save, connect=args.connect)
    print(f"{args.run}: {rows} rows sent to Rerun"
          + (f" ({args.save})" if args.save is not None else ""))
    return 0
