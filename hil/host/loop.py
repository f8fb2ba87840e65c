"""The host's exchange loop: read feedback, step the numerical substructures, send the command.

One exchange k (time t_k = k T) in the loop thread::

    wait for the clock (realtime) -> drain received frames (E2E-check each; newest valid
    feedback wins) -> command_k = host outputs at t_k -> send it -> advance engine, body and
    brakes over [t_k, t_k+1] on the held feedback -> record -> (lockstep: wait for the reply)

The bench answers command k with its outputs after one period (echoing seq k), which the host
uses at exchange k+1: the Jacobi scheme of the offline simulator, so a lockstep run over the bus
reproduces `hil simulate` up to the contract's quantisation.

Nothing in the tick allocates, logs or touches a file: recorders read the preallocated arrays
behind a watermark (Rerun from its own thread; HDF5 blocks and the frame log from the
``host-outputs`` thread).

Fault handling (docs/faults.md): invalid frames are rejected and counted, never applied; in free
sync a missing feedback is held and aged, and the N-th exchange in a row in which no newer
feedback arrived (``max_feedback_loss = N``) ends the run before integrating that exchange; a bus
error ends it at once (:class:`BusLostError`); a NaN in the host state ends it
(``NumericalFault``). Every way out closes the outputs marked ``complete = False`` with the reason.
"""

from __future__ import annotations

import collections
import gc
import logging
import subprocess
import sys
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import can
import numpy as np

from hil.link.clock import RealtimeClock, realtime_io
from hil.link.contract import Check, Reason, Request, State, load_contract
from hil.host.delays import DelayStats
from hil.link.errors import ConfigError, HilError, HilTimeoutError
from hil.host.signals import SIGNAL_UNITS
from hil.link.threads import BackgroundLoop
from models.errors import NumericalFault
from models.parameters import PrototypeParameters

logger = logging.getLogger(__name__)

#: names and units of the per-exchange delay series recorded next to the signals
DELAY_UNITS: dict[str, str] = {"rtt_us": "us", "feedback_age": "periods",
                               "compute_us": "us", "lateness_us": "us"}
#: returned by Host._receive when no frame arrived in time
NO_FRAME = object()
#: GIL hand-over interval while the loop runs [s] (Python's default is 5 ms)
GIL_SWITCH_INTERVAL_S = 1e-4
#: HDF5 rows are written in blocks of this many exchanges, by the output thread
HDF5_BLOCK = 1000
#: the output thread wakes this often [s]
OUTPUT_INTERVAL_S = 0.1


class BusLostError(HilError, ConnectionError):
    """A bus operation failed (server gone, interface down): the run cannot go on."""


class BenchLostError(HilError, RuntimeError):
    """The bench stopped answering, left RUNNING, or its feedback was invalid for too long."""

    def __init__(self, message: str, *, k: int, periods: int = 0) -> None:
        super().__init__(message)
        #: exchange index at which the loss was detected
        self.k = k
        #: periods between the last valid feedback and the detection
        self.periods = periods


