"""AUTOSAR-style E2E on the contract's frames: the sender's alive counter, the receiver's checks,
and the evidence state machine that tells noise from a second sender.

A receiver refuses a single bad frame (CRC, counter, length) and counts it; nothing is decided on
one frame. Who else sends on the bus is decided on evidence, as AUTOSAR's E2E state machine
decides a channel's state over a window of checks rather than on one: :class:`SenderEvidence`
keeps, per frame ID, the CRC start registers the last :attr:`EvidenceRule.window` foreign frames
imply (:func:`~hil.link.contract.crc.implied_crc_register`). Frames of one sender in one session
all imply one register; random payloads imply a uniformly random one. A second sender is
confirmed when :attr:`EvidenceRule.threshold` frames of the window imply the same register
(docs/can.md derives the false-alarm rate from the CRC width: :meth:`EvidenceRule.false_alarm`).
"""

from __future__ import annotations

import collections
import math
import secrets
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Protocol

from hil.link.contract.crc import NO_SESSION, SESSION_BITS, implied_crc_register

__all__ = [
    "Check",
    "E2EReceiver",
    "E2ESender",
    "EvidenceRule",
    "SenderEvidence",
    "SenderState",
    "new_session_id",
]

#: the alive counter is 4 bits wide
ALIVE_MODULUS = 16
#: every frame of the contract is exactly this long (classic CAN)
FRAME_LENGTH = 8


class Check(IntEnum):
    """Result of checking a received frame.

    ``check <= Check.SKIPPED_COUNTER`` means the frame is accepted: a skipped counter (frames lost
    in between, AUTOSAR E2E "OK, some lost") is reported but accepted by the default policy.
    Values 0..7 are ordered by severity; 8.. (contract 2) are verdicts about *who* sent the
    frame rather than how it arrived, each rejected:

    * ``SECOND_SENDER``: another node sends this frame ID in this session, on evidence (one of
      this node's own IDs, :class:`SenderEvidence`; or two alive-counter streams interleave);
    * ``WRONG_SESSION``: the CRC fails the same way repeatedly: consistent frames of another
      session (an old log replayed, a second host), not bit errors;
    * ``BAD_FRESHNESS`` / ``BAD_MAC``: authenticated mode only (:mod:`hil.link.auth`);
    * ``IMPLAUSIBLE``: valid frame, values fail a plausibility check
      (:mod:`hil.link.contract.plausibility`; set by the application, never by the receiver);
    * ``FOREIGN_FRAME``: one of this node's own IDs from another node, valid in this session,
      without the evidence of a second sender (random bytes pass an 8-bit CRC once in 256):
      counted and refused, nothing more.
    """

    OK = 0
    SKIPPED_COUNTER = 1
    OUT_OF_RANGE = 2
    NAN_CODED = 3
    STALE_COUNTER = 4
    BAD_CRC = 5
    BAD_LENGTH = 6
    UNKNOWN_ID = 7
    SECOND_SENDER = 8
    WRONG_SESSION = 9
    BAD_FRESHNESS = 10
    BAD_MAC = 11
    IMPLAUSIBLE = 12

    FOREIGN_FRAME = 13


# plain module constants: enum attribute access is slow in the hot path
_OK = Check.OK
_SKIPPED = Check.SKIPPED_COUNTER
_STALE = Check.STALE_COUNTER
_BAD_CRC = Check.BAD_CRC
_BAD_LENGTH = Check.BAD_LENGTH
_UNKNOWN_ID = Check.UNKNOWN_ID
_SECOND = Check.SECOND_SENDER
_WRONG_SESSION = Check.WRONG_SESSION
_FOREIGN = Check.FOREIGN_FRAME
_OOR = Check.OUT_OF_RANGE
_NANC = Check.NAN_CODED


class FrameCodec(Protocol):
    """What E2E needs of a frame's codec (:class:`hil.link.contract.codec.FrameCodec` is one):
    this module depends on no other of the contract's."""

    name: str
    frame_id: int
    encode: Callable[..., bytes]
    decode: Callable[..., tuple[Check, int, tuple[Any, ...] | None]]

    def crc_start(self, session: int = NO_SESSION) -> int:
        """CRC register start of this frame in ``session``."""
        ...


