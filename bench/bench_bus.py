"""CAN round trip and jitter at 1 kHz on the default transport and the virtual bus; codec costs.

Ping-pong: the pinger ticks on :class:`hil.link.clock.RealtimeClock` (1 ms period, the host's
settings: realtime pacing, SCHED_FIFO requested, GIL switch interval 0.1 ms), sends one 8-byte
frame per tick and waits for its echo; round trip = ``perf_counter_ns`` from before ``send`` to
the matching echo's return from ``recv``. N = 5000 pings after 200 warm-up pings; an echo not
back within ``TIMEOUT_S`` counts as lost. Jitter = spread of the round trip around its median
(p99 - p50, p99.9 - p50, max - p50) and the clock's lateness at each tick.

* ``loopback``: the default transport here (``auto`` without vcan0): the python-can-remote
  server child (:class:`hil.link.transport.LoopbackTransport`), the echo in a separate process
  (this script with ``--echo SPEC``): pinger -> server -> echo -> server -> pinger, 3 processes.
* ``virtual``: python-can ``virtual`` bus, echo in a second thread of the same process.

Codec: per-frame cost of the contract's generated codec (:mod:`hil.link.contract`, E2E CRC + alive
included) vs cantools ``Message.encode`` / ``decode`` on the same DBC (cantools is given crc/alive
values, it computes no CRC), batch-averaged (``per_batch`` calls per timed batch from Python).

    python bench/bench_bus.py [--quick]
"""

from __future__ import annotations

import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can
import numpy as np

import _timing as T  # noqa: N812

PING_ID = 0x300
PONG_ID = 0x301
STOP_ID = 0x3FF
PERIOD_NS = 1_000_000
N_PINGS = {"full": 5000, "quick": 1000}
WARMUP = 200
TIMEOUT_S = 0.05
GIL_SWITCH_INTERVAL_S = 1e-4  # as hil.host.loop sets it for its loop
CODEC = {"per_batch": 1000, "batches": (200, 50)}


# --------------------------------------------------------------------------- echo side
def _echo_loop(bus: can.BusABC, stop: threading.Event | None = None) -> int:
    """Answer every ping with the same payload on PONG_ID until a STOP frame (or ``stop``)."""
    n = 0
    while stop is None or not stop.is_set():
        msg = bus.recv(0.2)
        if msg is None:
            continue
        if msg.arbitration_id == STOP_ID:
            break
        if msg.arbitration_id == PING_ID:
            bus.send(can.Message(arbitration_id=PONG_ID, data=msg.data, is_extended_id=False))
            n += 1
    return n


def echo_main(spec: str) -> int:
    """``--echo SPEC``: the echo process of the loopback ping-pong."""
    from hil.link.bus import open_bus

    bus = open_bus(spec)
    try:
        sys.stdout.write("ECHO READY\n")
        sys.stdout.flush()
        _echo_loop(bus)
    finally:
        bus.shutdown()
    return 0


