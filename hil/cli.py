"""The `hil` command line: simulate, rom, study, demo, latency, transport, export, plot, view,
contract, compare, config, fmu.

Configuration errors end before any run starts with exit code 2 and a one-line message naming the
field and what is allowed; a run that fails part-way exits 1 and leaves its outputs flushed and
marked incomplete; one ended by a signal (SIGINT, SIGTERM, SIGHUP) flushes and marks its outputs
the same way and exits 128 + the signal number (130, 143, 129; see hil.commands._signals).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from hil.commands import _signals
from hil.link.errors import ConfigError

#: sub-command -> module with `add_parser(subparsers)` and `run(args) -> exit code`
COMMANDS: dict[str, str] = {
    "simulate": "hil.commands.simulate",
    "rom": "hil.commands.rom",
    "study": "hil.commands.study",
    "demo": "hil.commands.demo",
    "latency": "hil.commands.latency",
    "transport": "hil.commands.transport",
    "export": "hil.commands.export",
    "plot": "hil.commands.plot",
    "view": "hil.commands.view",
    "contract": "hil.commands.contract",
    "compare": "hil.commands.compare",
    "config": "hil.commands.config",
    "fmu": "hil.commands.fmu",
}


#: sub-commands that take a run file (``--config RUN.toml``, hil.commands.runfile)
RUN_FILE_COMMANDS = ("simulate", "study")


def build_parser() -> argparse.ArgumentParser:
    from hil.commands._common import add_version_argument, explain
    from hil.commands.runfile import add_config_argument

    parser = argparse.ArgumentParser(prog="hil", description=__doc__.splitlines()[0])
    add_version_argument(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                help="run `hil COMMAND --help` for its options")
    for module in COMMANDS.values():
        importlib.import_module(module).add_parser(sub)
    for name in RUN_FILE_COMMANDS:
        add_config_argument(sub.choices[name])
    return explain(parser)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    """The arguments, a run file's options under the command line's (hil.commands.runfile)."""
    from hil.commands.runfile import parse_with_run_file

    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    command = parser.parse_args(argv).command
    if command not in RUN_FILE_COMMANDS:
        return parser.parse_args(argv)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parse_with_run_file(parser, argv, sub=sub.choices[command],
                               insert_at=argv.index(command) + 1)


def _store_config(args: argparse.Namespace) -> None:
    """The resolved configuration into the run's HDF5 recording (``hil config show RUN.h5``)."""
    from hil.offline.provenance import amend_recording

    out = getattr(args, "out", None)
    if getattr(args, "run_config", None) and out is not None:
        amend_recording(out, config=args.run_config)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = _parse(argv)
    except ConfigError as err:
        sys.stderr.write(f"hil: error: {err}\n")
        return 2
    restore = _signals.install()
    try:
        code = int(importlib.import_module(COMMANDS[args.command]).run(args))
        _store_config(args)
        return code
    except ConfigError as err:
        sys.stderr.write(f"hil: error: {err}\n")
        return 2
    except KeyboardInterrupt as err:
        what = str(err) or "interrupted"
        sys.stderr.write(f"hil: {what}; outputs flushed and marked incomplete\n")
        return _signals.exit_code(err)
    finally:
        restore()


if __name__ == "__main__":
    raise SystemExit(main())
