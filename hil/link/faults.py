"""Fault injection on a node's CAN traffic, seeded and reproducible (`--inject SPEC`).

SPEC is a comma-separated list of:

=================  ===========================================================================
``drop=P``         drop each frame with probability P (both directions of this node)
``corrupt=P``      flip one random payload bit with probability P (both directions; the CRC
                   must catch it: CRC8 detects every single-bit error)
``duplicate=P``    send a frame twice with probability P (the alive counter must catch it)
``reorder=P``      hold a frame back and send it after the next one, with probability P
``delay_ms=D@Ts``  once, at simulated time T: hold the outgoing frame back D ms; it goes out
                   with the first frame sent after that (the node itself keeps running)
``stall_ms=D@Ts``  once, at T: freeze the whole node for D ms (as a SIGSTOP would)
``crash@Ts``       at T: the process dies at once (SIGKILL to itself, nothing flushed)
=================  ===========================================================================

Probabilities in [0, 1]; times in seconds of simulated time (the node's own step counter).

:class:`FaultInjectingBus` applies them to a node's bus as a wrapping bus (python-can's
``ThreadSafeBus`` pattern): the node sends and receives through it as through any bus, and the
faults happen on the way, in one place for host and bench.

Reproducibility: outgoing and incoming frames draw from two independent streams spawned from
``seed`` (:class:`numpy.random.SeedSequence`), one fixed number of draws per frame. The n-th
frame a node sends always gets the same fault for the same SPEC and seed, whatever it received
in between (and likewise for received frames), so a lockstep run is reproduced exactly and a
real-time run differs only where its frame sequence does.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

__all__ = ["KEYS", "FaultCounters", "FaultInjectingBus", "FaultInjector"]

_PROBABILITIES = ("drop", "corrupt", "duplicate", "reorder")
_EVENTS = ("delay_ms", "stall_ms")
KEYS = (*_PROBABILITIES, *_EVENTS, "crash")
_FORMS = ("drop=P, corrupt=P, duplicate=P, reorder=P, delay_ms=D@Ts, stall_ms=D@Ts, crash@Ts "
          "(comma-separated; P in [0, 1], D in (0, 60000] ms, T in [0, 3600] s)")


@dataclass
class FaultCounters:
    """How many of each fault were injected (reported in the JSON summaries)."""

    dropped: int = 0
    corrupted: int = 0
    duplicated: int = 0
    reordered: int = 0
    delayed: int = 0
    stalled: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict."""
        return dict(vars(self))