# --------------------------------------------------------------------------- ping side
def ping_pong(bus: can.BusABC, n: int) -> dict[str, Any]:
    """N paced pings on ``bus`` (an echo must be listening); distributions in us."""
    from hil.link.clock import RealtimeClock

    total = WARMUP + n
    rtt = np.full(total, np.nan)
    send_us = np.full(total, np.nan)
    late = np.zeros(total)
    lost = stale = 0
    clock_ns = time.perf_counter_ns
    switch = sys.getswitchinterval()
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    load = T.loadavg()
    clock = RealtimeClock(PERIOD_NS, pacing="realtime", realtime=True)
    try:
        with T.gc_paused(), clock:
            for k in range(total):
                clock.wait()
                late[k] = clock.lateness_ns / 1e3
                data = struct.pack("<Q", k)
                msg = can.Message(arbitration_id=PING_ID, data=data, is_extended_id=False)
                t0 = clock_ns()
                bus.send(msg)
                t1 = clock_ns()
                send_us[k] = (t1 - t0) / 1e3
                deadline = t0 + int(TIMEOUT_S * 1e9)
                while True:
                    left = (deadline - clock_ns()) / 1e9
                    got = bus.recv(left) if left > 0 else None
                    if got is None:
                        lost += k >= WARMUP
                        break
                    if got.arbitration_id == PONG_ID and bytes(got.data) == data:
                        rtt[k] = (clock_ns() - t0) / 1e3
                        break
                    stale += 1  # a late echo of an earlier (timed-out) ping
    finally:
        sys.setswitchinterval(switch)
    r = rtt[WARMUP:]
    ok = r[np.isfinite(r)]
    med = float(np.median(ok)) if ok.size else float("nan")
    return {
        "rtt": T.figure(ok, load, kind="single round trip"),
        "jitter_us": {"p99_minus_p50": round(float(np.percentile(ok, 99)) - med, 3),
                      "p99.9_minus_p50": round(float(np.percentile(ok, 99.9)) - med, 3),
                      "max_minus_p50": round(float(ok.max()) - med, 3)} if ok.size else {},
        "send_us": T.dist(send_us[WARMUP:]),
        "lateness_us": T.dist(late[WARMUP:]),
        "pings": n, "lost": int(lost), "stale_echoes": int(stale),
        "deadline_misses": int(np.sum(late[WARMUP:] > PERIOD_NS / 1e3)),
        "over_period": int(np.sum(ok > PERIOD_NS / 1e3)),
        "sched": clock.sched, "gil_switch_interval_s": GIL_SWITCH_INTERVAL_S,
        "loadavg_end": T.loadavg(),
    }


def bench_loopback(n: int) -> dict[str, Any]:
    from hil.link.bus import open_bus
    from hil.link.transport import LoopbackTransport

    with LoopbackTransport() as transport:
        child = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--echo", transport.spec],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
        try:
            line = child.stdout.readline() if child.stdout else ""
            if not line.startswith("ECHO READY"):
                raise RuntimeError(f"echo process did not start: {line!r}")
            bus = open_bus(transport.spec)
            try:
                out = ping_pong(bus, n)
                bus.send(can.Message(arbitration_id=STOP_ID, data=b"", is_extended_id=False))
            finally:
                bus.shutdown()
            child.wait(timeout=10)
        finally:
            if child.poll() is None:
                child.terminate()
                child.wait(timeout=5)
    out["transport"] = f"remote (python-can-remote server child on {transport.host}), echo " \
                       f"in another process"
    return out


def bench_virtual(n: int) -> dict[str, Any]:
    from hil.link.bus import open_bus

    channel = f"virtual:bench-bus-{time.monotonic_ns()}"
    stop = threading.Event()
    errors: list[BaseException] = []
    with open_bus(channel) as echo_bus, open_bus(channel) as bus:
        def run() -> None:
            try:
                _echo_loop(echo_bus, stop)
            except BaseException as err:  # re-raised below
                errors.append(err)

        thread = threading.Thread(target=run, name="bench-bus-echo", daemon=True)
        thread.start()
        try:
            out = ping_pong(bus, n)
        finally:
            stop.set()
            thread.join(timeout=5)
    if errors:
        raise errors[0]
    out["transport"] = "python-can virtual bus, echo in a second thread"
    return out


