"""The CAN contract: the packaged DBC, loaded once, and fast codecs compiled from it at load."""

from __future__ import annotations

import collections
import functools
import importlib.resources
import math
import secrets
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any

import cantools

from hil.link.errors import ContractError

__all__ = [
    "CRC8_POLY",
    "NO_SESSION",
    "Check",
    "Contract",
    "E2EReceiver",
    "E2ESender",
    "FrameCodec",
    "Reason",
    "Request",
    "SignalLayout",
    "State",
    "crc8_sae_j1850",
    "load_contract",
    "new_session_id",
]

#: CRC8 SAE-J1850 polynomial (x^8 + x^4 + x^3 + x^2 + 1), init 0xFF, final xor 0xFF, not reflected
CRC8_POLY = 0x1D
_CRC8_INIT = 0xFF
_CRC8_XOROUT = 0xFF
#: every frame: CRC in byte 0, alive counter in the low nibble of byte 1
CRC_SIGNAL = "crc"
ALIVE_SIGNAL = "alive"
ALIVE_MODULUS = 16
#: the VAL_ name that marks a physical signal's reserved "not available / NaN" raw value
SNA_NAME = "SNA"
#: classic CAN only: every frame is exactly this long
FRAME_LENGTH = 8
_DBC_RESOURCE = "motorcycle.dbc"
#: session identifier of no session: the CRC covers the data ID only (the session offer itself)
NO_SESSION = 0
#: a session identifier is a 32-bit value, mixed into every frame's CRC after the data ID
SESSION_BITS = 32


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()
#: inverse of the table: _CRC8_INVERSE[_CRC8_TABLE[i]] == i (the table is a permutation)
_CRC8_INVERSE = tuple(sorted(range(256), key=_CRC8_TABLE.__getitem__))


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


def _crc_register(data_id: int, session: int) -> int:
    """CRC register after the data ID (low, high) and, in a session, its 4 bytes (little-endian)."""
    reg = _CRC8_INIT
    prefix = [data_id & 0xFF, (data_id >> 8) & 0xFF]
    if session != NO_SESSION:
        prefix += list(session.to_bytes(4, "little"))
    for byte in prefix:
        reg = _CRC8_TABLE[reg ^ byte]
    return reg


def implied_crc_register(data: bytes | bytearray) -> int:
    """The CRC start register under which an 8-byte frame's CRC would be right.

    The CRC register update ``c -> T[c ^ b]`` is a permutation, so it can be run backwards from
    the received CRC over bytes 7..1: a frame of another session yields *that* session's register
    for its frame ID every time, a corrupted frame a register that depends on the error.
    """
    reg = data[0] ^ _CRC8_XOROUT
    for byte in reversed(data[1:FRAME_LENGTH]):
        reg = _CRC8_INVERSE[reg] ^ byte
    return reg


def crc8_sae_j1850(data: bytes | bytearray | Iterable[int], start: int = _CRC8_INIT) -> int:
    """CRC8 SAE-J1850 (AUTOSAR ``Crc_CalculateCRC8``): poly 0x1D, init 0xFF, xorout 0xFF.

    Parameters
    ----------
    data : bytes
        Bytes to protect.
    start : int
        Internal register start value (0xFF for a fresh CRC).

    Returns
    -------
    int
        The CRC, 0..255.

    Examples
    --------
    >>> hex(crc8_sae_j1850(b"123456789"))
    '0x4b'
    """
    crc = start
    for byte in data:
        crc = _CRC8_TABLE[crc ^ byte]
    return crc ^ _CRC8_XOROUT


