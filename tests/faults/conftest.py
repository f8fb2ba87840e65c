"""Fixtures for the fault tests: crafted frames, deterministic frame faults, bench subprocesses."""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np
import pytest

from hil.link.contract import FrameCodec, implied_crc_register, load_contract
from hil.link.transport import LoopbackTransport

PROJECT_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@dataclass
class Tamper:
    """A duck-typed injector (``outgoing``/``incoming``) that inserts crafted frames.

    Every frame of ``codec`` (the protected stream) is re-encoded with its own E2E sender, so the
    crafted frames can take their place in the alive-counter sequence. ``plan`` maps the index
    of a stream frame (0 = first one sent) to a list of ``(kind, values)``; the crafted frames
    go on the bus just *before* that genuine frame, so a receiver that accepted one would use it
    in its place. Kinds: ``unknown_id``, ``bad_length``, ``bad_crc``, ``stale`` (the previous
    frame's counter), ``old`` (counter 4 behind: out of sequence), ``out_of_range``, ``nan``
    (both with a fresh counter, so they pass E2E and fail the value check), ``skip`` (a fresh
    frame after a gap of ``gap`` counters: accepted by the contract's policy).
    """

    codec: FrameCodec
    plan: dict[int, list[tuple[str, tuple[Any, ...]]]]
    other_ids: dict[int, FrameCodec] = field(default_factory=dict)
    #: session of the other_ids frames (the genuine frames' session is read off them)
    session: int = 0
    index: int = 0
    inserted: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.tx = self.codec.sender_state()

    def _msg(self, data: bytes, frame_id: int | None = None) -> can.Message:
        return can.Message(arbitration_id=self.codec.frame_id if frame_id is None else frame_id,
                           data=data, is_extended_id=False)

    def outgoing(self, msg: can.Message, t: float) -> list[can.Message]:
        if msg.arbitration_id != self.codec.frame_id:
            return [msg]
        # the session's CRC start, read off the genuine frame: crafted frames are of this run
        crc = implied_crc_register(bytes(msg.data))
        self.tx._crc = crc
        _, _, values = self.codec.decode(bytes(msg.data), crc)
        out = []
        for kind, bad in self.plan.get(self.index, ()):
            self.inserted[kind] = self.inserted.get(kind, 0) + 1

            def enc(*values: Any, alive: int, _crc: int = crc) -> bytes:
                return self.codec.encode(*values, alive=alive, crc=_crc)

            if kind == "unknown_id":
                out.append(self._msg(enc(*bad, alive=self.tx.alive), frame_id=0x555))
            elif kind == "foreign_id":  # a valid frame of another node's ID this one rejects
                fid, codec = next(iter(self.other_ids.items()))
                out.append(self._msg(codec.encode(*bad, alive=0,
                                                  crc=codec.crc_start(self.session)),
                                     frame_id=fid))
            elif kind == "bad_length":
                out.append(self._msg(enc(*bad, alive=self.tx.alive)[:7]))
            elif kind == "bad_crc":
                data = bytearray(enc(*bad, alive=self.tx.alive))
                data[0] ^= 0x5A
                out.append(self._msg(bytes(data)))
            elif kind == "stale":
                out.append(self._msg(enc(*bad, alive=(self.tx.alive - 1) & 15)))
            elif kind == "old":
                out.append(self._msg(enc(*bad, alive=(self.tx.alive - 4) & 15)))
            elif kind in ("out_of_range", "nan"):
                out.append(self._msg(self.tx.pack(*bad)))
            elif kind == "skip":
                self.tx.alive = (self.tx.alive + bad[0]) & 15
            else:
                raise ValueError(f"unknown tamper kind {kind!r}")
        out.append(self._msg(self.tx.pack(*values)))
        self.index += 1
        return out

    def incoming(self, msg: can.Message, t: float) -> can.Message | None:
        return msg


@dataclass
class DropFrames:
    """Drops the frames of one ID whose stream index is in ``drop`` (or every one from
    ``drop_from`` on): deterministic losses for the hold-last-value tests."""

    frame_id: int
    drop: set[int] = field(default_factory=set)
    drop_from: int | None = None
    index: int = 0
    dropped: list[int] = field(default_factory=list)

    def outgoing(self, msg: can.Message, t: float) -> list[can.Message]:
        if msg.arbitration_id != self.frame_id:
            return [msg]
        i = self.index
        self.index += 1
        if i in self.drop or (self.drop_from is not None and i >= self.drop_from):
            self.dropped.append(i)
            return []
        return [msg]

    def incoming(self, msg: can.Message, t: float) -> can.Message | None:
        return msg


_channels = itertools.count()


@pytest.fixture
def virtual_channel() -> str:
    """A fresh virtual-bus channel name per test."""
    return f"faults-{next(_channels)}"


@pytest.fixture(scope="session")
def contract():
    return load_contract()


