"""`hil transport [--port N]`: the websocket transport, detached, for whoever wants it.

A thin front end over :class:`hil.link.transport.LoopbackTransport` (the project's own
``BusRelay``, which speaks python-can-remote's websocket protocol on 127.0.0.1 only, serves no
files and refuses foreign Origins; docs/security.md): starts it, prints the ``--bus`` spec to
give both sides, and stays up on its own (it does not read stdin) until SIGINT or SIGTERM, then
stops the server. The default bus (``auto``) needs no broker; this is for users who prefer the
relay.
"""

from __future__ import annotations

import argparse
import signal
import threading

from hil.link.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("transport", help="run the websocket CAN transport on 127.0.0.1 until "
                                         "SIGINT/SIGTERM; prints the --bus spec to use")
    p.add_argument("--port", type=int, default=0,
                   help="TCP port on 127.0.0.1, 1..65535 (0: any free port, the default)")


def run(args: argparse.Namespace) -> int:
    from hil.link.transport import LoopbackTransport

    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port: expected 0..65535 (0: any free port), got {args.port}",
                          field="--port")
    stopped = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stopped.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    transport = LoopbackTransport(port=args.port)
    try:
        transport.start()
        print(f"transport up (pid {transport.pid}); pass to both sides:  --bus {transport.spec}",
              flush=True)
        while not stopped.wait(0.5):
            if transport.pid is None:
                print("transport: the server exited", flush=True)
                return 1
    finally:
        transport.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print("transport stopped", flush=True)
    return 0
