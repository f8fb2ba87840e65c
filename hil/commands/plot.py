"""`hil plot RUN.h5 [--against REF.h5] [--out PNG]`: a summary picture of one run."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.commands._common import add_overwrite_argument, check_outputs
from hil.link.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="PNG of a recording: interface signals, brakes, delays",
                       description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("run", type=Path, help="the HDF5 recording")
    p.add_argument("--against", type=Path, default=None,
                   help="a reference recording drawn behind the run (e.g. hil simulate --out)")
    p.add_argument("--out", type=Path, default=None,
                   help="the picture to write, .png, .pdf or .svg (default: RUN.png beside the "
                        "recording)")
    add_overwrite_argument(p)


def run(args: argparse.Namespace) -> int:
    from hil.offline.plot import FIGURE_SUFFIXES, default_png, plot_run

    for option, path in (("run", args.run), ("--against", args.against)):
        if path is not None and not path.is_file():
            raise ConfigError(f"expected an HDF5 recording, got {path} (no such file)",
                              field=option)
    out = args.out if args.out is not None else default_png(args.run)
    if out.suffix.lower() not in FIGURE_SUFFIXES:
        raise ConfigError(f"expected a picture file ({', '.join(FIGURE_SUFFIXES)}), got {out}",
                          field="--out")
    check_outputs({"--out": out}, overwrite=args.overwrite,
                  inputs={"run": args.run, "--against": args.against})
    try:
        png = plot_run(args.run, against=args.against, out=out)
    except OSError as err:
        raise ConfigError(f"cannot write {out}: {err}", field="--out") from err
    print(png)
    return 0
