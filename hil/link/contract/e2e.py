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

    * ``SECOND_SENDER``: another node sends this frame ID in the current session, on evidence
      (one of this node's own IDs, :class:`SenderEvidence`; or two alive-counter streams
      interleave);
    * ``WRONG_SESSION``: the CRC fails the same way repeatedly: consistent frames of another
      session (an old log replayed, a second host), not bit errors;
    * ``BAD_FRESHNESS`` / ``BAD_MAC``: authenticated mode only (:mod:`hil.link.auth`);
    * ``IMPLAUSIBLE``: valid frame, values fail a plausibility check
      (:mod:`hil.link.contract.plausibility`; set by the application, never by the receiver);
    * ``FOREIGN_FRAME``: one of this node's own IDs from another node, valid in the current session,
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
#: hits of each of two heads within the other's span (_Stream._interleaved) before their
#: counts are evidence of two senders at all
_INTERLEAVED = 2
#: CRC failures in a row with one implied start register that mean another session's frames
WRONG_SESSION_RUN = 4
_NO_HEAD, _TWIN, _REPEAT, _BACK = -1, -2, -3, -4
#: frames whose values were used that a receiver still takes as where the genuine stream may
#: stand (E2EReceiver._sequence): ANCHORS - 1 strays with used values in a row cost nothing
ANCHORS = 3