class Check(IntEnum):
    """Result of checking a received frame.

    ``check <= Check.SKIPPED_COUNTER`` means the frame is accepted: a skipped counter (frames lost
    in between, AUTOSAR E2E "OK, some lost") is reported but accepted by the default policy.
    Values 0..7 are ordered by severity; 8.. (contract 2) are verdicts about *who* sent the
    frame rather than how it arrived, each rejected:

    * ``SECOND_SENDER``: another node sends this frame ID (one of this node's own IDs came in,
      or two conflicting alive-counter streams interleave);
    * ``WRONG_SESSION``: the CRC fails the same way repeatedly: consistent frames of another
      session (an old log replayed, a second host), not bit errors;
    * ``BAD_FRESHNESS`` / ``BAD_MAC``: authenticated mode only (:mod:`hil.link.auth`);
    * ``IMPLAUSIBLE``: valid frame, values fail a plausibility check
      (:mod:`hil.link.contract.plausibility`; set by the application, never by the receiver).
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


class State(IntEnum):
    """Node state carried in the status frames (DBC ``state``)."""

    INIT = 0
    READY = 1
    RUNNING = 2
    SAFE_STOP = 3
    FAULT = 4


class Reason(IntEnum):
    """Reason code carried in the status frames (DBC ``reason``)."""

    NONE = 0
    POWER_ON = 1
    HOST_REQUEST = 2
    WATCHDOG = 3
    E2E_ERROR = 4
    OUT_OF_RANGE = 5
    NAN_CODED = 6
    DEADLINE_OVERRUN = 7
    CONFIG_INVALID = 8
    CONTRACT_MISMATCH = 9
    INTERNAL_ERROR = 10
    PEER_FAULT = 11
    #: contract 2: another node sends this node's frames, or a second peer answers
    SECOND_NODE = 12
    #: contract 2: a valid frame whose values fail a plausibility check (range / rate)
    IMPLAUSIBLE = 13
    #: contract 2: a session offer refused (while running, or issued too far from our clock)
    SESSION_INVALID = 14
    #: contract 2, authenticated mode: frames failed their MAC or freshness check
    AUTH_ERROR = 15
    #: the bench's operator stopped it (SIGINT / SIGTERM): ramped to its safe state
    OPERATOR_STOP = 16


class Request(IntEnum):
    """Request carried in the control frame (DBC ``request``)."""

    NONE = 0
    CONFIGURE = 1
    START = 2
    STOP = 3
    RESET = 4


# plain module constants: enum attribute access is slow in the hot path
_OK = Check.OK
_SKIPPED = Check.SKIPPED_COUNTER
_STALE = Check.STALE_COUNTER
_BAD_CRC = Check.BAD_CRC
_UNKNOWN_ID = Check.UNKNOWN_ID
_SECOND = Check.SECOND_SENDER
_WRONG_SESSION = Check.WRONG_SESSION

#: DBC signal name -> the IntEnum that must mirror its VAL_ table (checked at load)
_ENUMS: dict[str, type[IntEnum]] = {"state": State, "reason": Reason, "request": Request}


@dataclass(frozen=True)
class SignalLayout:
    """Bit layout and scaling of one application signal, as derived from the DBC.

    Attributes
    ----------
    name : str
        DBC signal name.
    start, length : int
        Intel (little-endian) start bit of the LSB and width [bit].
    scale, offset : float
        physical = raw * scale + offset.
    minimum, maximum : float
        Nominal range (DBC ``[min|max]``); decoded values outside are ``OUT_OF_RANGE``.
    sna_raw : int or None
        Reserved raw value coding NaN / not available (physical signals only).
    unit : str
        Unit from the DBC.
    """

    name: str
    start: int
    length: int
    scale: float
    offset: float
    minimum: float
    maximum: float
    sna_raw: int | None
    unit: str

    @property
    def is_physical(self) -> bool:
        """True for a NaN-capable physical (scaled) signal; False for a wrapping integer."""
        return self.sna_raw is not None

    @property
    def coding_min(self) -> float:
        """Lowest encodable value (raw 0)."""
        return 0 * self.scale + self.offset

    @property
    def coding_max(self) -> float:
        """Highest encodable value (largest raw below the SNA code)."""
        top = (self.sna_raw - 1) if self.sna_raw is not None else (1 << self.length) - 1
        return top * self.scale + self.offset

    @property
    def resolution(self) -> float:
        """One raw step in physical units."""
        return float(self.scale)


EncodeFn = Callable[..., bytes]
DecodeFn = Callable[..., tuple[Check, int, tuple[Any, ...] | None]]


class FrameCodec:
    """Fast encoder/decoder of one frame, generated from its DBC layout once at load.

    ``encode(*values, alive=0) -> bytes`` takes the application signals in ``signals`` order,
    sets the alive counter and the CRC. Physical values saturate at the coding range; NaN encodes
    as the SNA raw value; integer signals wrap modulo 2**length (``seq = k`` is fine).

    ``decode(data) -> (check, alive, values)`` verifies length and CRC and the values (NaN code,
    nominal range); it does not know counter history (see :class:`E2EReceiver`). ``values`` is
    ``None`` for ``BAD_LENGTH`` / ``BAD_CRC`` and a tuple in ``signals`` order otherwise (NaN for
    an SNA-coded value).

    Attributes
    ----------
    name : str
        DBC message name.
    frame_id : int
        11-bit CAN identifier.
    data_id : int
        E2E data ID (DBC attribute ``E2EDataID``) folded into the CRC.
    signals : tuple of str
        Application signals in encode/decode order (DBC order, without ``crc`` and ``alive``).
    layouts : dict of str to SignalLayout
        Layout of every application signal.
    sender : str
        Transmitting node (``Host`` or ``Bench``).
    cycle_time_ms : int or None
        DBC ``GenMsgCycleTime`` (1 = every exchange period at 1 kHz; informative).
    source : str
        Generated Python source of ``encode`` / ``decode`` (for inspection).
    """

    def __init__(
        self,
        *,
        name: str,
        frame_id: int,
        data_id: int,
        layouts: Sequence[SignalLayout],
        sender: str,
        cycle_time_ms: int | None,
    ) -> None:
        self.name = name
        self.frame_id = frame_id
        self.data_id = data_id
        self.signals = tuple(lay.name for lay in layouts)
        self.layouts = {lay.name: lay for lay in layouts}
        self.sender = sender
        self.cycle_time_ms = cycle_time_ms
        # CRC register after the two data-ID bytes (low, high): the default start (no session)
        self.source = _generate_source(self.name, layouts, _crc_register(data_id, NO_SESSION))
        namespace: dict[str, Any] = {
            "_T": _CRC8_TABLE,
            "_NAN": math.nan,
            "_OK": Check.OK,
            "_OOR": Check.OUT_OF_RANGE,
            "_NANC": Check.NAN_CODED,
            "_BADCRC": Check.BAD_CRC,
            "_BADLEN": Check.BAD_LENGTH,
            "_round": round,
            "_from_bytes": int.from_bytes,
        }
        exec(compile(self.source, f"<codec {name}>", "exec"), namespace)
        #: encode(*values, alive=0) -> 8 bytes (see class docstring)
        self.encode: EncodeFn = namespace["encode"]
        #: decode(data) -> (check, alive, values or None)
        self.decode: DecodeFn = namespace["decode"]

    def __repr__(self) -> str:
        return f"FrameCodec({self.name!r}, frame_id=0x{self.frame_id:03X}, signals={self.signals})"

    def crc_start(self, session: int = NO_SESSION) -> int:
        """CRC register start of this frame in ``session`` (``crc=`` of encode / decode).

        Examples
        --------
        >>> fb = load_contract().feedback
        >>> data = fb.encode(0, 100.0, 12.5, crc=fb.crc_start(0x1234ABCD))
        >>> fb.decode(data, crc=fb.crc_start(0x1234ABCD))[0].name, fb.decode(data)[0].name
        ('OK', 'BAD_CRC')
        """
        if not 0 <= session < 1 << SESSION_BITS:
            raise ValueError(f"session: expected 0..2**32-1, got {session}")
        return _crc_register(self.data_id, session)

    # -- convenience (not for the hot path) -------------------------------------------------
    def encode_dict(self, values: Mapping[str, Any], *, alive: int = 0) -> bytes:
        """Encode from a mapping; every signal in ``signals`` is required.

        Raises
        ------
        ContractError
            If a signal is missing or unknown (all problems listed).
        """
        missing = [s for s in self.signals if s not in values]
        unknown = sorted(set(values) - set(self.signals))
        if missing or unknown:
            problems = tuple(
                [f'Frame "{self.name}": missing signal "{s}"' for s in missing]
                + [f'Frame "{self.name}": unknown signal "{s}"' for s in unknown]
            )
            raise ContractError(
                f'Frame "{self.name}": expected signals {list(self.signals)}, '
                f"got {sorted(values)}",
                problems=problems,
            )
        return self.encode(*(values[s] for s in self.signals), alive=alive)

    def decode_dict(self, data: bytes | bytearray) -> tuple[Check, int, dict[str, Any] | None]:
        """Decode into a mapping (same checks as :meth:`decode`)."""
        check, alive, values = self.decode(data)
        if values is None:
            return check, alive, None
        return check, alive, dict(zip(self.signals, values, strict=True))

    def sender_state(self, session: int = NO_SESSION) -> E2ESender:
        """A new E2E sender (alive counter starting at 0) for this frame in ``session``."""
        return E2ESender(self, session)


def _generate_source(name: str, layouts: Sequence[SignalLayout], crc_start: int) -> str:
    """Python source for one frame's encode/decode, with every constant inlined."""
    args = ", ".join(lay.name for lay in layouts)
    enc = [f"def encode({args}, *, alive=0, crc={crc_start}):", "    w = (alive & 15) << 8"]
    dec = [
        f"def decode(data, crc={crc_start}):",
        f"    if len(data) != {FRAME_LENGTH}:",
        "        return (_BADLEN, -1, None)",
        "    w = _from_bytes(data, 'little')",
        "    c = crc",
    ]
    for byte in range(1, FRAME_LENGTH):
        dec.append(f"    c = _T[c ^ ((w >> {8 * byte}) & 255)]")
    dec += [
        f"    if (c ^ {_CRC8_XOROUT}) != (w & 255):",
        "        return (_BADCRC, (w >> 8) & 15, None)",
        "    s = _OK",
    ]
    for lay in layouts:
        mask = (1 << lay.length) - 1
        v = lay.name
        if lay.sna_raw is None:
            enc.append(f"    w |= ({v} & {mask}) << {lay.start}")
            dec.append(f"    {v} = (w >> {lay.start}) & {mask}")
            if lay.minimum > 0 or lay.maximum < mask:
                dec += [
                    f"    if ({v} < {lay.minimum!r} or {v} > {lay.maximum!r}) and s < _OOR:",
                    "        s = _OOR",
                ]
            continue
        top = lay.sna_raw - 1
        enc += [
            f"    x = ({v} - {lay.offset!r}) / {lay.scale!r}",
            f"    r = (_round(x) if x < {top} else {top}) if x > 0.0 else "
            f"(0 if x <= 0.0 else {lay.sna_raw})",
            f"    w |= r << {lay.start}",
        ]
        dec += [
            f"    r = (w >> {lay.start}) & {mask}",
            f"    if r == {lay.sna_raw}:",
            f"        {v} = _NAN",
            "        s = _NANC",
            "    else:",
            f"        {v} = r * {lay.scale!r} + {lay.offset!r}",
            f"        if ({v} < {lay.minimum!r} or {v} > {lay.maximum!r}) and s < _OOR:",
            "            s = _OOR",
        ]
    enc += ["    c = crc"]
    for byte in range(1, FRAME_LENGTH):
        enc.append(f"    c = _T[c ^ ((w >> {8 * byte}) & 255)]")
    enc.append(f"    return (w | (c ^ {_CRC8_XOROUT})).to_bytes({FRAME_LENGTH}, 'little')")
    dec.append(f"    return (s, (w >> 8) & 15, ({args},))")
    return f"# generated from the DBC for frame {name}\n" + "\n".join([*enc, "", *dec]) + "\n"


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

    __slots__ = ("counts", "flagged", "frames", "heads", "hits", "implied_run", "last",
                 "last_failed", "last_implied", "next_id", "previous")

    def __init__(self) -> None:
        self.last: int | None = None
        #: the counter reference before the last frame (restored by E2EReceiver.revert)
        self.previous: int | None = None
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
        ranked = sorted(n for h, n in counts.items() if h >= 0)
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
    * ``delta > max_delta``: ``STALE_COUNTER`` (old / out of sequence), rejected, and the
      reference re-synchronises to this counter so the next in-order frame is ``OK`` again.

    A frame rejected for length or CRC does not touch the counter history. Value checks
    (``NAN_CODED``, ``OUT_OF_RANGE``) come after the counter check: the E2E layer accepted it,
    the application must not use it.

    Who sent it (contract 2):

    * ``SECOND_SENDER``: a frame with one of ``own`` IDs valid in this session (this node sends
      them; no bus hands a node its own frames back, :class:`hil.link.bus.OwnFrameFilterBus`
      sees to that on ``udp_multicast``, so another node of this run sent it; an own-ID frame
      of another session is ``WRONG_SESSION``: a replay, or a node of another run), or a frame
      ID whose counters show
      two counter streams going on (see :meth:`_Stream.conflicts`); from then on every frame of that
      ID is ``SECOND_SENDER`` until :meth:`reset`;
    * ``WRONG_SESSION``: the :data:`WRONG_SESSION_RUN`-th CRC failure in a row of one ID with
      the same implied start register (:func:`implied_crc_register`): frames built for another
      session (an old log replayed, a second host), not bit errors (see :meth:`_crc_failure`).

    Parameters
    ----------
    contract : Contract
        The loaded contract.
    frames : iterable of str
        Names of the frames this node accepts (others give ``UNKNOWN_ID``).
    own : iterable of str
        Names of the frames this node sends (received: ``SECOND_SENDER``).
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
        self.session = NO_SESSION
        self._crc: dict[int, int] = {}
        self.set_session(session)

    def set_session(self, session: int) -> None:
        """Accept frames of ``session`` from now on (counter history and counts restart)."""
        self.session = session
        self._crc = {
            fid: codec.crc_start(NO_SESSION if fid in self._plain else session)
            for fid, codec in self._decoders.items()
        }
        self.reset()

    def reset(self) -> None:
        """Forget counter history, counts and second senders (e.g. after a peer reset)."""
        self._streams.clear()
        self.counts = [0] * len(Check)
        self.lost = 0
        self.second_sender.clear()

    def _foreign_own(self, frame_id: int, data: bytes | bytearray) -> Check:
        """One of this node's own IDs from another node: ``SECOND_SENDER`` if valid in this
        session (a second node in our run), else ``WRONG_SESSION`` (an old log, another run)."""
        own = self._own[frame_id]
        if own.decode(data, own.crc_start(self.session))[0] >= _BAD_CRC:
            return _WRONG_SESSION
        self.second_sender.add(frame_id)
        return _SECOND

    def revert(self, frame_id: int) -> None:
        """Undo the counter step of the last frame of ``frame_id``: the application refused it.

        A frame that passes E2E but fails a plausibility check (a forgery, most likely) must not
        take the genuine frame's counter slot, or the genuine frame would be refused as stale.
        """
        stream = self._streams.get(frame_id)
        if stream is not None:
            stream.last = stream.previous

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
        stream = self._stream(frame_id)
        if bytes(data) != stream.last_failed:
            stream.implied_run = stream.implied_run + 1 if implied == stream.last_implied else 1
        stream.last_implied, stream.last_failed = implied, bytes(data)
        return _WRONG_SESSION if stream.implied_run >= WRONG_SESSION_RUN else _BAD_CRC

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
        last = stream.previous = stream.last
        if last is not None:
            delta = (alive - last) & 15
            if delta != 1:
                if delta == 0:
                    counts[_STALE] += 1
                    return _STALE, codec, values
                stream.last = alive
                if delta > self.max_delta:
                    counts[_STALE] += 1
                    return _STALE, codec, values
                self.lost += delta - 1
                if status == _OK:
                    status = _SKIPPED if self.accept_skipped else _STALE
            else:
                stream.last = alive
        else:
            stream.last = alive
        counts[status] += 1
        return status, codec, values