class Contract(Protocol):
    """What E2E needs of the contract (:class:`hil.link.contract.dbc.Contract` is one)."""

    def __getitem__(self, name: str) -> FrameCodec:
        """The codec of a frame by name."""
        ...


def new_session_id(frames: Iterable[FrameCodec] = ()) -> int:
    """A fresh random session identifier, 1..2**32-1 (0 is :data:`NO_SESSION`).

    Redrawn while any of ``frames`` would get the CRC start register it has outside a session
    (1 draw in ~256 per frame): a frame of the session then never passes as one of no session
    (a bench's power-on status, a node that has not adopted the session) nor the other way round.
    """
    while True:
        session = secrets.randbelow((1 << SESSION_BITS) - 1) + 1
        if all(f.crc_start(session) != f.crc_start(NO_SESSION) for f in frames):
            return session


@dataclass(frozen=True)
class EvidenceRule:
    """When foreign frames of one frame ID are a second sender: ``threshold`` of the last
    ``window`` imply one CRC start register.

    Attributes
    ----------
    window : int
        Foreign frames of one ID remembered [frames].
    threshold : int
        Frames of the window implying the same register that confirm a sender [frames].
    crc_bits : int
        Width of the CRC (8: each random frame implies a given register with p = 2**-8).

    Examples
    --------
    >>> rule = EvidenceRule()
    >>> f"{rule.false_alarm(known_register=True):.1e}", f"{rule.false_alarm():.1e}"
    ('1.3e-13', '3.4e-11')
    """

    window: int = 32
    threshold: int = 8
    crc_bits: int = 8

    def __post_init__(self) -> None:
        if not 2 <= self.threshold <= self.window:
            raise ValueError(f"threshold: expected 2..window ({self.window}), "
                             f"got {self.threshold}")

    def false_alarm(self, *, known_register: bool = False) -> float:
        """Probability that one frame of random bytes confirms a sender [per frame].

        The frame's own register matches the one looked for with ``p = 2**-crc_bits`` when that
        register is known (this run's session), with 1 otherwise (any session: the busy-bus
        check); at least ``threshold - 1`` of the ``window - 1`` frames before it must match it
        too (binomial tail).
        """
        p = 2.0 ** -self.crc_bits
        n, k = self.window - 1, self.threshold - 1
        tail = sum(math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in range(k, n + 1))
        return tail * (p if known_register else 1.0)


class SenderState(IntEnum):
    """What one frame ID's foreign frames show (AUTOSAR E2E state machine: NODATA, then a state
    changed only on the evidence of a window)."""

    #: no foreign frame of this ID seen
    NODATA = 0
    #: foreign frames seen, below the evidence: noise (counted, refused)
    NOISE = 1
    #: a second sender: ``threshold`` frames of the window imply one register
    CONFIRMED = 2


class SenderEvidence:
    """Foreign frames of some frame IDs weighed as evidence of a second sender.

    Parameters
    ----------
    rule : EvidenceRule
        Window and threshold.

    Attributes
    ----------
    seen : dict of int to int
        Foreign frames per frame ID.
    confirmed : dict of int to int
        Frame ID -> the CRC start register its second sender's frames imply.
    """

    def __init__(self, rule: EvidenceRule | None = None) -> None:
        self.rule = rule or EvidenceRule()
        self._windows: dict[int, collections.deque[int]] = {}
        self.seen: dict[int, int] = {}
        self.confirmed: dict[int, int] = {}

    def observe(self, frame_id: int, register: int) -> int:
        """Note one foreign frame implying ``register``; returns how many frames of the window
        (this one included) imply it. Confirms a sender at :attr:`EvidenceRule.threshold`."""
        window = self._windows.get(frame_id)
        if window is None:
            window = self._windows[frame_id] = collections.deque(maxlen=self.rule.window)
        window.append(register)
        self.seen[frame_id] = self.seen.get(frame_id, 0) + 1
        matches = window.count(register)
        if matches >= self.rule.threshold and frame_id not in self.confirmed:
            self.confirmed[frame_id] = register
        return matches

    def state(self, frame_id: int) -> SenderState:
        """The state of one frame ID."""
        if frame_id in self.confirmed:
            return SenderState.CONFIRMED
        return SenderState.NOISE if frame_id in self.seen else SenderState.NODATA

    def reset(self) -> None:
        """Forget every window (a new session)."""
        self._windows.clear()
        self.seen.clear()
        self.confirmed.clear()


