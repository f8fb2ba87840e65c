"""What each piece of the per-frame path costs, warm and as the real-time loop sees it.

The exchange of both nodes is a chain of Python calls of a few µs each (docs/realtime.md). This
bench times each piece on its own, in one process, two ways:

* ``warm``: call after call (the caches hold the code and data), each call timed alone;
* ``after sleep``: each call after a 1 ms sleep, as a loop's first calls after its tick are.

Pieces, in the order a command travels: the host's E2E pack of a command
(``E2ESender.pack``), its ``can.Message``, the python-can ``udp_multicast`` datagram
(``pack_message``) and the same datagram from its template (``DatagramTemplate.pack``), the send
of a frame on the default bus (``send``: pack and ``sendto``; ``send_frame``: from the template,
without a ``can.Message``, as both nodes send when no frame log is kept), its receive
(``recvmsg`` and unpack), the datagram's unpack alone (``unpack_message``), the bench's handling
of a received command (``EcvtNode.on_message``: E2E check, plausibility, application) and the
host's check of a feedback (E2E check and plausibility).

    python bench/frame_path.py [--quick]

Writes ``bench/results/frame_path.json`` (``results/bench-quick/`` with ``--quick``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from hil.link.bus import open_bus, private_spec
from hil.link.contract import Check, Request, load_contract
from hil.link.contract.plausibility import Plausibility
from hil.link.contract.repetition import REQUEST_REPEATS
from hil.link.datagram import DatagramTemplate
from vps_emulator.node import EcvtNode

import _timing as T  # noqa: N812  (bench/ is on sys.path when run as a script)

#: samples per piece (full, quick): warm calls, calls after a sleep
SAMPLES = {"full": (5000, 1000), "quick": (1000, 200)}
SLEEP_S = 1e-3


def _time_each(fn: Callable[[int], Any], n: int, *, sleep_s: float = 0.0,
               prepare: Callable[[int], Any] | None = None) -> np.ndarray:
    """``fn(i)`` for i = 0..n-1, each call timed alone [us]: after ``prepare(i)`` (untimed)
    and then a sleep of ``sleep_s``, when given."""
    out = np.empty(n)
    clock = time.perf_counter_ns
    with T.gc_paused():
        for i in range(n):
            if prepare is not None:
                prepare(i)
            if sleep_s:
                time.sleep(sleep_s)
            t0 = clock()
            fn(i)
            out[i] = (clock() - t0) / 1e3
    return out


def _running_bench(contract: Any) -> tuple[EcvtNode, Any, Any]:
    """A bench node RUNNING in free mode on a virtual bus, and a command sender."""
    node_bus = open_bus("virtual:frame-path")
    node = EcvtNode(node_bus, mode="free")
    ctl = contract.control.sender_state()
    for request in (Request.CONFIGURE, Request.START):
        for _ in range(REQUEST_REPEATS):
            node.on_message(can.Message(
                arbitration_id=contract.control.frame_id, is_extended_id=False,
                data=ctl.pack(int(request), 0.003, 1000, 100, contract.version)))
    return node, node_bus, contract.command.sender_state()


def _pieces(contract: Any, tx: Any, rx: Any, total: int
            ) -> tuple[dict[str, Callable[[int], Any]], dict[str, int]]:
    """Each piece as ``fn(i)``, inputs prepared so that every call sees a fresh frame; and the
    count of calls that got (and accepted) a frame, where a call may not have."""
    cmd = contract.command.sender_state()
    cmd_id = contract.command.frame_id
    pdu = cmd.pack(1, 10.0, 20.0, 0.5)
    msg = can.Message(arbitration_id=cmd_id, data=pdu, is_extended_id=False, timestamp=1.0)
    datagram = pack_message(msg)
    template = DatagramTemplate(cmd_id, len(pdu))

    node, node_bus, bench_cmd = _running_bench(contract)
    commands = [can.Message(arbitration_id=cmd_id, is_extended_id=False,
                            data=bench_cmd.pack(i % 256, 10.0 + (i % 7) * 0.01, 20.0, 0.5))
                for i in range(total)]

    fb_tx = contract.feedback.sender_state()
    feedbacks = [fb_tx.pack(i % 256, 150.0 + (i % 5) * 0.1, 12.0) for i in range(total)]
    receiver = contract.host_receiver()
    plausible = Plausibility(contract.feedback, 1e-3)
    fb_id = contract.feedback.frame_id

    accepted = {"bench_on_command": 0, "host_feedback_check": 0, "bus_receive": 0,
                "bus_recv_frame": 0}

    def feedback_check(i: int) -> None:
        check, _, values = receiver.check(fb_id, feedbacks[i])
        accepted["host_feedback_check"] += plausible.check(values)[0] == Check.OK \
            and check <= Check.SKIPPED_COUNTER

    def send(i: int) -> None:
        tx.send(msg)

    def receive(i: int) -> None:
        # the frame sent just before (by ``prepare``): queued already
        accepted["bus_receive"] += rx.recv(0.01) is not None

    def recv_frame(i: int) -> None:
        accepted["bus_recv_frame"] += rx.recv_frame(0.01) is not None

    def on_command(i: int) -> None:
        applied = node.counters.applied
        node.on_message(commands[i])
        accepted["bench_on_command"] += node.counters.applied - applied

    pieces: dict[str, Callable[[int], Any]] = {
        "e2e_pack": lambda i: cmd.pack(i % 256, 10.0, 20.0, 0.5),
        "can_message": lambda i: can.Message(arbitration_id=cmd_id, data=pdu,
                                             is_extended_id=False, timestamp=1.0),
        "datagram_pack": lambda i: pack_message(msg),
        "datagram_template": lambda i: template.pack(pdu, 1.0),
        "bus_send": send,
        "bus_send_frame": lambda i: tx.send_frame(cmd_id, pdu, 1.0),
        "bus_receive": receive,
        "bus_recv_frame": recv_frame,
        "datagram_unpack": lambda i: unpack_message(datagram, replace={"timestamp": 1.0},
                                                    check=True),
        "bench_on_command": on_command,
        "host_feedback_check": feedback_check,
    }
    pieces["_close"] = lambda i: node_bus.shutdown()
    return pieces, accepted


DESCRIPTIONS = {
    "e2e_pack": "E2E pack of a command (E2ESender.pack)",
    "can_message": "its can.Message",
    "datagram_pack": "the udp_multicast datagram (pack_message)",
    "datagram_template": "the same datagram from its template (DatagramTemplate.pack)",
    "bus_send": "send on the default bus (pack and sendto)",
    "bus_send_frame": "the same send from the template (send_frame)",
    "bus_receive": "receive of a frame sent just before (recvmsg and unpack)",
    "bus_recv_frame": "the same receive without a can.Message (recv_frame)",
    "datagram_unpack": "the datagram's unpack alone (unpack_message)",
    "bench_on_command": "the bench's handling of a command (E2E check, plausibility, apply)",
    "host_feedback_check": "the host's check of a feedback (E2E check, plausibility)",
}


def main() -> None:
    args = T.parser(__doc__.splitlines()[0]).parse_args()
    meta = T.run_meta()
    warm_n, cold_n = SAMPLES["quick" if args.quick else "full"]
    contract = load_contract()
    spec = private_spec()
    results: dict[str, Any] = {"bus": spec.interface, "sleep_s": SLEEP_S, "pieces": {}}
    frame = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False)
    with open_bus(spec) as tx, open_bus(spec) as rx:
        for mode, n, sleep_s in (("warm", warm_n, 0.0), ("after_sleep", cold_n, SLEEP_S)):
            pieces, accepted = _pieces(contract, tx, rx, n + 1)
            for name, fn in pieces.items():
                if name.startswith("_"):
                    continue
                # a frame queued before each receive
                prepare = ((lambda i: tx.send(frame)) if name in ("bus_receive", "bus_recv_frame")
                           else None)
                if prepare is not None:
                    prepare(0)
                fn(0)  # the first frame (imports, caches): not timed, nor counted
                if name in accepted:
                    accepted[name] = 0
                samples = _time_each(lambda i, fn=fn: fn(i + 1), n, sleep_s=sleep_s,
                                     prepare=prepare)
                entry = results["pieces"].setdefault(name, {"what": DESCRIPTIONS[name]})
                entry[mode] = T.figure(samples, T.loadavg())
                if name in accepted:  # how many timed calls did the real work
                    entry[mode]["accepted"] = accepted[name]
                print(f"{name:20s} {mode:12s} p50 {entry[mode]['us']['p50']:7.2f} us  "
                      f"p99 {entry[mode]['us']['p99']:7.2f} us", flush=True)
                while rx.recv(0.0) is not None:  # nothing left for the next piece
                    pass
            pieces["_close"](0)
    T.write_result(T.result_path("frame_path", args.quick, args.out), meta, results)


if __name__ == "__main__":
    main()