class Contract:
    """The CAN contract: the DBC (cantools) plus one :class:`FrameCodec` per frame.

    Load once (``load_contract()`` caches the packaged one); the codecs never call cantools.

    Attributes
    ----------
    db : cantools.database.can.Database
        The parsed DBC (for cross-checks, tools and logging; not used in the hot path).
    version : int
        DBC attribute ``ContractVersion`` (also carried in the control frame).
    frames : dict of str to FrameCodec
        Codec per DBC message name.
    by_id : dict of int to FrameCodec
        Codec per CAN identifier.
    session_offer, control, command, feedback, host_status, bench_status : FrameCodec
        The six frames by role.
    path : str
        Where the DBC was read from.
    """

    def __init__(self, db: cantools.database.can.Database, *, path: str = "") -> None:
        self.db = db
        self.path = path
        problems = _validate(db)
        if problems:
            raise ContractError(
                f"DBC {path or '<string>'}: {len(problems)} problem(s): " + "; ".join(problems),
                problems=tuple(problems),
            )
        version_attr = db.dbc.attributes.get("ContractVersion") if db.dbc else None
        self.version = int(version_attr.value) if version_attr is not None else 0
        self.frames: dict[str, FrameCodec] = {}
        for msg in db.messages:
            assert msg.dbc is not None  # _validate found E2EDataID on every message
            layouts = [_layout(sig) for sig in msg.signals if sig.name not in _E2E_SIGNALS]
            self.frames[msg.name] = FrameCodec(
                name=msg.name,
                frame_id=msg.frame_id,
                data_id=int(msg.dbc.attributes["E2EDataID"].value),
                layouts=layouts,
                sender=msg.senders[0] if msg.senders else "",
                cycle_time_ms=msg.cycle_time,
            )
        self.by_id = {c.frame_id: c for c in self.frames.values()}
        self.session_offer = self.frames["HostSession"]
        self.control = self.frames["HostControl"]
        self.command = self.frames["HostCommand"]
        self.feedback = self.frames["BenchFeedback"]
        self.host_status = self.frames["HostStatus"]
        self.bench_status = self.frames["BenchStatus"]

    def __getitem__(self, name: str) -> FrameCodec:
        try:
            return self.frames[name]
        except KeyError:
            known = sorted(self.frames)
            raise KeyError(f"unknown frame '{name}'; expected one of {known}") from None

    def __repr__(self) -> str:
        return f"Contract(version={self.version}, frames={sorted(self.frames)})"

    @classmethod
    def from_file(cls, path: str | Path) -> Contract:
        """Load a DBC file (strict cantools parse) and compile its codecs."""
        try:
            db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
        except (OSError, cantools.database.UnsupportedDatabaseFormatError) as err:
            raise ContractError(f"DBC {path}: cannot load: {err}") from err
        return cls(_can_database(db, str(path)), path=str(path))

    @classmethod
    def from_string(cls, text: str) -> Contract:
        """Load DBC text (tests, tools)."""
        try:
            db = cantools.database.load_string(text, database_format="dbc", strict=True)
        except cantools.database.UnsupportedDatabaseFormatError as err:
            raise ContractError(f"DBC <string>: cannot load: {err}") from err
        return cls(_can_database(db, "<string>"))

    @staticmethod
    def dbc_text() -> str:
        """Text of the packaged DBC (``hil/link/contract/motorcycle.dbc``)."""
        return importlib.resources.files("hil.link.contract").joinpath(_DBC_RESOURCE).read_text()

    @property
    def period_range_s(self) -> tuple[float, float]:
        """Exchange periods the control frame can carry [s]: ``period_us``'s nominal range.

        Examples
        --------
        >>> load_contract().period_range_s  # 20 Hz .. 20 kHz
        (5e-05, 0.05)
        """
        lay = self.control.layouts["period_us"]
        return lay.minimum / 1e6, lay.maximum / 1e6

    def frames_of(self, node: str) -> tuple[str, ...]:
        """Names of the frames ``node`` (``Host`` or ``Bench``) sends, in DBC order."""
        return tuple(name for name, codec in self.frames.items() if codec.sender == node)

    def host_receiver(self, **kw: Any) -> E2EReceiver:
        """E2E receiver for the frames the host accepts (feedback, bench status).

        The host's own frames coming in are ``SECOND_SENDER`` (another host on the bus).
        """
        return E2EReceiver(self, self.frames_of("Bench"), own=self.frames_of("Host"), **kw)

    def bench_receiver(self, **kw: Any) -> E2EReceiver:
        """E2E receiver for the frames the bench accepts (session, control, command, status).

        The session offer is checked without a session; the bench's own frames coming in are
        ``SECOND_SENDER`` (another bench on the bus).
        """
        return E2EReceiver(self, self.frames_of("Host"), own=self.frames_of("Bench"),
                           plain=("HostSession",), **kw)


