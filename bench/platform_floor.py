"""The floor of the exchange on this machine: host and bench doing nothing but the exchange.

The real-time targets of the project (host compute, deadline misses, commands unanswered, feedback
age at 1, 2 and 5 kHz) are bounded from below by what the platform does for any program: its
wake-ups, its ``sendto``/``recv`` on the interface-local multicast group, its stalls. This bench
measures that floor with two minimal implementations of the same exchange (no model, no checks,
no recording), each as two processes (host and bench, ``SCHED_FIFO``):

* ``c``: ``bench/platform_floor.c``, built here with the system C compiler (``-O2``);
* ``python``: the same loop in plain Python (``socket``, ``struct``), the floor of any Python
  implementation.

The host wakes on an absolute clock (a sleep to a spin window before the deadline, then a spin),
drains the feedback that arrived, sends command ``k`` and sleeps again; the bench blocks on its
group and answers the newest queued command only (an overtaken command stays unanswered, as on the
project's bench). Figures per run, in the project's definitions: deadline misses (a wake-up later
than one period), host time from the wake-up to the command sent (``host_us``: the drain and the
send, the part of the project's host compute that is the exchange itself), feedback age at each
exchange (``k`` minus the newest command answered), commands unanswered (the last 10 excluded),
and the round trip (command sent to its feedback's kernel receive timestamp, so not rounded up to
the host's next tick).

    python bench/platform_floor.py [--rates 1000,2000,5000] [--seconds 20] [--runs 3]
                                    [--impl c,python] [--spin clock,poll] [--spin-us 100]
                                    [--host-cpu N] [--quick]

Writes ``bench/results/platform_floor.json`` (``results/bench-quick/`` with ``--quick``).
"""

from __future__ import annotations

import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hil.link.multicast import multicast_ifindex

import _timing as T  # noqa: N812  (bench/ is on sys.path when run as a script)

#: a group of its own (interface-local: never leaves the host), not the project's default bus
GROUP = "ff01::706c:6174:666c"
PORT = 47310
SOURCE = Path(__file__).with_name("platform_floor.c")
#: int64 fields per exchange in the record both implementations write
FIELDS = ("lateness_ns", "host_ns", "age", "t_send_ns", "t_feedback_ns")
#: the last commands of a run, still in flight at its end: not counted unanswered
IN_FLIGHT = 10
FRAME = struct.Struct("=qq")  # k, t_send_ns (the C frame_t)
READY, END = -2, -1
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_STAMP = struct.Struct("@qq")  # struct timespec
#: the issue's acceptance at 2 and 5 kHz, the part a floor can be held to
MAX_MISS_PCT, MAX_UNANSWERED_PCT, AGE_P50 = 0.5, 1.0, 1


