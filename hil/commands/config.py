"""`hil config show RUN.h5`: the resolved configuration a run was made with, as a run file."""

from __future__ import annotations

import argparse
from pathlib import Path

from hil.commands._common import emit
from hil.link.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="the resolved configuration stored in a recording")
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION",
                               help="show: print it")
    show = actions.add_parser("show", help="print a recording's configuration as a run file "
                                           "(TOML; `--config` takes it back)")
    show.add_argument("recording", type=Path, metavar="RUN.h5", help="an HDF5 recording")
    show.add_argument("--json", action="store_true", help="print it as one JSON document")


def run(args: argparse.Namespace) -> int:
    from hil.commands.runfile import to_toml
    from hil.host.recording.hdf5 import read_recording
    from hil.offline.provenance import run_config

    if not args.recording.is_file():
        raise ConfigError(f"no such recording: {args.recording}", field="RUN.h5")
    try:
        attrs = read_recording(args.recording)[1]
    except OSError as err:
        raise ConfigError(f"cannot read {args.recording}: {err}", field="RUN.h5") from err
    config = run_config(attrs)
    if not config:
        raise ConfigError(f"{args.recording} holds no resolved configuration (recorded by "
                          f"{attrs.get('source', 'an older version')} before run files)",
                          field="RUN.h5")
    if args.json:
        emit(config)
    else:
        print(f"# {args.recording}: {attrs.get('source', '')}, started "
              f"{attrs.get('started_utc', '?')}")
        print(to_toml(config), end="")
    return 0