@dataclass
class HostConfig:
    """Everything a host run needs (validated by :meth:`validate`)."""

    bus: str = "auto"
    brakes: str = "fom"
    prototype: PrototypeParameters = field(default_factory=PrototypeParameters.nominal)
    duration: float = 45.0
    rate_hz: float = 1000.0
    pacing: str = "realtime"
    sync: str | None = None  # default: free with realtime pacing, lockstep with fast
    spawn_vps: bool = False
    out: Path | None = None
    rerun_file: Path | None = None
    rerun_connect: str | None = None
    log_frames: Path | None = None
    roms_dir: Path = Path("results/roms")
    #: N: the run ends at the exchange where N exchanges in a row lacked fresh valid feedback
    #: (the last valid value is held over the first N - 1 of them)
    #: stream every n-th exchange to Rerun (the HDF5 keeps all): 4 -> 250 Hz at 1 kHz, light
    #: enough that the logger thread never costs the loop its deadline
    rerun_decimate: int = 4
    max_feedback_loss: int = 3
    #: the bench's watchdog: N of its periods in a row without a fresh valid command -> safe stop
    watchdog_periods: int = 3
    lockstep_timeout: float = 1.0
    start_timeout: float = 30.0
    host_step: float = 1e-4
    inject: str = ""
    inject_bench: str = ""
    seed: int = 0
    progress: bool = False
    #: upper bound of ``duration`` [s]: the 45 s scenario; only the soak (bench/soak.py) raises
    #: it (after 45 s the scenario idles: no throttle, no brake); the CLI keeps --duration <= 45
    duration_limit: float = 45.0
    #: driving inputs (models.scenario.Scenario); None: the paper scenario
    scenario: Any = None

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def sync_mode(self) -> str:
        if self.sync is not None:
            return self.sync
        return "free" if self.pacing == "realtime" else "lockstep"

    def validate(self) -> None:
        """Check every field; raise one :class:`ConfigError` listing all problems."""
        problems: list[tuple[str, str]] = []
        allowed = ("fom", "pce", "ffnn", "mixed", "narx-pce", "narx-ffnn", "narx-mixed")
        if self.brakes not in allowed:
            problems.append(("--brakes", f"expected {'|'.join(allowed)}, got {self.brakes!r}"))
        if not 0.0 < self.duration <= self.duration_limit:
            problems.append(("--duration", f"expected (0, {self.duration_limit:g}] s, got "
                                           f"{self.duration}"))
        if not 10.0 <= self.rate_hz <= 10000.0:
            problems.append(("--rate", f"expected [10, 10000] Hz, got {self.rate_hz}"))
        else:
            ratio = self.period_s / self.host_step
            if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
                problems.append(("--rate", f"the period 1/rate must be a whole multiple of the "
                                           f"{self.host_step * 1e3:g} ms host step, got "
                                           f"{self.rate_hz} Hz"))
        if self.pacing not in ("realtime", "fast"):
            problems.append(("--pacing", f"expected realtime|fast, got {self.pacing!r}"))
        if self.sync not in (None, "lockstep", "free"):
            problems.append(("--sync", f"expected lockstep|free, got {self.sync!r}"))
        if self.sync == "free" and self.pacing == "fast":
            problems.append(("--sync", "free sync needs --pacing realtime (a free-running bench "
                                       "keeps wall-clock time)"))
        if self.spawn_vps and self.bus.startswith("virtual"):
            problems.append(("--spawn-vps", "a virtual bus links one process only; use auto, "
                                            "remote:... or socketcan:..."))
        if not 1 <= self.max_feedback_loss <= 1000:
            problems.append(("--max-feedback-loss", f"expected [1, 1000] periods, got "
                                                    f"{self.max_feedback_loss}"))
        if not 1 <= self.watchdog_periods <= 255:
            problems.append(("--watchdog-periods", f"expected [1, 255] periods, got "
                                                   f"{self.watchdog_periods}"))
        if not 0.0 < self.lockstep_timeout <= 60.0:
            problems.append(("--lockstep-timeout", f"expected (0, 60] s, got "
                                                   f"{self.lockstep_timeout}"))
        if not 0.0 < self.start_timeout <= 600.0:
            problems.append(("start_timeout", f"expected (0, 600] s, got {self.start_timeout}"))
        for name, spec in (("--inject", self.inject), ("--inject-vps", self.inject_bench)):
            if spec:
                from hil.link.faults import FaultInjector

                try:
                    FaultInjector.from_spec(spec, seed=self.seed)
                except ValueError as err:
                    problems.append((name, str(err)))
        if self.inject_bench and not self.spawn_vps:
            problems.append(("--inject-vps", "needs --spawn-vps (pass --inject to your own "
                                             "vps-emulator instead)"))
        for name, path in (("--out", self.out), ("--rerun", self.rerun_file),
                           ("--log-frames", self.log_frames)):
            if path is not None and not _writable(Path(path)):
                problems.append((name, f"output path {path} is not writable"))
        if self.log_frames is not None and Path(self.log_frames).suffix.lower() not in (
                ".blf", ".asc", ".log", ".csv", ".trc"):
            problems.append(("--log-frames", f"expected a .blf, .asc, .log, .csv or .trc file, "
                                             f"got {self.log_frames}"))
        if problems:
            message = "; ".join(f"{f}: {m}" for f, m in problems)
            err = ConfigError(message)
            err.field = problems[0][0]
            raise err