# --------------------------------------------------------------------------- codec
def bench_codec(quick: bool) -> dict[str, Any]:
    from hil.link.contract import load_contract

    contract = load_contract()
    db = contract.db
    per_batch = CODEC["per_batch"]
    n_batches = CODEC["batches"][1 if quick else 0]
    cmd, fb = contract.command, contract.feedback
    m_cmd = db.get_message_by_frame_id(cmd.frame_id)
    m_fb = db.get_message_by_frame_id(fb.frame_id)
    cmd_vals = (17, 12.5, 150.0, 0.5)
    fb_vals = (17, 520.0, 35.0)
    cmd_frames = [cmd.encode(*cmd_vals, alive=a) for a in range(16)]
    fb_frames = [fb.encode(*fb_vals, alive=a) for a in range(16)]
    cmd_dict = {"crc": 0, "alive": 3, **dict(zip(cmd.signals, cmd_vals, strict=True))}
    fb_dict = {"crc": 0, "alive": 3, **dict(zip(fb.signals, fb_vals, strict=True))}
    rx = contract.host_receiver()
    fb_id = fb.frame_id
    rng = range(per_batch)

    def ours_enc_cmd() -> None:
        enc = cmd.encode
        for i in rng:
            enc(i, 12.5, 150.0, 0.5, alive=i)

    def ours_dec_fb() -> None:
        dec = fb.decode
        for i in rng:
            dec(fb_frames[i & 15])

    def ours_e2e_fb() -> None:
        check = rx.check
        for i in rng:
            check(fb_id, fb_frames[i & 15])

    def ct_enc_cmd() -> None:
        enc = m_cmd.encode
        for _ in rng:
            enc(cmd_dict)

    def ct_dec_fb() -> None:
        dec = m_fb.decode
        for i in rng:
            dec(fb_frames[i & 15])

    def ours_dec_cmd() -> None:
        dec = cmd.decode
        for i in rng:
            dec(cmd_frames[i & 15])

    def ours_enc_fb() -> None:
        enc = fb.encode
        for i in rng:
            enc(i, 520.0, 35.0, alive=i)

    def ct_dec_cmd() -> None:
        dec = m_cmd.decode
        for i in rng:
            dec(cmd_frames[i & 15])

    def ct_enc_fb() -> None:
        enc = m_fb.encode
        for _ in rng:
            enc(fb_dict)

    cases = {
        "HostCommand encode": {"contract": ours_enc_cmd, "cantools": ct_enc_cmd},
        "HostCommand decode": {"contract": ours_dec_cmd, "cantools": ct_dec_cmd},
        "BenchFeedback encode": {"contract": ours_enc_fb, "cantools": ct_enc_fb},
        "BenchFeedback decode": {"contract": ours_dec_fb, "cantools": ct_dec_fb},
        "BenchFeedback E2E check (host receiver)": {"contract": ours_e2e_fb},
    }
    out: dict[str, Any] = {}
    for case, impls in cases.items():
        out[case] = {}
        for impl, fn in impls.items():
            load = T.loadavg()
            out[case][impl] = T.figure(T.time_batches(fn, n_batches, per_batch), load,
                                       kind="batch-averaged", per_batch=per_batch,
                                       batches=n_batches)
        line = "  ".join(f"{i} {v['us']['p50']:.3f}" for i, v in out[case].items())
        print(f"  {case:<40} {line}  [us/frame, medians]")
    # the values agree (cantools decodes the same frame to the same physical values)
    ours = fb.decode(fb_frames[0])[2]
    theirs = m_fb.decode(fb_frames[0], decode_choices=False)
    out["agreement_max_abs_diff"] = max(abs(float(theirs[s]) - float(v))
                                        for s, v in zip(fb.signals, ours, strict=True))
    out["notes"] = ("contract codec: generated Python, CRC8 + alive + range/NaN checks; "
                    "cantools: Message.encode(dict)/decode(bytes) with default strict range "
                    "checks, given crc/alive as plain signals (no CRC computed)")
    return out


def main() -> int:
    if len(sys.argv) == 3 and sys.argv[1] == "--echo":
        return echo_main(sys.argv[2])
    args = T.parser(__doc__.splitlines()[0]).parse_args()
    meta = T.run_meta()
    n = N_PINGS["quick" if args.quick else "full"]
    results: dict[str, Any] = {"quick": args.quick, "period_us": PERIOD_NS / 1e3,
                               "timeout_s": TIMEOUT_S, "warmup": WARMUP}
    for name, fn in (("loopback", bench_loopback), ("virtual", bench_virtual)):
        res = fn(n)
        results[name] = res
        s = res["rtt"]["us"]
        print(f"  {name:<8} rtt p50 {s['p50']:.1f} p99 {s['p99']:.1f} p99.9 {s['p99.9']:.1f} "
              f"max {s['max']:.1f} us  lost {res['lost']}  ({res['sched']}, "
              f"load {res['rtt']['loadavg'][0]})")
    print("codec (batch-averaged per frame):")
    results["codec"] = bench_codec(args.quick)
    T.write_result(T.result_path("bus", args.quick, args.out), meta, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