def build(workdir: Path) -> Path:
    """``platform_floor.c`` compiled into ``workdir`` (the path of the program)."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("platform_floor: no C compiler (cc/gcc) on PATH; set CC")
    exe = workdir / "platform_floor"
    subprocess.run([cc, "-O2", "-Wall", "-o", str(exe), str(SOURCE)], check=True)
    return exe


def _group_socket(ifindex: int, port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_IF, ifindex)
    s.bind((GROUP, port, 0, ifindex))
    s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP,
                 socket.inet_pton(socket.AF_INET6, GROUP) + struct.pack("@I", ifindex))
    return s


def _enter_fifo(priority: int, cpu: int) -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as err:
        print(f"platform_floor: SCHED_FIFO refused ({err})", file=sys.stderr)
    if cpu >= 0:
        os.sched_setaffinity(0, {cpu})


def python_bench(ifindex: int, port: int, cpu: int) -> None:
    """The bench of the ``python`` floor: answer the newest queued command, until ``k < 0``."""
    _enter_fifo(49, cpu)
    s = _group_socket(ifindex, port)
    to = (GROUP, port + 1, 0, ifindex)
    recv, sendto = s.recv, s.sendto
    sendto(FRAME.pack(READY, 0), to)
    while True:
        newest = recv(64)
        s.setblocking(False)
        try:
            while True:
                newest = recv(64)
        except BlockingIOError:
            pass
        s.setblocking(True)
        if FRAME.unpack(newest)[0] == END:
            return
        sendto(newest, to)


def python_host(rate: int, seconds: float, spin_us: int, spin_mode: str, ifindex: int, port: int,
                cpu: int, out: Path) -> None:
    """The host of the ``python`` floor (the C host's loop, line for line)."""
    poll = spin_mode == "poll"
    period = 1_000_000_000 // rate
    n = int(seconds * rate)
    spin = spin_us * 1000
    s = _group_socket(ifindex, port + 1)
    s.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    bench = subprocess.Popen([sys.executable, __file__, "--serve-bench", str(ifindex),
                              str(port), str(cpu_of_bench(cpu))])
    s.settimeout(10.0)
    try:
        while FRAME.unpack(s.recv(64))[0] != READY:  # until the bench has joined
            pass
    except TimeoutError:
        bench.kill()
        raise SystemExit("platform_floor: the bench did not join in 10 s") from None
    s.setblocking(False)
    _enter_fifo(50, cpu)
    to = (GROUP, port, 0, ifindex)
    rec = np.zeros((n, len(FIELDS)), dtype=np.int64)
    lateness, host, age, t_send, t_fb = (rec[:, i] for i in range(len(FIELDS)))
    clock, real, sleep, recvmsg, sendto, pack, unpack = (
        time.perf_counter_ns, time.time_ns, time.sleep, s.recvmsg, s.sendto, FRAME.pack,
        FRAME.unpack)
    space = socket.CMSG_SPACE(_STAMP.size)

    def stamp(ancillary: list[tuple[int, int, bytes]]) -> int:
        for level, kind, data in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                sec, nsec = _STAMP.unpack(data[:_STAMP.size])
                return sec * 1_000_000_000 + nsec
        return 0

    def take() -> int:
        """The next queued feedback, its kernel receive time noted: the command it answers (-1:
        none of this run's; BlockingIOError: none queued)."""
        data, ancillary, _, _ = recvmsg(64, space)
        j = unpack(data)[0]
        if not 0 <= j < n:
            return -1
        if t_fb[j] == 0:
            t_fb[j] = stamp(ancillary)
        return j

    latest = -1
    due = clock() + 10 * period
    for k in range(n):
        t = clock()
        if due - spin - t > 0:
            sleep((due - spin - t) * 1e-9)
        t = clock()
        while t < due:
            if poll:
                try:
                    latest = max(latest, take())
                except BlockingIOError:
                    pass
            t = clock()
        wake = t
        try:
            while True:
                latest = max(latest, take())
        except BlockingIOError:
            pass
        sent = real()
        sendto(pack(k, sent), to)
        done = clock()
        lateness[k] = wake - due
        host[k] = done - wake
        age[k] = -1 if latest < 0 else k - latest
        t_send[k] = sent
        due += period
    time.sleep(0.02)  # the last answers
    try:
        while True:
            take()
    except BlockingIOError:
        pass
    sendto(pack(END, 0), to)
    try:
        bench.wait(1.0)
    except subprocess.TimeoutExpired:  # the end frame lost
        bench.kill()
        bench.wait()
    rec.tofile(out)


def cpu_of_bench(host_cpu: int) -> int:
    """The bench's CPU when the host is pinned (the other one of two), else unpinned."""
    if host_cpu < 0:
        return -1
    others = sorted(os.sched_getaffinity(0) - {host_cpu})
    return others[0] if others else -1


def summary(rec: np.ndarray, rate: int) -> dict[str, Any]:
    """The figures of one run from its records (the project's definitions)."""
    period = 1e9 / rate
    lateness, host, age, t_send, t_fb = (rec[:, i] for i in range(len(FIELDS)))
    counted = t_fb[:-IN_FLIGHT]
    answered = t_fb > 0
    unanswered = int((counted == 0).sum())
    misses = int((lateness > period).sum())
    ages = age[age >= 0]
    return {
        "exchanges": int(rec.shape[0]),
        "deadline_misses": misses,
        "miss_pct": round(100.0 * misses / rec.shape[0], 3),
        "unanswered": unanswered,
        "unanswered_pct": round(100.0 * unanswered / counted.size, 3),
        "age_p50": float(np.median(ages)) if ages.size else None,
        "age_max": int(ages.max()) if ages.size else None,
        "host_us": T.dist(host / 1e3, digits=2),
        "lateness_us": T.dist(lateness / 1e3, digits=2),
        "rtt_us": T.dist((t_fb[answered] - t_send[answered]) / 1e3, digits=2),
    }


def meets(fig: dict[str, Any]) -> bool:
    """The acceptance a floor can be held to: misses, unanswered, feedback age p50."""
    return (fig["miss_pct"] <= MAX_MISS_PCT and fig["unanswered_pct"] <= MAX_UNANSWERED_PCT
            and fig["age_p50"] == AGE_P50)


def run_once(impl: str, exe: Path | None, rate: int, seconds: float, spin_us: int,
             spin_mode: str, host_cpu: int, port: int, workdir: Path) -> dict[str, Any]:
    ifindex = multicast_ifindex(GROUP)
    out = workdir / f"{impl}-{spin_mode}-{rate}.bin"
    if impl == "c":
        assert exe is not None
        cmd = [str(exe), str(rate), str(seconds), str(spin_us), spin_mode, GROUP, str(ifindex),
               str(port), str(host_cpu), str(cpu_of_bench(host_cpu)), str(out)]
    else:
        cmd = [sys.executable, __file__, "--serve-host", str(rate), str(seconds), str(spin_us),
               spin_mode, str(ifindex), str(port), str(host_cpu), str(out)]
    subprocess.run(cmd, check=True, timeout=seconds + 30)
    rec = np.fromfile(out, dtype=np.int64).reshape(-1, len(FIELDS))
    out.unlink()
    return summary(rec, rate)


def _median(runs: list[dict[str, Any]], *path: str) -> float:
    values = []
    for r in runs:
        v: Any = r
        for p in path:
            v = v[p]
        values.append(v)
    return float(np.median(values))


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--serve-bench":
        python_bench(*(int(a) for a in sys.argv[2:5]))
        return
    if len(sys.argv) > 1 and sys.argv[1] == "--serve-host":
        a = sys.argv[2:]
        python_host(int(a[0]), float(a[1]), int(a[2]), a[3], int(a[4]), int(a[5]), int(a[6]),
                    Path(a[7]))
        return
    p = T.parser(__doc__.splitlines()[0])
    p.add_argument("--rates", default="1000,2000,5000", help="exchange rates [Hz], comma-separated")
    p.add_argument("--seconds", type=float, default=20.0, help="seconds per run")
    p.add_argument("--runs", type=int, default=3, help="runs per implementation and rate")
    p.add_argument("--impl", default="c,python", help="implementations: c, python")
    p.add_argument("--spin-us", type=int, default=100,
                   help="the spin window before each deadline [us] (the project's clock: 100)")
    p.add_argument("--spin", default="clock,poll",
                   help="spin windows: clock (read the clock only, as the project's clock) and/or "
                        "poll (drain the feedback socket while spinning)")
    p.add_argument("--host-cpu", type=int, default=-1,
                   help="pin the host to this CPU and the bench to another (default: unpinned)")
    args = p.parse_args()
    if args.quick:
        args.runs, args.seconds = 1, 2.0
    rates = [int(r) for r in args.rates.split(",")]
    impls = args.impl.split(",")
    spins = args.spin.split(",")
    for impl in impls:
        if impl not in ("c", "python"):
            raise SystemExit(f"--impl: {impl!r} is not one of c, python")
    for spin in spins:
        if spin not in ("clock", "poll"):
            raise SystemExit(f"--spin: {spin!r} is not one of clock, poll")
    meta = T.run_meta()
    results: dict[str, Any] = {"group": GROUP, "seconds": args.seconds, "spin_us": args.spin_us,
                               "host_cpu": args.host_cpu, "rates": {}}
    variants = [f"{impl}-{spin}" for impl in impls for spin in spins]
    total = len(rates) * len(variants) * args.runs
    done = 0
    with tempfile.TemporaryDirectory(prefix="platform-floor-") as tmp:
        workdir = Path(tmp)
        exe = build(workdir) if "c" in impls else None
        # interleaved: run i of every implementation and rate before run i+1 of any
        by_key: dict[tuple[int, str], list[dict[str, Any]]] = {}
        for _ in range(args.runs):
            for rate in rates:
                for variant in variants:
                    impl, spin = variant.split("-")
                    fig = run_once(impl, exe, rate, args.seconds, args.spin_us, spin,
                                   args.host_cpu, PORT + 2 * (done % 50), workdir)
                    fig["loadavg"] = T.loadavg()
                    fig["meets"] = meets(fig)
                    by_key.setdefault((rate, variant), []).append(fig)
                    done += 1
                    print(f"[{done}/{total}] {variant:12s} {rate:5d} Hz"
                          f"  misses {fig['miss_pct']:6.3f} %"
                          f"  unanswered {fig['unanswered_pct']:6.3f} %  age p50 {fig['age_p50']}"
                          f"  host p50 {fig['host_us']['p50']:6.1f} us"
                          f"  rtt p50 {fig['rtt_us']['p50']:6.1f} us"
                          f"  {'meets' if fig['meets'] else 'does not meet'}", flush=True)
    for (rate, variant), runs in by_key.items():
        entry = results["rates"].setdefault(str(rate), {})
        entry[variant] = {
            "runs": runs,
            "meeting": sum(r["meets"] for r in runs),
            "median": {
                "miss_pct": _median(runs, "miss_pct"),
                "unanswered_pct": _median(runs, "unanswered_pct"),
                "host_us_p50": _median(runs, "host_us", "p50"),
                "host_us_p99": _median(runs, "host_us", "p99"),
                "rtt_us_p50": _median(runs, "rtt_us", "p50"),
                "rtt_us_p99": _median(runs, "rtt_us", "p99"),
            },
        }
    T.write_result(T.result_path("platform_floor", args.quick, args.out), meta, results)


if __name__ == "__main__":
    main()