def _writable(path: Path) -> bool:
    parent = path.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        probe = parent / f".probe-{time.monotonic_ns()}"
        probe.touch()
        probe.unlink()
    except OSError:
        return False
    return True


@dataclass
class HostResult:
    """What a host run produced (the `hil-host --json` object is :meth:`summary`)."""

    steps: int
    complete: bool
    reason: str
    delays: dict[str, Any]
    frames_sent: int
    frames_received: int
    frames_rejected: int
    frames_lost: int
    sched: str
    sync: str
    pacing: str
    brakes: str
    counters: dict[str, int]
    signals: dict[str, np.ndarray]
    detection_periods: int = 0
    bench_state: str = ""
    #: last exchange whose command got a valid feedback (-1: none)
    last_answered: int = -1
    #: exchange at which the loop stopped (n when complete)
    stop_exchange: int = 0
    #: the feedback stream as the host saw it: received (after host-side injection), accepted,
    #: rejected (by E2E verdict), plus injected faults
    feedback: dict[str, int] = field(default_factory=dict)
    faults: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        d = self.delays
        return {
            "steps": self.steps,
            "complete": self.complete,
            **({"reason": self.reason} if self.reason else {}),
            "brakes": self.brakes,
            "sync": self.sync,
            "pacing": self.pacing,
            "sched": self.sched,
            "deadline_misses": d["deadline_misses"],
            "frames_sent": self.frames_sent,
            "frames_received": self.frames_received,
            "frames_lost": self.frames_lost,
            "frames_rejected": self.frames_rejected,
            "frames_late": d["late"],
            "rtt_us": d["rtt_us"],
            "feedback_age_periods": d["feedback_age_periods"],
            "compute_us": d["compute_us"],
            "lateness_us": d["lateness_us"],
            "counters": self.counters,
            "bench_state": self.bench_state,
            "detection_periods": self.detection_periods,
            "last_answered_exchange": self.last_answered,
            "stop_exchange": self.stop_exchange,
            "feedback": self.feedback,
            "checks": d["checks"],
            **({"faults": self.faults} if self.faults else {}),
        }