@pytest.fixture
def loopback() -> Iterator[LoopbackTransport]:
    """A loopback transport (python-can-remote server child on 127.0.0.1) for one test.

    The transport asks SCHED_FIFO for its relay threads itself
    (``hil.link.clock.request_realtime_io``):
    at SCHED_OTHER the relay is starved by the two SCHED_FIFO loops on 2 cores (measured here:
    spurious 3-period losses within seconds at 1 kHz; none in 3 x 3 s with the relay at FIFO).
    """
    with LoopbackTransport() as transport:
        yield transport


class Emulator:
    """A ``vps-emulator`` subprocess started by a test (ended by its PID only)."""

    def __init__(self, args: list[str]) -> None:
        self.cmd = [sys.executable, "-m", "vps_emulator", *args]
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     stdin=subprocess.DEVNULL, text=True, cwd=PROJECT_ROOT)
        self.stdout = ""
        self.stderr = ""

    @property
    def pid(self) -> int:
        return self.proc.pid

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, sig)

    def finish(self, timeout: float = 10.0, *, exit_within: float = 0.0) -> int:
        """Wait ``exit_within`` s for it to exit by itself, else SIGCONT + SIGTERM; collect the
        output; SIGKILL as the last resort."""
        if exit_within > 0:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=exit_within)
        if self.proc.poll() is None:
            self.signal(signal.SIGCONT)
            self.signal(signal.SIGTERM)
        try:
            self.stdout, self.stderr = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.stdout, self.stderr = self.proc.communicate()
        return self.proc.returncode

    def summary(self) -> dict[str, Any]:
        lines = [ln for ln in self.stdout.splitlines() if ln.startswith("{")]
        return json.loads(lines[-1]) if lines else {}


@pytest.fixture
def emulator() -> Iterator[Callable[..., Emulator]]:
    """Factory of emulator subprocesses; each is ended (by PID) at teardown."""
    started: list[Emulator] = []

    def start(*args: str) -> Emulator:
        emu = Emulator(list(args))
        started.append(emu)
        return emu

    yield start
    for emu in started:
        emu.finish()


def wait_for(predicate: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@contextlib.contextmanager
def after_exchange(host, k: int, action: Callable[[], None]) -> Iterator[threading.Thread]:
    """Run ``action`` from a named thread once ``host`` finished exchange ``k``."""
    done = threading.Event()

    def target() -> None:
        while not done.is_set():
            if host.rows_done >= k:
                action()
                return
            time.sleep(0.0005)

    thread = threading.Thread(target=target, name="fault-action", daemon=True)
    thread.start()
    try:
        yield thread
    finally:
        done.set()
        thread.join(timeout=5.0)


def rrd_texts(path) -> dict[str, list[str]]:
    """Text entities (``TextLog``) of a Rerun recording: ``{entity path: [texts]}``."""
    from rerun.chunk import RrdReader

    texts: dict[str, list[str]] = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.startswith("TextLog:text"):
                for row in batch.column(name).to_pylist():
                    texts.setdefault(str(chunk.entity_path), []).extend(row or [])
    return texts


def assert_outputs_incomplete(result, out, rrd, blf) -> None:
    """Every output of an early-ended run is flushed, readable and marked incomplete."""
    from hil.host.recording.hdf5 import read_recording

    data, attrs = read_recording(out)
    assert attrs["complete"] is False
    assert attrs["incomplete_reason"] == result.reason
    assert data["t"].shape == (result.steps,)  # every integrated exchange is on disk
    assert np.all(np.isfinite(data["v"]))
    texts = rrd_texts(rrd)
    assert texts["/run/status"] == ["incomplete: run ended early"]
    assert texts["/run/reason"] == [result.reason]
    frames = list(can.BLFReader(str(blf)))
    assert len(frames) >= result.frames_sent - 1  # sent (and received) frames, readable


class BusObserver:
    """Records every frame on a bus from a named thread: ``(perf_counter, id, check, values)``.

    Frames are decoded in the session the newest HostSession offer on the bus named (contract 2
    mixes it into every CRC), as a passive node that heard the offer would."""

    def __init__(self, spec: str) -> None:
        from hil.link.bus import open_bus

        self.contract = load_contract()
        self.bus = open_bus(spec)
        self.frames: list[tuple[float, int, int, tuple[Any, ...] | None]] = []
        self.session = 0
        self._stop = threading.Event()
        self.exception: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="bus-observer")
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                msg = self.bus.recv(0.05)
                if msg is None:
                    continue
                codec = self.contract.by_id.get(msg.arbitration_id)
                if codec is None:
                    self.frames.append((time.perf_counter(), msg.arbitration_id, -1, None))
                    continue
                offer = codec is self.contract.session_offer  # itself in no session
                check, _, values = codec.decode(
                    bytes(msg.data), crc=codec.crc_start(0 if offer else self.session))
                if offer and values is not None:
                    self.session = int(values[0])
                self.frames.append((time.perf_counter(), msg.arbitration_id, int(check), values))
        except BaseException as err:  # re-raised by close()
            self.exception = err

    def of(self, frame_id: int) -> list[tuple[float, int, int, tuple[Any, ...] | None]]:
        return [f for f in list(self.frames) if f[1] == frame_id]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.bus.shutdown()
        if self.exception is not None:
            raise self.exception

    def __enter__(self) -> BusObserver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