class E2ESender:
    """E2E protect side of one frame: owns the 4-bit alive counter (+1 per frame, mod 16).

    Parameters
    ----------
    frame : FrameCodec
        The frame to protect.
    session : int
        Session identifier mixed into the CRC (:data:`NO_SESSION`: data ID only).

    Examples
    --------
    >>> from hil.link.contract import load_contract
    >>> tx = load_contract().feedback.sender_state()
    >>> data = tx.pack(0, 100.0, 12.5)
    >>> tx.alive
    1
    """

    def __init__(self, frame: FrameCodec, session: int = NO_SESSION) -> None:
        #: the frame codec this sender protects
        self.frame = frame
        #: alive counter of the next frame
        self.alive = 0
        self._encode = frame.encode
        self.session = session
        self._crc = frame.crc_start(session)

    def set_session(self, session: int) -> None:
        """Protect the following frames for ``session`` and restart the alive counter."""
        self.session = session
        self._crc = self.frame.crc_start(session)
        self.alive = 0

    def pack(self, *values: Any) -> bytes:
        """Encode one frame with the current alive counter and advance the counter."""
        data = self._encode(*values, alive=self.alive, crc=self._crc)
        self.alive = (self.alive + 1) & 15
        return data

    def reset(self) -> None:
        """Restart the alive counter at 0."""
        self.alive = 0


#: second-sender detector: stream heads tracked per frame ID, and the evidence window [frames]
_HEADS = 3
#: frames after which a head that nobody continued is forgotten (< 15: no counter aliasing)
_HEAD_TTL = 8
_EVIDENCE_WINDOW = 32
#: continuations of a second counter stream (or same-counter, other-content frames) within the
#: window that mean two senders
SECOND_SENDER_EVIDENCE = 8
#: CRC failures in a row with one implied start register that mean another session's frames
WRONG_SESSION_RUN = 4
_NO_HEAD, _TWIN, _REPEAT = -1, -2, -3