class Host:
    """The numerical side of the hybrid model behind a CAN bus (a context manager).

    ``Host(config, slots)`` opens the bus (and the loopback transport, and the emulator child
    with ``spawn_vps``), ``run()`` does the handshake and the exchange loop, ``close()`` stops the
    bench and releases everything, whatever happened.
    """

    def __init__(self, config: HostConfig, slots: tuple[tuple[str, Any], tuple[str, Any]],
                 *, bus: can.BusABC | None = None, injector=None) -> None:
        from hil.link.bus import open_bus, parse_bus_spec, resolve_bus
        from models.hybrid import SIGNALS, HybridModel

        config.validate()
        self.config = config
        self.contract = load_contract()
        self.rx = self.contract.host_receiver()
        self._tx_cmd = self.contract.command.sender_state()
        self._tx_ctl = self.contract.control.sender_state()
        self._tx_status = self.contract.host_status.sender_state()
        self._seq_mod = 1 << self.contract.command.layouts["seq"].length
        self._fb_id = self.contract.feedback.frame_id
        if injector is None and config.inject:
            from hil.link.faults import FaultInjector

            injector = FaultInjector.from_spec(config.inject, seed=config.seed)
        self.injector = injector
        self.n = round(config.duration * config.rate_hz)
        self.period_ns = round(1e9 / config.rate_hz)
        self.model = HybridModel(config.prototype, brakes_front=slots[0], brakes_rear=slots[1],
                                 exchange_period=config.period_s, host_step=config.host_step,
                                 scenario=config.scenario)
        # Compile the per-exchange path now, not in the first tick (then back to t = 0).
        self.model.host_command(0.0)
        self.model.advance_host(0.0, 0.0, 0)
        self.model.reset()
        self.signals = SIGNALS
        self.record = np.full((self.n + 1, len(SIGNALS)), np.nan)
        self.delay_series = np.full((self.n, len(DELAY_UNITS)), np.nan)
        self.stats = DelayStats(self.n, self.period_ns, seq_modulus=self._seq_mod)
        self.frames_sent = 0
        self.frames_received = 0
        #: feedback frames received (after host-side injection), accepted, rejected
        self.fb_received = 0
        self.fb_accepted = 0
        self.fb_rejected = 0
        #: feedback frames that arrived corrupted and were then dropped/corrupted by our injector
        self.fb_refaulted = 0
        self.bench_state = State.INIT
        self.bench_reason = Reason.NONE
        self._closed = False
        self._child: subprocess.Popen[bytes] | None = None
        self._resolve_ctx = None
        self._own_bus = bus is None
        self._frame_log: can.Listener | None = None
        #: frames to log, appended by the loop and written by the output thread
        self._frame_queue: collections.deque[can.Message] = collections.deque()
        self._writer: BackgroundLoop | None = None
        self._published = 0
        self._flushed = 0
        self.recorder = None
        self.streamer = None
        try:
            if bus is None:
                try:
                    if config.spawn_vps:
                        self._resolve_ctx = resolve_bus(config.bus)
                        self.bus_spec = str(self._resolve_ctx.__enter__())
                    else:
                        self.bus_spec = str(parse_bus_spec(config.bus))
                    # the bus client's reader threads inherit RT priority (hil.link.clock)
                    with realtime_io() if config.pacing == "realtime" else nullcontext():
                        bus = open_bus(self.bus_spec)
                except Exception as err:  # python-can's message names the cause; keep it
                    raise ConfigError(f"cannot open bus {config.bus!r}: {err}",
                                      field="--bus") from err
            else:
                self.bus_spec = "<given>"
            self.bus = bus
            if config.spawn_vps:
                self._spawn_emulator()
            self._open_outputs()
        except BaseException:
            self.close()
            raise

    # -- lifecycle --------------------------------------------------------------------------
    def _spawn_emulator(self) -> None:
        mode = "lockstep" if self.config.sync_mode == "lockstep" else "free"
        cmd = [sys.executable, "-m", "vps_emulator", "--bus", self.bus_spec, "--mode", mode,
               "--exit-on-stop", "--idle-timeout", "30",
               "--lockstep-timeout", str(self.config.lockstep_timeout)]
        if self.config.pacing == "fast":
            cmd += ["--pacing", "fast"]
        if self.config.inject_bench:
            cmd += ["--inject", self.config.inject_bench, "--seed", str(self.config.seed)]
        self._child = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
        logger.info("spawned vps-emulator pid %d on %s", self._child.pid, self.bus_spec)

    def _open_outputs(self) -> None:
        cfg = self.config
        if cfg.out is not None:
            from hil.host.recording.hdf5 import Hdf5Recorder

            self.recorder = Hdf5Recorder(cfg.out, {s: SIGNAL_UNITS[s] for s in self.signals}, {
                "brakes": cfg.brakes, "prototype": cfg.prototype.to_json(),
                "duration_s": cfg.duration, "exchange_period_s": cfg.period_s,
                "host_step_s": cfg.host_step, "sync": cfg.sync_mode, "pacing": cfg.pacing,
                "bus": self.bus_spec, "source": "hil-host"})
            self.recorder.add_group("delays", DELAY_UNITS)
        if cfg.rerun_file is not None or cfg.rerun_connect is not None:
            from hil.host.recording.rerun import RerunStreamer, Source

            t = np.arange(self.n + 1) * cfg.period_s
            self.streamer = RerunStreamer(
                t, [Source(self.record, self.signals), Source(self.delay_series,
                                                              list(DELAY_UNITS))],
                path=cfg.rerun_file, connect_url=cfg.rerun_connect,
                decimate=cfg.rerun_decimate)
        if cfg.log_frames is not None:
            self._frame_log = can.Logger(str(cfg.log_frames))
        if self.recorder is not None or self._frame_log is not None:
            self._writer = _output_writer(self)

    def close(self, *, complete: bool = False, reason: str = "") -> None:
        """Stop the bench, flush and mark every output, release bus, child and transport."""
        if self._closed:
            return
        self._closed = True
        bus = getattr(self, "bus", None)
        if bus is not None:
            try:
                self._send_control(Request.STOP)
            except Exception as err:  # the bus may be what failed
                logger.debug("STOP not sent: %s", err)
        rows = getattr(self, "_rows_done", 0)
        errors: list[BaseException] = []
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception as err:
                errors.append(err)
        if self.recorder is not None:
            try:
                self._flush_hdf5(rows)
                self.recorder.set_attrs(delays=self.stats.summary(), frames_sent=self.frames_sent,
                                        frames_received=self.frames_received)
            except Exception as err:
                errors.append(err)
            self.recorder.close(complete=complete, reason=reason)
        if self.streamer is not None:
            self.streamer.publish(rows)
            try:
                self.streamer.close(complete=complete, reason=reason)
            except Exception as err:
                errors.append(err)
        if self._frame_log is not None:
            try:
                self._drain_frames()
                self._frame_log.stop()
            except Exception as err:
                errors.append(err)
        if self._child is not None:
            try:
                self._child.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._child.terminate()
                try:
                    self._child.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    self._child.kill()
                    self._child.wait()
        if bus is not None and self._own_bus:
            bus.shutdown()
        if self._resolve_ctx is not None:
            self._resolve_ctx.__exit__(None, None, None)
        if errors:
            raise errors[0]

    def __enter__(self) -> Host:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(complete=False, reason=f"{type(exc).__name__}: {exc}" if exc else "")

    # -- frames -----------------------------------------------------------------------------
    def _send(self, frame_id: int, data: bytes, t_sim: float) -> None:
        msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False,
                          timestamp=time.time())
        try:
            if self.injector is not None:
                for m in self.injector.outgoing(msg, t_sim):
                    self.bus.send(m)
            else:
                self.bus.send(msg)
        except Exception as err:  # python-can, socket or websocket error: the bus is gone
            raise BusLostError(f"bus {self.bus_spec}: send failed: "
                               f"{type(err).__name__}: {err}") from err
        self.frames_sent += 1
        if self._frame_log is not None:
            self._frame_queue.append(msg)

    def _send_control(self, request: Request) -> None:
        cfg = self.config
        data = self._tx_ctl.pack(int(request), cfg.prototype.J, round(cfg.period_s * 1e6),
                                 cfg.watchdog_periods, self.contract.version)
        self._send(self.contract.control.frame_id, data, 0.0)

    def _receive(self, timeout: float, k_now: int):
        """Receive one frame within ``timeout``.

        Returns :data:`NO_FRAME` when nothing arrived, ``(j, w_en, tau_vd)`` for an accepted
        feedback answering command j, and None for any other frame (status, rejected).
        """
        try:
            msg = self.bus.recv(timeout)
        except Exception as err:  # python-can, socket or websocket error: the bus is gone
            raise BusLostError(f"bus {self.bus_spec}: receive failed: "
                               f"{type(err).__name__}: {err}") from err
        if msg is None:
            return NO_FRAME
        if self.injector is not None:
            orig = msg
            msg = self.injector.incoming(msg, k_now * self.config.period_s)
            if msg is not orig and orig.arbitration_id == self._fb_id and \
                    self.contract.feedback.decode(bytes(orig.data))[0] == Check.BAD_CRC:
                # dropped or corrupted again here after the bench's injector corrupted it:
                # keeps the soak's stream accounting exact (only decoded on a fault event)
                self.fb_refaulted += 1
            if msg is None:
                return None
        now = time.perf_counter_ns()
        self.frames_received += 1
        if self._frame_log is not None:
            self._frame_queue.append(msg)
        check, codec, values = self.rx.check(msg.arbitration_id, bytes(msg.data))
        self.stats.on_check(check)
        is_feedback = msg.arbitration_id == self._fb_id
        if is_feedback:
            self.fb_received += 1
        if check > Check.SKIPPED_COUNTER:
            if is_feedback:
                self.fb_rejected += 1
            return None
        if codec is self.contract.feedback:
            self.fb_accepted += 1
            seq, w_en, tau_vd = values
            j = self.stats.on_feedback(int(seq), now, k_now)
            if j == -1 and int(seq) == self._seq_mod - 1 and k_now == 0:
                return (-1, w_en, tau_vd)  # the bench's outputs at t_0
            if j < 0:
                return None
            return (j, w_en, tau_vd)
        if codec is self.contract.bench_status:
            self.bench_state = State(int(values[0]))
            self.bench_reason = Reason(int(values[1]))
        return None

    # -- handshake ----------------------------------------------------------------------------
    def _await_state(self, request: Request, wanted: State, timeout: float
                     ) -> tuple[int, float, float] | None:
        deadline = time.monotonic() + timeout
        next_send = 0.0
        initial = None
        while time.monotonic() < deadline:
            if time.monotonic() >= next_send:
                self._send_control(request)
                next_send = time.monotonic() + 0.2
            got = self._receive(0.05, 0)
            if got is not None and got is not NO_FRAME and got[0] == -1:
                initial = got
            if self.bench_state == State.FAULT:
                raise BenchLostError(f"bench reports fault ({self.bench_reason.name.lower()}) "
                                     f"during {request.name.lower()}", k=0)
            if self.bench_state == wanted and (wanted != State.RUNNING or initial is not None):
                return initial
            if self._child is not None and self._child.poll() is not None:
                raise BenchLostError(f"vps-emulator exited with code {self._child.returncode} "
                                     f"before {wanted.name.lower()}", k=0)
        raise HilTimeoutError(f"bench did not reach {wanted.name.lower()} within {timeout:g} s "
                              f"on {self.bus_spec} (is vps-emulator running on that bus?)")

    # -- the loop -----------------------------------------------------------------------------
    def run(self) -> HostResult:
        """Handshake, then the exchange loop; never leaves the bench running on return."""
        cfg = self.config
        sync = cfg.sync_mode
        self._rows_done = 0
        self._await_state(Request.CONFIGURE, State.READY, cfg.start_timeout)
        initial = self._await_state(Request.START, State.RUNNING, cfg.start_timeout)
        assert initial is not None
        _, w_en, tau_vd = initial
        fb_j = -1
        model = self.model
        rec = self.record
        dser = self.delay_series
        stats = self.stats
        cmd_id = self.contract.command.frame_id
        pack_cmd = self._tx_cmd.pack
        seq_mod = self._seq_mod
        reason = ""
        detection = 0
        clock = RealtimeClock(self.period_ns, pacing=cfg.pacing,
                              realtime=cfg.pacing == "realtime")
        bar = _progress(self.n, cfg.progress)
        # Other threads (Rerun logger, an in-process bench) may hold the GIL; the default 5 ms
        # switch interval would let them delay a tick by that much.
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        # Everything allocated so far (torch, numba, rerun, ...) moves out of the collector's
        # reach: a full collection over it would stall a tick by tens of milliseconds.
        gc.collect()
        gc.freeze()
        lockstep_timeout = max(cfg.lockstep_timeout, 3 * cfg.period_s)
        k = 0
        fb_seen = fb_j
        missing = 0
        catch_up_ns = self.period_ns // 2
        try:
            with clock:
                for k in range(self.n):
                    if sync == "free":
                        # Wait for the tick on the bus, not in sleep: feedback is read (and
                        # its arrival timed) the moment it lands; the clock spins the rest.
                        while True:
                            remaining = clock.due_ns - clock.spin_ns - time.perf_counter_ns()
                            if remaining <= 0:
                                break
                            got = self._receive(remaining * 1e-9, k)
                            if got is not None and got is not NO_FRAME and got[0] > fb_j:
                                fb_j, w_en, tau_vd = got
                    clock.wait()
                    t_start = time.perf_counter_ns()
                    # newest valid feedback wins; everything queued is checked and counted
                    while True:
                        got = self._receive(0.0, k)
                        if got is NO_FRAME:
                            break
                        if got is not None and got[0] > fb_j:
                            fb_j, w_en, tau_vd = got
                    if self.bench_state in (State.SAFE_STOP, State.FAULT):
                        reason = (f"bench entered {self.bench_state.name.lower()} "
                                  f"({self.bench_reason.name.lower()}) at exchange {k}")
                        detection = k - 1 - fb_j
                        break
                    # exchanges in a row in which no newer feedback arrived (this one
                    # included): a bench answering on time but out of phase (age 2) keeps 0,
                    # a silent one is caught after max_feedback_loss periods
                    if fb_j > fb_seen:
                        fb_seen = fb_j
                        missing = 0
                    elif clock.lateness_ns <= catch_up_ns:
                        # A late tick is the host catching up after its own stall: the bench
                        # cannot have answered commands not sent yet, so it does not count.
                        missing += 1
                    if missing >= cfg.max_feedback_loss:
                        reason = (f"no valid feedback for {missing} periods at exchange {k} "
                                  f"(t = {k * cfg.period_s:.3f} s): bench lost")
                        detection = missing
                        break
                    tau_en, w_vd, thr = model.host_command(w_en)
                    t_send = time.perf_counter_ns()
                    self._send(cmd_id, pack_cmd(k % seq_mod, tau_en, w_vd, thr),
                               k * cfg.period_s)
                    stats.on_send(k, t_send)
                    wait_ns = 0
                    if sync == "lockstep":
                        # Serialised on purpose: the reply's arrival is timed exactly; lockstep
                        # is for validation, where determinism matters more than overlap.
                        reply = self._await_reply(k, lockstep_timeout)
                        wait_ns = time.perf_counter_ns() - t_send
                        if reply is None:
                            reason = (f"bench did not answer command {k} within "
                                      f"{lockstep_timeout:g} s: bench lost")
                            detection = 1
                            break
                    age = k - fb_j
                    rec[k] = model.advance_host(w_en, tau_vd, k)
                    compute_ns = time.perf_counter_ns() - t_start - wait_ns
                    if sync == "lockstep":
                        fb_j, w_en, tau_vd = reply
                    stats.on_exchange(k, lateness_ns=clock.lateness_ns, compute_ns=compute_ns,
                                      age=age)
                    row = dser[k]
                    row[1] = age
                    row[2] = compute_ns / 1e3
                    row[3] = clock.lateness_ns / 1e3
                    if stats.rtt_ns[k] >= 0:
                        row[0] = stats.rtt_ns[k] / 1e3
                    if k > 0 and stats.rtt_ns[k - 1] >= 0:
                        dser[k - 1, 0] = stats.rtt_ns[k - 1] / 1e3
                    self._rows_done = k + 1
                    # rows < k are final (row k - 1's round trip is filled in at exchange k)
                    self._published = k
                    if self.streamer is not None:
                        self.streamer.publish(k)
                    if bar is not None and k % 500 == 0:
                        bar.update(k - bar.n)
                else:
                    k = self.n
        except NumericalFault as err:
            reason = f"NumericalFault: {err}"
        except BusLostError as err:
            reason = f"{err} at exchange {k}: bus lost"
            detection = k - 1 - fb_j
        finally:
            sys.setswitchinterval(switch_interval)
            gc.unfreeze()
            if bar is not None:
                bar.close()
        reason = " ".join(reason.split())  # one line
        complete = not reason and self._rows_done == self.n
        if complete:
            self._final_row()
        self.close(complete=complete, reason=reason)
        return HostResult(
            steps=self._rows_done, complete=complete, reason=reason,
            delays=stats.summary(), frames_sent=self.frames_sent,
            frames_received=self.frames_received,
            frames_rejected=int(stats.summary()["rejected"]),
            frames_lost=int(stats.summary()["lost"]), sched=clock.sched, sync=sync,
            pacing=cfg.pacing, brakes=cfg.brakes, counters=model.counter_dict(),
            signals={s: rec[:self._rows_done + (1 if complete else 0), j].copy()
                     for j, s in enumerate(self.signals)},
            detection_periods=int(detection), bench_state=self.bench_state.name.lower(),
            last_answered=int(fb_j), stop_exchange=int(k),
            feedback={"received": self.fb_received, "accepted": self.fb_accepted,
                      "rejected": self.fb_rejected, "refaulted": self.fb_refaulted},
            faults=_fault_summary(self.injector))

    def _await_reply(self, k: int, timeout: float) -> tuple[int, float, float] | None:
        deadline = time.perf_counter() + timeout
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                return None
            got = self._receive(remaining, k + 1)
            if got is not None and got is not NO_FRAME and got[0] == k:
                return got
            if self.bench_state in (State.SAFE_STOP, State.FAULT):
                return None

    def _final_row(self) -> None:
        """Row n: the state at the end, like the offline run's last row."""
        from models.hybrid import SIGNALS

        model = self.model
        last = self.record[self.n]
        prev = self.record[self.n - 1]
        last[:] = prev
        out = model.host_outputs()
        idx = {s: i for i, s in enumerate(SIGNALS)}
        last[idx["t"]] = model.time
        for name in ("v", "x", "w_vd", "w_rw", "w_fw"):
            last[idx[name]] = out[name]
        self._rows_done = self.n + 1

    def _drain_frames(self) -> None:
        queue = self._frame_queue
        log = self._frame_log
        while queue:
            msg = queue.popleft()
            if log is not None:
                log(msg)

    def _flush_hdf5(self, rows: int) -> None:
        if self.recorder is None or rows <= self._flushed:
            return
        self.recorder.append(self.record[self._flushed:rows])
        self.recorder.append_group("delays", {
            name: self.delay_series[self._flushed:min(rows, self.n), j]
            for j, name in enumerate(DELAY_UNITS)})
        self.recorder.flush()
        self._flushed = rows


def _output_writer(host: Host) -> BackgroundLoop:
    """HDF5 blocks and logged frames, written from a named thread, off the loop's ticks.

    One HDF5 append costs ~4 ms here (a resize and a write per dataset), four periods at 1 kHz:
    done in the tick it made the bench's watchdog fire. h5py holds the GIL inside each call
    (~0.2 ms), the loop gets it back between calls.
    """

    def step() -> None:
        host._drain_frames()
        if host.recorder is not None and host._published - host._flushed >= HDF5_BLOCK:
            host._flush_hdf5(host._published)

    return BackgroundLoop("host-outputs", step, OUTPUT_INTERVAL_S)


def _fault_summary(injector: Any) -> dict[str, Any]:
    """The injector's counts (any object with ``outgoing``/``incoming`` may be an injector)."""
    summary = getattr(injector, "summary", None)
    return summary() if callable(summary) else {}


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="hil-host", unit="exch", unit_scale=True, file=sys.stderr,
                leave=False)