@dataclass
class FaultInjector:
    """Applies the faults of a SPEC to outgoing and incoming frames of one node.

    Attributes
    ----------
    counters : FaultCounters
        Totals over both directions.
    outgoing_counters, incoming_counters : FaultCounters
        The same per direction.
    by_id : dict of (str, str, int) to int
        ``(direction, fault, frame_id) -> count`` for per-stream accounting (soak checks).
    """

    drop: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_ms: tuple[float, float] | None = None  # (milliseconds, at simulated second)
    stall_ms: tuple[float, float] | None = None
    crash_at: float | None = None
    seed: int = 0
    counters: FaultCounters = field(default_factory=FaultCounters)

    def __post_init__(self) -> None:
        out_seq, in_seq = np.random.SeedSequence(self.seed).spawn(2)
        self._rng_out = np.random.default_rng(out_seq)
        self._rng_in = np.random.default_rng(in_seq)
        self.outgoing_counters = FaultCounters()
        self.incoming_counters = FaultCounters()
        self.by_id: dict[tuple[str, str, int], int] = {}
        self._held: can.Message | None = None
        self._delayed: tuple[int, can.Message] | None = None  # (release perf_counter_ns, frame)
        self._delay_done = False
        self._stall_done = False

    @classmethod
    def from_spec(cls, spec: str, *, seed: int = 0) -> FaultInjector:
        """Parse SPEC (see the module docstring); every problem is listed in one ValueError.

        Examples
        --------
        >>> FaultInjector.from_spec("drop=0.01,stall_ms=50@10s").stall_ms
        (50.0, 10.0)
        """
        kwargs: dict[str, Any] = {}
        problems: list[str] = []
        seen: set[str] = set()
        for raw in filter(None, (part.strip() for part in spec.split(","))):
            if raw.startswith("crash@"):
                key = "crash"
                at = _seconds(raw[len("crash@"):], raw, problems)
                if at is not None:
                    kwargs["crash_at"] = at
            else:
                key, sep, value = raw.partition("=")
                key = key.strip()
                if not sep or key not in KEYS or key == "crash":
                    problems.append(f"{raw!r}: expected one of {_FORMS}")
                    continue
                if key in _PROBABILITIES:
                    try:
                        p = float(value)
                    except ValueError:
                        p = -1.0
                    if not 0.0 <= p <= 1.0:
                        problems.append(f"{key}: expected a probability in [0, 1], got {value!r}")
                    else:
                        kwargs[key] = p
                else:
                    amount, sep, at_text = value.partition("@")
                    try:
                        ms = float(amount)
                    except ValueError:
                        ms = -1.0
                    if not sep or not 0.0 < ms <= 60000.0:
                        problems.append(f"{key}: expected D@Ts with D in (0, 60000] ms, got "
                                        f"{value!r}")
                    else:
                        at = _seconds(at_text, raw, problems)
                        if at is not None:
                            kwargs[key] = (ms, at)
            if key in seen:
                problems.append(f"{key}: given more than once")
            seen.add(key)
        if problems:
            raise ValueError("; ".join(problems))
        return cls(seed=seed, **kwargs)

    @property
    def active(self) -> bool:
        """True if the SPEC injects anything."""
        return bool(self.drop or self.corrupt or self.duplicate or self.reorder
                    or self.delay_ms or self.stall_ms or self.crash_at is not None)

    def summary(self) -> dict[str, Any]:
        """JSON-ready counts: ``total``, ``outgoing``, ``incoming`` and ``by_id``."""
        by_id: dict[str, dict[str, int]] = {}
        for (direction, fault, frame_id), count in sorted(self.by_id.items()):
            by_id.setdefault(f"{direction}:0x{frame_id:03X}", {})[fault] = count
        return {"total": self.counters.as_dict(), "outgoing": self.outgoing_counters.as_dict(),
                "incoming": self.incoming_counters.as_dict(), "by_id": by_id}

    def count(self, direction: str, fault: str, frame_id: int) -> int:
        """Faults of one kind injected into one frame ID in one direction (``out``/``in``)."""
        return self.by_id.get((direction, fault, frame_id), 0)

    # -- internals ------------------------------------------------------------------------------
    def _note(self, direction: str, fault: str, frame_id: int) -> None:
        side = self.outgoing_counters if direction == "out" else self.incoming_counters
        setattr(side, fault, getattr(side, fault) + 1)
        setattr(self.counters, fault, getattr(self.counters, fault) + 1)
        key = (direction, fault, frame_id)
        self.by_id[key] = self.by_id.get(key, 0) + 1

    def _events(self, t: float) -> None:
        if self.crash_at is not None and t >= self.crash_at:
            os.kill(os.getpid(), signal.SIGKILL)
        if self.stall_ms is not None and not self._stall_done and t >= self.stall_ms[1]:
            self._stall_done = True
            self.counters.stalled += 1
            self.outgoing_counters.stalled += 1
            time.sleep(self.stall_ms[0] * 1e-3)

    # -- the two hooks ----------------------------------------------------------------------------
    def outgoing(self, msg: can.Message, t: float) -> list[can.Message]:
        """Frames to put on the bus instead of ``msg`` at simulated time ``t`` [s]."""
        self._events(t)
        fid = msg.arbitration_id
        rng = self._rng_out
        r = rng.random(4)  # always four draws per frame: reproducible per frame index
        bit = rng.random()  # the corrupted bit, drawn whether used or not
        released: list[can.Message] = []
        if self._delayed is not None and time.perf_counter_ns() >= self._delayed[0]:
            released.append(self._delayed[1])
            self._delayed = None
        if self.delay_ms is not None and not self._delay_done and t >= self.delay_ms[1]:
            self._delay_done = True
            self._note("out", "delayed", fid)
            self._delayed = (time.perf_counter_ns() + round(self.delay_ms[0] * 1e6), msg)
            return released
        if r[0] < self.drop:
            self._note("out", "dropped", fid)
            return released
        if r[1] < self.corrupt:
            msg = self._corrupt_bit(msg, bit)
            self._note("out", "corrupted", fid)
        out = [msg]
        if r[2] < self.duplicate:
            self._note("out", "duplicated", fid)
            out.append(msg)
        if self._held is not None:
            out.append(self._held)
            self._held = None
        elif r[3] < self.reorder:
            self._note("out", "reordered", fid)
            self._held = msg
            out.remove(msg)
        return out + released

    def incoming(self, msg: can.Message, t: float) -> can.Message | None:
        """The frame as this node sees it (None: dropped) at simulated time ``t`` [s]."""
        self._events(t)
        rng = self._rng_in
        r = rng.random(2)
        bit = rng.random()
        fid = msg.arbitration_id
        if r[0] < self.drop:
            self._note("in", "dropped", fid)
            return None
        if r[1] < self.corrupt:
            self._note("in", "corrupted", fid)
            return self._corrupt_bit(msg, bit)
        return msg

    @staticmethod
    def _corrupt_bit(msg: can.Message, u: float) -> can.Message:
        data = bytearray(msg.data)
        if data:
            bit = min(int(u * 8 * len(data)), 8 * len(data) - 1)
            data[bit // 8] ^= 1 << (bit % 8)
        return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data),
                           is_extended_id=msg.is_extended_id, timestamp=msg.timestamp)


