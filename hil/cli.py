"""The `hil` command line: simulate, rom, study, demo, latency, transport, export, plot, view,
contract, fmu.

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
    "fmu": "hil.commands.fmu",
}


def build_parser() -> argparse.ArgumentParser:
    from hil.commands._common import add_version_argument, explain

    parser = argparse.ArgumentParser(prog="hil", description=__doc__.splitlines()[0])
    add_version_argument(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                help="run `hil COMMAND --help` for its options")
    for module in COMMANDS.values():
        importlib.import_module(module).add_parser(sub)
    return explain(parser)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    restore = _signals.install()
    try:
        return int(importlib.import_module(COMMANDS[args.command]).run(args))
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