class _Stream:
    """What one receiver remembers of one frame ID: counter history and second-sender evidence."""

    __slots__ = ("anchors", "counts", "flagged", "frames", "heads", "hits", "implied_run",
                 "last", "last_data", "last_failed", "last_implied", "next_id", "pending",
                 "previous", "previous_anchors", "previous_data")

    def __init__(self) -> None:
        self.last: int | None = None
        #: the counter reference before the last frame (restored by E2EReceiver.revert)
        self.previous: int | None = None
        #: the counter of the last frame out of sequence: the reference moves there only when
        #: the next frame continues it (a sender that restarted), not on one stray frame
        self.pending: int | None = None
        #: counters and bytes of the last ANCHORS frames whose values were used, oldest first:
        #: where the genuine stream may stand when the reference frame was a stray (see
        #: E2EReceiver._sequence)
        self.anchors: tuple[tuple[int, bytes], ...] = ()
        #: the reference frame's bytes (a repeat of it is stale, not another frame)
        self.last_data = b""
        #: anchors and bytes before the last frame (restored by E2EReceiver.revert)
        self.previous_anchors: tuple[tuple[int, bytes], ...] = ()
        self.previous_data = b""
        #: CRC failures: implied start register of the last, its bytes, and the run of equal ones
        self.last_implied = -1
        self.last_failed = b""
        self.implied_run = 0
        #: stream heads, most recently continued first: [counter, head id, last data, frame no
        #: of its last continuation by one, counter before a skip ahead or None, frame no of it]
        self.heads: list[list[Any]] = []
        self.frames = 0
        self.hits: collections.deque[int] = collections.deque(maxlen=_EVIDENCE_WINDOW)
        #: hits per head id (or _TWIN / _NO_HEAD) within the window
        self.counts: dict[int, int] = {}
        self.next_id = 0
        self.flagged = False

    def _continued_head(self, alive: int, data: bytes, max_delta: int) -> int:
        """Index of the head this frame continues, or _TWIN / _REPEAT / _BACK / _NO_HEAD."""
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
        if heads:
            current = heads[0]
            if 2 <= (alive - current[0]) & 15 <= max_delta:
                return 0  # frames lost: only the current stream may skip ahead
            if current[4] is not None and self.frames - current[5] <= _HEAD_TTL and \
                    1 <= (alive - current[4]) & 15 <= max_delta:
                return _BACK  # the skip was a stray's: the stream goes on from before it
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
        to a new head. A skip ahead on the current head keeps the counter it skipped from for
        :data:`_HEAD_TTL` frames, and a frame that continues that one ("back") continues the
        current head too; only a continuation by one keeps a head followed. A stray that passed
        the CRC with a counter a few ahead (or a few of them) must not push the genuine stream
        onto a new head while the old one stays followed: the genuine stream's own hits in the
        window would then read as a second sender. A second sender whose counters run a few
        ahead of ours goes "back" every other frame: back hits are evidence, as twins are.
        Two senders each continue their own head all the time. Declared when the second most
        continued head (its hits interleaved with the first's: :meth:`_interleaved`), the
        same-counter, other-content "twin" frames or the "back" frames have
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
            if (alive - head[0]) & 15 == 1:
                head[3] = self.frames
            elif head[4] is None:  # a skip ahead: kept followed by continuations only
                head[4], head[5] = head[0], self.frames
            head[0], head[2] = alive, data
            hit = head[1]
        elif index == _BACK:
            head = heads[0]
            head[0], head[2], head[3], head[4] = alive, data, self.frames, None
            hit = _BACK
        elif index >= 0:
            head = heads.pop(index)
            head[0], head[2], head[3], head[4] = alive, data, self.frames, None
            heads.insert(0, head)
            hit = head[1]
        elif index == _NO_HEAD:
            # a new head goes last: it becomes current only once something continues it
            if len(heads) == _HEADS:
                heads.pop()
            heads.append([alive, self.next_id, data, self.frames, None, 0])
            self.next_id += 1
            hit = _NO_HEAD
        else:
            hit = _TWIN
        return self._count_hit(hit)

    def _interleaved(self, first: int, second: int) -> int:
        """Hits of two heads in the window that fall within the other's span of hits (the
        fewer of the two counts).

        Two senders continue their heads side by side, so hits of each fall between the
        other's first and last. One sender that moved to a new head (strays took its counter)
        leaves the old head's hits before the new one's: none interleaved, however many each
        has, even while a stray that continues the old head keeps it followed for a while (one,
        when such a stray comes after the new head's first hit: :data:`_INTERLEAVED` is 2)."""
        positions: dict[int, list[int]] = {first: [], second: []}
        for index, hit in enumerate(self.hits):
            if hit in positions:
                positions[hit].append(index)
        a, b = positions[first], positions[second]
        if not a or not b:
            return 0
        within_b = sum(b[0] < i < b[-1] for i in a)
        within_a = sum(a[0] < i < a[-1] for i in b)
        return min(within_a, within_b)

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
        ranked = sorted(((n, h) for h, n in counts.items() if h in following), reverse=True)
        second = ranked[1][0] if len(ranked) > 1 and \
            self._interleaved(ranked[0][1], ranked[1][1]) >= _INTERLEAVED else 0
        self.flagged = max(second, counts.get(_TWIN, 0),
                           counts.get(_BACK, 0)) >= SECOND_SENDER_EVIDENCE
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
      :class:`SenderEvidence` (``evidence``): ``SECOND_SENDER`` once confirmed in the current
      session, ``WRONG_SESSION`` once confirmed in another (a replay, a node of another run);
      below the evidence ``FOREIGN_FRAME`` when its CRC is right for the current session (noise
      that passed by chance, or the first frames of a second node), else ``BAD_CRC``;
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
        ``ours``: it passes the current session's checks (CRC, and MAC in authenticated mode).

        ``SECOND_SENDER`` once the evidence confirms a sender in the current session (sticky until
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

    def forget(self, frame_id: int) -> None:
        """Forget the counter history of ``frame_id``: its next frame starts the stream (the
        frames before a sender's known first one were not its own)."""
        self._streams.pop(frame_id, None)

    def revert(self, frame_id: int) -> None:
        """Undo the counter step of the last frame of ``frame_id``: the application refused it.

        A frame that passes E2E but fails a plausibility check (a forgery, most likely) must not
        take the genuine frame's counter slot, or the genuine frame would be refused as stale.
        """
        stream = self._streams.get(frame_id)
        if stream is not None:
            stream.last, stream.anchors = stream.previous, stream.previous_anchors
            stream.last_data = stream.previous_data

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

    def _sequence(self, stream: _Stream, alive: int, status: Check, data: bytes) -> Check | None:
        """The counter policy: ``status`` as decoded, ``SKIPPED_COUNTER`` after a gap,
        ``STALE_COUNTER`` for a repeat, None out of sequence (the reference stays).

        Any frame that passes the CRC may be a stray (random bytes pass an 8-bit CRC once in
        256, with a random counter and, a third of the time, values in range), and no single
        stray may cost the genuine stream its next frame. A frame is checked against the
        reference (the last frame accepted) and, when it does not continue that, against the
        *anchors*: the last :data:`ANCHORS` frames whose values were used. The genuine stream
        stands on one of them while the strays after it come and go: after a stray accepted with
        a skip (the genuine next frame is then 10..15 behind it), after a stray on the genuine
        next counter (the genuine frame then has the stray's counter and other bytes), after
        strays whose values were refused (they move the reference, never an anchor), after up
        to ``ANCHORS - 1`` strays whose values were used. A repeat of the reference's or an
        anchor's bytes stays stale: another frame with a known counter may be the genuine one,
        the same frame again is not. The price: a counter up to ``ANCHORS - 1`` behind the
        reference is accepted too (a stray passes the counter check 9 times in 16, not 7)."""
        last = stream.previous = stream.last
        anchors = stream.previous_anchors = stream.anchors
        stream.previous_data = stream.last_data
        used = status not in (_OOR, _NANC)
        if last is None:
            stream.last, stream.last_data = alive, data
            stream.anchors = ((alive, data),) if used else ()
            return status
        if data == stream.last_data:
            return _STALE
        for _, known in anchors:  # a loop, not any() over a generator: once per frame
            if data == known:
                return _STALE
        max_delta = self.max_delta
        delta = (alive - last) & 15
        if not 1 <= delta <= max_delta:
            steps = [d for d in ((alive - anchor) & 15 for anchor, _ in anchors)
                     if 1 <= d <= max_delta]
            if steps:
                delta = min(steps)
        if delta == 0:
            return _STALE
        if delta > max_delta:
            return None
        stream.last, stream.pending, stream.last_data = alive, None, data
        if used:
            stream.anchors = (*anchors[1 - ANCHORS:], (alive, data))
        if delta == 1:
            return status
        self.lost += delta - 1
        if status == _OK:
            return _SKIPPED if self.accept_skipped else _STALE
        return status

    def _out_of_sequence(self, stream: _Stream, alive: int, status: Check, codec: FrameCodec,
                         values: tuple[Any, ...] | None, data: bytes
                         ) -> tuple[Check, FrameCodec | None, tuple[Any, ...] | None]:
        """A counter jump beyond ``max_delta``: ``STALE_COUNTER``, unless it continues the
        previous out-of-sequence frame (the sender restarted: the reference moves there).

        Two strays with consecutive counters look like a restart too; the reference moves, but
        the anchors stay (see :meth:`_sequence`), so the genuine next frame is still accepted."""
        pending, stream.pending = stream.pending, alive
        if pending is None or (alive - pending) & 15 != 1:
            self.counts[_STALE] += 1
            return _STALE, codec, values
        stream.last, stream.pending, stream.last_data = alive, None, data
        if status not in (_OOR, _NANC):
            stream.anchors = (*stream.anchors[1 - ANCHORS:], (alive, data))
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
        frame = bytes(data)
        if stream.conflicts(alive, frame, self.max_delta):
            self.second_sender.add(frame_id)
            counts[_SECOND] += 1
            return _SECOND, codec, None
        sequenced = self._sequence(stream, alive, status, frame)
        if sequenced is None:
            return self._out_of_sequence(stream, alive, status, codec, values, frame)
        counts[sequenced] += 1
        return sequenced, codec, values