class _Stream:
    """What one receiver remembers of one frame ID: counter history and second-sender evidence."""

    __slots__ = ("counts", "fallback", "flagged", "frames", "heads", "hits", "implied_run",
                 "last", "last_failed", "last_implied", "next_id", "pending", "previous",
                 "previous_fallback")

    def __init__(self) -> None:
        self.last: int | None = None
        #: the counter reference before the last frame (restored by E2EReceiver.revert)
        self.previous: int | None = None
        #: the counter of the last frame out of sequence: the reference moves there only when
        #: the next frame continues it (a sender that restarted), not on one stray frame
        self.pending: int | None = None
        #: the counter of the last frame whose values were used, while the reference stands on
        #: a frame whose values were refused (see E2EReceiver._sequence); None otherwise
        self.fallback: int | None = None
        #: the fallback before the last frame (restored by E2EReceiver.revert with ``previous``)
        self.previous_fallback: int | None = None
        #: CRC failures: implied start register of the last, its bytes, and the run of equal ones
        self.last_implied = -1
        self.last_failed = b""
        self.implied_run = 0
        #: stream heads, most recently continued first: [counter, head id, last data, frame no]
        self.heads: list[list[Any]] = []
        self.frames = 0
        self.hits: collections.deque[int] = collections.deque(maxlen=_EVIDENCE_WINDOW)
        #: hits per head id (or _TWIN / _NO_HEAD) within the window
        self.counts: dict[int, int] = {}
        self.next_id = 0
        self.flagged = False

    def _continued_head(self, alive: int, data: bytes, max_delta: int) -> int:
        """Index of the head this frame continues, or _TWIN / _REPEAT / _NO_HEAD."""
        self.frames += 1
        heads = self.heads
        if heads and (alive - heads[0][0]) & 15 == 1:  # the common case, first
            if len(heads) > 1:
                self._expire()
            return 0
        self._expire()
        heads = self.heads
        for index, head in enumerate(heads):
            if (alive - head[0]) & 15 == 1:
                return index
        for head in heads:
            if head[0] == alive:
                return _TWIN if head[2] != data else _REPEAT
        if heads and 2 <= (alive - heads[0][0]) & 15 <= max_delta:
            return 0  # frames lost: only the current stream may skip ahead
        return _NO_HEAD

    def _expire(self) -> None:
        """Forget heads not continued for _HEAD_TTL frames (before a 4-bit counter aliases)."""
        frames = self.frames
        self.heads = [h for h in self.heads if frames - h[3] <= _HEAD_TTL or h is self.heads[0]]

    def conflicts(self, alive: int, data: bytes, max_delta: int) -> bool:
        """Note one CRC-valid frame; True once its counters show two senders.

        Frames are followed as *stream heads*: a frame continues a head whose counter is one
        below its own (or, after losses, the current head within ``max_delta``); a repeat of a
        head's last frame changes nothing; any other frame starts a new head, placed last (at
        most :data:`_HEADS`, least recently continued dropped). One sender
        continues one head; a reordered frame starts a head that dies at once; a restart moves
        to a new head. Two senders each continue their own head all the time. Declared when
        the second most continued head (or the same-counter, other-content "twin" frames) has
        :data:`SECOND_SENDER_EVIDENCE` hits in the last :data:`_EVIDENCE_WINDOW` frames; sticky
        until :meth:`E2EReceiver.reset`.
        """
        if self.flagged:
            return True
        index = self._continued_head(alive, data, max_delta)
        if index == _REPEAT:  # a duplicate: the same frame again, no news
            return False
        heads = self.heads
        if index == 0:  # the common case: the current stream goes on
            head = heads[0]
            head[0], head[2], head[3] = alive, data, self.frames
            hit = head[1]
        elif index >= 0:
            head = heads.pop(index)
            head[0], head[2], head[3] = alive, data, self.frames
            heads.insert(0, head)
            hit = head[1]
        elif index == _NO_HEAD:
            # a new head goes last: it becomes current only once something continues it
            if len(heads) == _HEADS:
                heads.pop()
            heads.append([alive, self.next_id, data, self.frames])
            self.next_id += 1
            hit = _NO_HEAD
        else:
            hit = _TWIN
        return self._count_hit(hit)

    def _count_hit(self, hit: int) -> bool:
        """Slide the evidence window by one frame; True once two senders are evident."""
        counts = self.counts
        if len(self.hits) == _EVIDENCE_WINDOW:
            old = self.hits[0]
            counts[old] -= 1
            if not counts[old]:
                del counts[old]
        self.hits.append(hit)
        counts[hit] = counts.get(hit, 0) + 1
        if len(counts) < 2:
            return False
        # only heads still followed: one sender that moved to a new head (a restart, or a stray
        # frame that took the old one's counter) leaves a dead head, not a second sender
        following = {head[1] for head in self.heads}
        ranked = sorted(n for h, n in counts.items() if h in following)
        second = ranked[-2] if len(ranked) > 1 else 0
        self.flagged = max(second, counts.get(_TWIN, 0)) >= SECOND_SENDER_EVIDENCE
        return self.flagged


