"""`python -m hil.commands.relay [--host 127.0.0.1] [--port 0]`: the bus relay's child process.

Started and stopped by :class:`hil.link.transport.LoopbackTransport` (not a `hil` sub-command:
`hil transport` is the one for users). Prints ``HIL-TRANSPORT LISTENING <host> <port>`` once it
listens and relays until stdin EOF, SIGTERM or SIGINT; exit 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hil.link.errors import BusConfigError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m hil.commands.relay",
                                     description="Relay a CAN bus between websocket clients.")
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to bind")
    parser.add_argument("--port", type=_port, default=0, help="TCP port (0: any free port)")
    parser.add_argument("--ignore-sigterm", action="store_true",
                        help="test hook: ignore SIGTERM, so that SIGKILL escalation is tested")
    return parser


def _port(text: str) -> int:
    if not text.isdigit() or not 0 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"expected 0..65535 (0: any free port), got {text!r}")
    return int(text)


def main(argv: Sequence[str] | None = None) -> int:
    from hil.link.relay import check_loopback, serve

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_loopback(args.host)
    except BusConfigError as err:
        parser.error(str(err))
    return serve(args.host, args.port, args.ignore_sigterm)


if __name__ == "__main__":
    sys.exit(main())
