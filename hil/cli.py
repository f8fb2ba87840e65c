"""The `hil` command line: simulate, rom, study, demo, latency, transport.

Configuration errors end before any run starts with exit code 2 and a one-line message naming the
field and what is allowed; a run that fails part-way exits 1 and leaves its outputs flushed and
marked incomplete; an interrupted one exits 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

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
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hil", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for module in COMMANDS.values():
        importlib.import_module(module).add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(importlib.import_module(COMMANDS[args.command]).run(args))
    except ConfigError as err:
        sys.stderr.write(f"hil: error: {err}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("hil: interrupted; outputs flushed and marked incomplete\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