class FaultInjectingBus(can.BusABC):
    """A bus that puts a :class:`FaultInjector`'s faults on the frames of the bus it wraps.

    Parameters
    ----------
    bus : can.BusABC
        The bus the node would use; closed with this one.
    injector : FaultInjector
        The faults (seeded).
    sim_time : callable
        The node's simulated time [s] (the injector's events are timed by it).
    incoming : bool
        Also fault received frames (drop, corrupt); False: only what this node sends.
    on_incoming_fault : callable, optional
        ``(original, result)`` for every received frame the injector changed or dropped
        (``result`` None): accounting of the node's own.

    Attributes
    ----------
    bus : can.BusABC
        The wrapped bus (its own attributes are reachable through this one too).
    """

    def __init__(self, bus: can.BusABC, injector: FaultInjector, sim_time: Callable[[], float],
                 *, incoming: bool = True,
                 on_incoming_fault: Callable[[can.Message, can.Message | None], None]
                 | None = None) -> None:
        self.bus = bus
        self.injector = injector
        self._sim_time = sim_time
        self._incoming = incoming
        self._on_fault = on_incoming_fault
        super().__init__(channel=str(getattr(bus, "channel", "") or bus.channel_info))
        self.channel_info = f"faults on {bus.channel_info}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        for frame in self.injector.outgoing(msg, self._sim_time()):
            self.bus.send(frame, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        while True:
            msg = self.bus.recv(timeout)
            if msg is None or not self._incoming:
                return msg, True
            seen = self.injector.incoming(msg, self._sim_time())
            if seen is not msg and self._on_fault is not None:
                self._on_fault(msg, seen)
            if seen is not None:
                return seen, True
            timeout = 0.0  # dropped: look once more without waiting (BusABC waits the rest)

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        # filters belong to the wrapped bus (applied there, before unpacking where it can)
        if filters is not None:
            self.bus.set_filters(filters)

    def fileno(self) -> int:
        return self.bus.fileno()

    @property
    def state(self) -> can.BusState:
        return self.bus.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.bus.state = new_state

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        try:
            self.bus.shutdown()
        finally:
            super().shutdown()

    @property
    def _is_shutdown(self) -> bool:
        # closing the wrapped bus (its owner's ``with``) closes this one too
        return bool(self.__dict__.get("_closed", False) or
                    getattr(self.bus, "_is_shutdown", False))

    @_is_shutdown.setter
    def _is_shutdown(self, value: bool) -> None:
        self.__dict__["_closed"] = value

    def __getattr__(self, name: str) -> Any:
        # the wrapped bus's own attributes (counters of the project's interfaces, ...)
        if name == "bus":
            raise AttributeError(name)
        return getattr(self.bus, name)


def _seconds(text: str, raw: str, problems: list[str]) -> float | None:
    text = text.strip().removesuffix("s")
    try:
        value = float(text)
    except ValueError:
        problems.append(f"{raw!r}: expected a time like 12s, got {text!r}")
        return None
    if not 0.0 <= value <= 3600.0:
        problems.append(f"{raw!r}: expected a time in [0, 3600] s, got {value}")
        return None
    return value
