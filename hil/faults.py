"""Fault injection on a node's CAN traffic, seeded and reproducible (`--inject SPEC`).

SPEC is a comma-separated list of:

=================  ===========================================================================
``drop=P``         drop each frame with probability P (both directions of this node)
``corrupt=P``      flip one random payload bit with probability P (the CRC must catch it)
``duplicate=P``    send a frame twice with probability P (the alive counter must catch it)
``reorder=P``      hold a frame back and send it after the next one, with probability P
``delay_ms=D@Ts``  once, at simulated time T: delay the outgoing frame by D ms
``stall_ms=D@Ts``  once, at T: freeze the whole node for D ms (as a SIGSTOP would)
``crash@Ts``       at T: the process dies at once (SIGKILL to itself, nothing flushed)
=================  ===========================================================================

Probabilities in [0, 1]; times in seconds of simulated time (the node's own step counter).
The same SPEC and seed always inject the same faults into the same frames.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass, field

import can
import numpy as np

_PROBABILITIES = ("drop", "corrupt", "duplicate", "reorder")
_EVENTS = ("delay_ms", "stall_ms")
KEYS = (*_PROBABILITIES, *_EVENTS, "crash")


@dataclass
class FaultCounters:
    """How many of each fault were injected (reported in the JSON summaries)."""

    dropped: int = 0
    corrupted: int = 0
    duplicated: int = 0
    reordered: int = 0
    delayed: int = 0
    stalled: int = 0


@dataclass
class FaultInjector:
    """Applies the faults of a SPEC to outgoing and incoming frames of one node."""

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
        self._rng = np.random.default_rng(self.seed)
        self._held: can.Message | None = None
        self._delay_done = False
        self._stall_done = False

    @classmethod
    def from_spec(cls, spec: str, *, seed: int = 0) -> FaultInjector:
        """Parse SPEC (see the module docstring); every problem is listed in one ValueError."""
        kwargs: dict[str, object] = {}
        problems: list[str] = []
        for raw in filter(None, (part.strip() for part in spec.split(","))):
            if raw.startswith("crash@"):
                at = _seconds(raw[len("crash@"):], raw, problems)
                if at is not None:
                    kwargs["crash_at"] = at
                continue
            key, sep, value = raw.partition("=")
            if not sep or key not in KEYS:
                problems.append(f"{raw!r}: expected one of drop=P, corrupt=P, duplicate=P, "
                                f"reorder=P, delay_ms=D@Ts, stall_ms=D@Ts, crash@Ts")
                continue
            if key in _PROBABILITIES:
                try:
                    p = float(value)
                except ValueError:
                    p = -1.0
                if not 0.0 <= p <= 1.0:
                    problems.append(f"{key}: expected a probability in [0, 1], got {value!r}")
                    continue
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
                    continue
                at = _seconds(at_text, raw, problems)
                if at is not None:
                    kwargs[key] = (ms, at)
        if problems:
            raise ValueError("; ".join(problems))
        return cls(seed=seed, **kwargs)  # type: ignore[arg-type]

    @property
    def active(self) -> bool:
        """True if the SPEC injects anything."""
        return bool(self.drop or self.corrupt or self.duplicate or self.reorder
                    or self.delay_ms or self.stall_ms or self.crash_at is not None)

    def _events(self, t: float) -> None:
        if self.crash_at is not None and t >= self.crash_at:
            os.kill(os.getpid(), signal.SIGKILL)
        if self.stall_ms is not None and not self._stall_done and t >= self.stall_ms[1]:
            self._stall_done = True
            self.counters.stalled += 1
            time.sleep(self.stall_ms[0] * 1e-3)

    def _corrupted(self, msg: can.Message) -> can.Message:
        data = bytearray(msg.data)
        if data:
            bit = int(self._rng.integers(0, 8 * len(data)))
            data[bit // 8] ^= 1 << (bit % 8)
        self.counters.corrupted += 1
        return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data),
                           is_extended_id=msg.is_extended_id, timestamp=msg.timestamp)

    def outgoing(self, msg: can.Message, t: float) -> list[can.Message]:
        """Frames to put on the bus instead of ``msg`` at simulated time ``t`` [s]."""
        self._events(t)
        if self.delay_ms is not None and not self._delay_done and t >= self.delay_ms[1]:
            self._delay_done = True
            self.counters.delayed += 1
            time.sleep(self.delay_ms[0] * 1e-3)
        r = self._rng.random(4)
        if r[0] < self.drop:
            self.counters.dropped += 1
            return []
        if r[1] < self.corrupt:
            msg = self._corrupted(msg)
        out = [msg]
        if r[2] < self.duplicate:
            self.counters.duplicated += 1
            out.append(msg)
        if self._held is not None:
            out.append(self._held)
            self._held = None
        elif r[3] < self.reorder:
            self.counters.reordered += 1
            self._held = msg
            out.remove(msg)
        return out

    def incoming(self, msg: can.Message, t: float) -> can.Message | None:
        """The frame as this node sees it (None: dropped) at simulated time ``t`` [s]."""
        self._events(t)
        r = self._rng.random(2)
        if r[0] < self.drop:
            self.counters.dropped += 1
            return None
        if r[1] < self.corrupt:
            return self._corrupted(msg)
        return msg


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