class E2EReceiver:
    """E2E check side for the frames one node receives: CRC, counter history, values, senders.

    Counter policy (per frame ID; ``delta = (alive - last) mod 16``):

    * first frame, or ``delta == 1``: ``OK``;
    * ``2 <= delta <= max_delta``: ``SKIPPED_COUNTER`` (``delta - 1`` frames lost in between);
      accepted when ``accept_skipped`` (default), otherwise rejected; the reference advances;
    * ``delta == 0``: ``STALE_COUNTER`` (repeated frame), rejected, the reference stays;
    * ``delta > max_delta``: ``STALE_COUNTER`` (old / out of sequence), rejected; the reference
      moves to it only when the next frame continues it (a sender that restarted: one frame
      lost, as before), so a stray frame (one of random bytes that passed the CRC) costs no
      genuine frame.

    A frame rejected for length or CRC does not touch the counter history. Value checks
    (``NAN_CODED``, ``OUT_OF_RANGE``) come after the counter check: the E2E layer accepted it,
    the application must not use it.

    Who sent it (contract 2):

    * one of ``own`` IDs (this node sends them; no bus hands a node its own frames back,
      :class:`hil.link.multicast.OwnFrameFilterBus` sees to that on ``udp_multicast``) is weighed by
      :class:`SenderEvidence` (``evidence``): ``SECOND_SENDER`` once confirmed in this session,
      ``WRONG_SESSION`` once confirmed in another (a replay, a node of another run); below the
      evidence ``FOREIGN_FRAME`` when its CRC is right for this session (noise that passed by
      chance, or the first frames of a second node), else ``BAD_CRC``;
    * ``SECOND_SENDER`` also for an accepted frame ID whose counters show two counter streams
      going on (see :meth:`_Stream.conflicts`); from then on every frame of that ID is
      ``SECOND_SENDER`` until :meth:`reset`;
    * ``WRONG_SESSION``: the :data:`WRONG_SESSION_RUN`-th CRC failure in a row of one ID with
      the same implied start register (:func:`implied_crc_register`): frames built for another
      session (an old log replayed, a second host), not bit errors (see :meth:`_crc_failure`).
    * a CRC failure whose frame is right for no session (``outside_session``) is a node that has
      not joined any session: a bench that started after the offer (its power-on status).

    Every check is counted (``counts``); none of them stops anything: what to do about a
    confirmed second sender is the application's decision.

    Parameters
    ----------
    contract : Contract
        The loaded contract.
    frames : iterable of str
        Names of the frames this node accepts (others give ``UNKNOWN_ID``).
    own : iterable of str
        Names of the frames this node sends (received from another node: weighed as evidence).
    session : int
        Session whose CRC the frames must carry (:meth:`set_session` changes it).
    max_delta : int
        AUTOSAR ``MaxDeltaCounter``: largest counter jump still accepted (1..14).
    accept_skipped : bool
        Accept frames after a gap (reported as ``SKIPPED_COUNTER``).
    plain : iterable of str
        Frames always checked without a session (the session offer).

    Attributes
    ----------
    counts : list of int
        Number of frames per :class:`Check` value (index = check).
    lost : int
        Frames inferred lost from counter gaps.
    second_sender : set of int
        Frame IDs found sent by a second node.
    evidence : SenderEvidence
        Foreign frames of ``own`` IDs, weighed (see :class:`EvidenceRule`).
    outside_session : dict of int to bytes
        Frame ID -> the last frame right for no session while this receiver is in one.
    """

    def __init__(
        self,
        contract: Contract,
        frames: Iterable[str],
        *,
        own: Iterable[str] = (),
        session: int = NO_SESSION,
        max_delta: int = 7,
        accept_skipped: bool = True,
        plain: Iterable[str] = (),
        evidence: EvidenceRule | None = None,
    ) -> None:
        if not 1 <= max_delta <= ALIVE_MODULUS - 2:
            raise ValueError(f"max_delta: expected 1..{ALIVE_MODULUS - 2}, got {max_delta}")
        self._decoders: dict[int, FrameCodec] = {}
        for name in frames:
            codec = contract[name]
            self._decoders[codec.frame_id] = codec
        self._own = {contract[name].frame_id: contract[name] for name in own}
        self._plain = frozenset(contract[name].frame_id for name in plain)
        self.max_delta = max_delta
        self.accept_skipped = accept_skipped
        self._streams: dict[int, _Stream] = {}
        self.counts = [0] * len(Check)
        self.lost = 0
        self.second_sender: set[int] = set()
        self.evidence = SenderEvidence(evidence)
        self.outside_session: dict[int, bytes] = {}
        self.session = NO_SESSION
        self._crc: dict[int, int] = {}
        self._own_crc: dict[int, int] = {}
        self._plain_crc = {fid: codec.crc_start(NO_SESSION) for fid, codec in
                           (*self._decoders.items(), *self._own.items())}
        self.set_session(session)

    def set_session(self, session: int) -> None:
        """Accept frames of ``session`` from now on (counter history and counts restart)."""
        self.session = session
        self._crc = {
            fid: codec.crc_start(NO_SESSION if fid in self._plain else session)
            for fid, codec in self._decoders.items()
        }
        self._own_crc = {fid: codec.crc_start(session) for fid, codec in self._own.items()}
        self.reset()

    def reset(self) -> None:
        """Forget counter history, counts and second senders (e.g. after a peer reset)."""
        self._streams.clear()
        self.counts = [0] * len(Check)
        self.lost = 0
        self.second_sender.clear()
        self.evidence.reset()
        self.outside_session.clear()

    def _foreign_own(self, frame_id: int, data: bytes | bytearray) -> Check:
        """One of this node's own IDs from another node, weighed by :attr:`evidence`."""
        if len(data) != FRAME_LENGTH:
            return _BAD_LENGTH
        register = implied_crc_register(data)
        return self.weigh_foreign(frame_id, register, register == self._own_crc[frame_id])

    def weigh_foreign(self, frame_id: int, register: int, ours: bool) -> Check:
        """The verdict on a frame of an own ID from another node that implies ``register``;
        ``ours``: it passes this session's checks (CRC, and MAC in authenticated mode).

        ``SECOND_SENDER`` once the evidence confirms a sender in this session (sticky until
        :meth:`reset`), ``WRONG_SESSION`` once it confirms one of another session,
        ``FOREIGN_FRAME`` for a frame of ours below the evidence, else ``BAD_CRC``.
        """
        if frame_id in self.second_sender:
            return _SECOND
        if self.evidence.observe(frame_id, register) >= self.evidence.rule.threshold:
            if ours:
                self.second_sender.add(frame_id)
                return _SECOND
            return _WRONG_SESSION
        return _FOREIGN if ours else _BAD_CRC

    def codec(self, frame_id: int) -> FrameCodec | None:
        """The codec of a frame ID this receiver knows (accepted or own), else None."""
        return self._decoders.get(frame_id) or self._own.get(frame_id)

    def revert(self, frame_id: int) -> None:
        """Undo the counter step of the last frame of ``frame_id``: the application refused it.

        A frame that passes E2E but fails a plausibility check (a forgery, most likely) must not
        take the genuine frame's counter slot, or the genuine frame would be refused as stale.
        """
        stream = self._streams.get(frame_id)
        if stream is not None:
            stream.last, stream.fallback = stream.previous, stream.previous_fallback

    def _stream(self, frame_id: int) -> _Stream:
        stream = self._streams.get(frame_id)
        if stream is None:
            stream = self._streams[frame_id] = _Stream()
        return stream

    def _crc_failure(self, frame_id: int, data: bytes | bytearray) -> Check:
        """``WRONG_SESSION`` once CRC failures look like another session's frames, else BAD_CRC.

        Another session's frames of one ID all imply the same CRC start register; bit errors
        imply one of 64 (one per bit position, by linearity). :data:`WRONG_SESSION_RUN`
        failures in a row with one implied register (and different contents: a duplicated
        corrupted frame is one failure) are another session's; by chance (single-bit errors)
        that happens with probability 64**-(WRONG_SESSION_RUN - 1) per failure.
        """
        if len(data) != FRAME_LENGTH:
            return _BAD_CRC
        implied = implied_crc_register(data)
        if implied == self._plain_crc[frame_id] and self.session != NO_SESSION:
            self.outside_session[frame_id] = bytes(data)
        stream = self._stream(frame_id)
        if bytes(data) != stream.last_failed:
            stream.implied_run = stream.implied_run + 1 if implied == stream.last_implied else 1
        stream.last_implied, stream.last_failed = implied, bytes(data)
        return _WRONG_SESSION if stream.implied_run >= WRONG_SESSION_RUN else _BAD_CRC

    def _sequence(self, stream: _Stream, alive: int, status: Check) -> Check | None:
        """The counter policy: ``status`` as decoded, ``SKIPPED_COUNTER`` after a gap,
        ``STALE_COUNTER`` for a repeat, None out of sequence (the reference stays).

        A frame whose values were refused (``OUT_OF_RANGE``, ``NAN_CODED``) moves the reference
        but keeps the counter of the last frame whose values were used as a fallback: the next
        frame may continue either, so a stray frame that passed the CRC (random bytes: its values
        are refused, its counter is random) costs no genuine frame. The fallback is the last
        *used* frame's, not a refused one's, and only a frame the reference moves to replaces
        it: a second stray (refused, repeated or out of sequence) must not take the genuine
        stream's place, or the genuine frame after it is refused and a lockstep run stalls
        until a watchdog fires. A frame whose values are used ends it."""
        last = stream.previous = stream.last
        fallback = stream.previous_fallback = stream.fallback
        if last is None:
            stream.last = alive
            return status
        delta = (alive - last) & 15
        if (delta == 0 or delta > self.max_delta) and fallback is not None and \
                1 <= (alive - fallback) & 15 <= self.max_delta:
            last, delta = fallback, (alive - fallback) & 15
        if delta == 0:
            return _STALE
        if delta > self.max_delta:
            return None
        stream.last, stream.pending = alive, None
        if status in (_OOR, _NANC):
            stream.fallback = last if fallback is None else fallback
        else:
            stream.fallback = None
        if delta == 1:
            return status
        self.lost += delta - 1
        if status == _OK:
            return _SKIPPED if self.accept_skipped else _STALE
        return status

    def _out_of_sequence(self, stream: _Stream, alive: int, status: Check, codec: FrameCodec,
                         values: tuple[Any, ...] | None
                         ) -> tuple[Check, FrameCodec | None, tuple[Any, ...] | None]:
        """A counter jump beyond ``max_delta``: ``STALE_COUNTER``, unless it continues the
        previous out-of-sequence frame (the sender restarted: the reference moves there)."""
        pending, stream.pending = stream.pending, alive
        if pending is None or (alive - pending) & 15 != 1:
            self.counts[_STALE] += 1
            return _STALE, codec, values
        stream.last, stream.pending = alive, None
        self.counts[status] += 1
        return status, codec, values

    def check(
        self, frame_id: int, data: bytes | bytearray
    ) -> tuple[Check, FrameCodec | None, tuple[Any, ...] | None]:
        """Check one received frame.

        Returns
        -------
        check : Check
            Verdict; accepted iff ``check <= Check.SKIPPED_COUNTER``.
        frame : FrameCodec or None
            The frame's codec (None for ``UNKNOWN_ID`` and own frames).
        values : tuple or None
            Decoded values in ``frame.signals`` order (None for unknown id, length, CRC,
            second sender).
        """
        codec = self._decoders.get(frame_id)
        counts = self.counts
        if codec is None:
            verdict = self._foreign_own(frame_id, data) if frame_id in self._own else _UNKNOWN_ID
            counts[verdict] += 1
            return verdict, None, None
        status, alive, values = codec.decode(data, self._crc[frame_id])
        if status >= _BAD_CRC:
            if status == _BAD_CRC:
                status = self._crc_failure(frame_id, data)
            counts[status] += 1
            return status, codec, None
        stream = self._streams.get(frame_id) or self._stream(frame_id)
        if stream.conflicts(alive, bytes(data), self.max_delta):
            self.second_sender.add(frame_id)
            counts[_SECOND] += 1
            return _SECOND, codec, None
        sequenced = self._sequence(stream, alive, status)
        if sequenced is None:
            return self._out_of_sequence(stream, alive, status, codec, values)
        counts[sequenced] += 1
        return sequenced, codec, values