_E2E_SIGNALS = frozenset({CRC_SIGNAL, ALIVE_SIGNAL})
#: local names of the generated codec functions; signals may not use them
_RESERVED_NAMES = ("c", "data", "r", "s", "w", "x")


def _layout(sig: Any) -> SignalLayout:
    choices = sig.choices or {}
    sna = [raw for raw, label in choices.items() if str(label) == SNA_NAME]
    return SignalLayout(
        name=sig.name,
        start=sig.start,
        length=sig.length,
        scale=sig.scale,
        offset=sig.offset,
        minimum=sig.minimum if sig.minimum is not None else sig.offset,
        maximum=sig.maximum if sig.maximum is not None else ((1 << sig.length) - 1) * sig.scale
        + sig.offset,
        sna_raw=int(sna[0]) if sna else None,
        unit=sig.unit or "",
    )


def _can_database(db: object, where: str) -> cantools.database.can.Database:
    """The loaded database as a CAN database (cantools types the loaders' result as a union)."""
    if not isinstance(db, cantools.database.can.Database):
        raise ContractError(f"DBC {where}: expected a CAN database, got {type(db).__name__}")
    return db


def _validate(db: Any) -> list[str]:
    """Every rule the fast codec relies on; all problems are collected, then raised once."""
    problems: list[str] = []
    data_ids: dict[int, str] = {}
    for msg in db.messages:
        where = f'Frame "{msg.name}"'
        if msg.length != FRAME_LENGTH:
            problems.append(f"{where}: expected length {FRAME_LENGTH}, got {msg.length}")
        if msg.is_extended_frame or msg.is_fd:
            problems.append(f"{where}: expected a classic 11-bit frame")
        attr = msg.dbc.attributes.get("E2EDataID") if msg.dbc else None
        if attr is None:
            problems.append(f"{where}: missing attribute E2EDataID")
        elif int(attr.value) in data_ids:
            problems.append(
                f"{where}: E2EDataID {attr.value} already used by {data_ids[int(attr.value)]}"
            )
        else:
            data_ids[int(attr.value)] = msg.name
        names = {s.name: s for s in msg.signals}
        crc, alive = names.get(CRC_SIGNAL), names.get(ALIVE_SIGNAL)
        if crc is None or (crc.start, crc.length) != (0, 8):
            problems.append(f'{where}: expected signal "crc" at 0|8')
        if alive is None or (alive.start, alive.length) != (8, 4):
            problems.append(f'{where}: expected signal "alive" at 8|4')
        for sig in msg.signals:
            swhere = f'Signal "{sig.name}" in frame "{msg.name}"'
            if not sig.name.isidentifier() or sig.name in _RESERVED_NAMES:
                problems.append(f"{swhere}: expected a Python identifier not in {_RESERVED_NAMES}")
            if sig.byte_order != "little_endian" or sig.is_signed or sig.is_float:
                problems.append(f"{swhere}: expected unsigned little-endian integer raw")
            sna = [r for r, label in (sig.choices or {}).items() if str(label) == SNA_NAME]
            if sna and sna[0] != (1 << sig.length) - 1:
                problems.append(f"{swhere}: expected SNA = {(1 << sig.length) - 1}, got {sna[0]}")
            if not sna and (sig.scale != 1 or sig.offset != 0):
                problems.append(f"{swhere}: a scaled signal needs an SNA value")
            enum = _ENUMS.get(sig.name)
            if enum is not None:
                dbc_choices = {int(r): str(n) for r, n in (sig.choices or {}).items()}
                ours = {int(m): m.name.lower() for m in enum}
                if dbc_choices != ours:
                    problems.append(f"{swhere}: expected choices {ours}, got {dbc_choices}")
    return problems


@functools.cache
def load_contract() -> Contract:
    """The packaged contract, parsed and compiled once per process.

    Examples
    --------
    >>> c = load_contract()
    >>> c.command.signals
    ('seq', 'tau_en', 'w_vd', 'thr')
    >>> c.feedback.signals
    ('seq', 'w_en', 'tau_vd')
    """
    ref = importlib.resources.files("hil.link.contract").joinpath(_DBC_RESOURCE)
    with importlib.resources.as_file(ref) as path:
        return Contract.from_file(path)
