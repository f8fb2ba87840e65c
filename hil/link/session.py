"""One node's side of a session: the session identifier, its E2E senders, and the optional MAC.

A run is a *session*: the host draws a random identifier (:func:`new_session_id`), offers it in a
``HostSession`` frame before every CONFIGURE, and from then on every frame of either node mixes
it into its CRC (contract 2, docs/can.md); frames of another run fail. In authenticated mode
(:mod:`hil.link.auth`) the MAC binds each frame to the session as well.

:class:`SessionLink` keeps the pieces that change together with the session in one place, for
both the host loop and the bench node: the E2E receiver, the node's E2E senders and the
:class:`~hil.link.auth.Authenticator`.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import can

from hil.link.auth import AUTH_FRAME_LENGTH, PDU_LENGTH, Authenticator
from hil.link.container import ContainerLayout
from hil.link.contract import (
    NO_SESSION,
    Check,
    E2EReceiver,
    E2ESender,
    Reason,
    State,
    implied_crc_register,
)
from hil.link.contract.codec import alive_counter
from hil.link.contract.e2e import FrameCodec

__all__ = ["OFFER_WINDOW_S", "SessionLink", "offer_is_fresh", "offer_stamp"]

#: a session offer is taken only if issued within this distance of the receiver's clock [s]:
#: an offer copied from an old frame log is refused (host and bench share a clock, or NTP)
OFFER_WINDOW_S = 30
_STAMP_MOD = 1 << 16


def offer_stamp(now_s: float | None = None) -> int:
    """``issued_s`` of a session offer: Unix seconds modulo 65536."""
    return int(time.time() if now_s is None else now_s) % _STAMP_MOD


def offer_is_fresh(issued_s: int, now_s: float | None = None) -> bool:
    """True if ``issued_s`` lies within :data:`OFFER_WINDOW_S` of the clock (modulo 65536 s).

    An offer replayed from a log exactly k * 65536 s (18.2 h) after it was made passes; the
    authenticated mode's time freshness has no such wrap (64-bit milliseconds).

    Examples
    --------
    >>> offer_is_fresh(offer_stamp(1000.0), now_s=1010.0), offer_is_fresh(5, now_s=1000.0)
    (True, False)
    """
    distance = (offer_stamp(now_s) - int(issued_s)) % _STAMP_MOD
    return min(distance, _STAMP_MOD - distance) <= OFFER_WINDOW_S


class SessionLink:
    """A node's receiver, senders and authenticator, switched to a session together.

    Parameters
    ----------
    receiver : E2EReceiver
        Checks the frames the node receives.
    senders : iterable of E2ESender
        The node's senders of session frames (not the session offer).
    auth : Authenticator or None
        Authenticated mode; None for plain frames.

    Attributes
    ----------
    session : int
        The current session (:data:`NO_SESSION` before the first).
    modes : dict of str to int
        Frames of the contract's IDs refused because the other node runs another mode:
        ``"authenticated"`` (20-byte frames to a plain node), ``"plain"`` (8-byte frames to an
        authenticated node), ``"other_key"`` (authenticated frames whose MAC fails).
    mode_evidence : int
        The longest run of such frames of one ID whose alive counters follow each other (+1):
        a node in another mode sends a counter stream; random frames whose CRC passes by chance
        (2 in 256) carry random counters, so a run of m of them takes about 16**-(m-1) of those.
        Decisions rest on this, not on the counts.
    """

    def __init__(self, receiver: E2EReceiver, senders: Iterable[E2ESender],
                 auth: Authenticator | None = None) -> None:
        self.receiver = receiver
        self.senders = tuple(senders)
        self.auth = auth
        self.session = NO_SESSION
        self.modes = {"authenticated": 0, "plain": 0, "other_key": 0}
        self.mode_evidence = 0
        #: frame ID -> (last alive counter of a mode-refused frame, length of its run)
        self._mode_runs: dict[int, tuple[int, int]] = {}

    def set_session(self, session: int) -> None:
        """Switch everything to ``session`` (counters and freshness restart)."""
        self.session = session
        self.receiver.set_session(session)
        for sender in self.senders:
            sender.set_session(session)
        if self.auth is not None:
            self.auth.set_session(session)

    def message(self, frame: FrameCodec | int, pdu: bytes, **kw: Any) -> can.Message:
        """The bus frame for an 8-byte PDU (a 20-byte CAN FD frame when authenticated)."""
        frame_id = frame if isinstance(frame, int) else frame.frame_id
        data, is_fd = self.frame_data(frame_id, pdu)
        return can.Message(arbitration_id=frame_id, data=data, is_fd=is_fd,
                           is_extended_id=False, **kw)

    def frame_data(self, frame_id: int, pdu: bytes) -> tuple[bytes, bool]:
        """The data of the bus frame for a PDU and whether it is CAN FD (authenticated: the PDU
        with its MAC and freshness, in an FD frame)."""
        if self.auth is None:
            return pdu, False
        return self.auth.protect(frame_id, pdu), True

    def container_layout(self, frame_ids: tuple[int, ...]) -> ContainerLayout:
        """The container frame of these frames as this link sends them (hil.link.container):
        8 bytes each, or their authenticated 20."""
        length = PDU_LENGTH if self.auth is None else AUTH_FRAME_LENGTH
        return ContainerLayout(tuple((frame_id, length) for frame_id in frame_ids))

    def container_data(self, layout: ContainerLayout, *pdus: bytes) -> bytes:
        """The data of the container frame carrying these PDUs' bus frames, in its order."""
        if self.auth is None:  # the bus frames are the PDUs
            return layout.pack(*pdus)
        protect = self.auth.protect
        return layout.pack(*(protect(frame_id, pdu)
                             for (frame_id, _), pdu in zip(layout.frames, pdus, strict=True)))

    def check(self, frame_id: int,
              data: bytes) -> tuple[Check, FrameCodec | None, tuple[Any, ...] | None]:
        """MAC and freshness (authenticated mode), then the E2E receiver's verdict."""
        if self.auth is not None:
            verdict, pdu = self.auth.verify(frame_id, data)
            if verdict not in (Check.OK, Check.UNKNOWN_ID):
                self.receiver.counts[verdict] += 1
                self._note_mode(frame_id, data, verdict)
                return verdict, None, None
            data = pdu if pdu is not None else data
        elif len(data) == AUTH_FRAME_LENGTH:
            self._note_mode(frame_id, data, Check.BAD_LENGTH)
        return self.receiver.check(frame_id, data)

    def weigh_own_id(self, frame_id: int, data: bytes, ours: bool) -> Check:
        """Count and weigh a frame with one of this node's own IDs that another node sent
        (``ours``: it passes the current session's checks, as the node decides; before a session any
        frame is). See :meth:`~hil.link.contract.E2EReceiver.weigh_foreign`."""
        rx = self.receiver
        pdu = data[:PDU_LENGTH] if self.auth is not None else data
        verdict = Check.BAD_LENGTH if len(pdu) != PDU_LENGTH else \
            rx.weigh_foreign(frame_id, implied_crc_register(pdu), ours)
        rx.counts[verdict] += 1
        return verdict

    def _note_mode(self, frame_id: int, data: bytes, verdict: Check) -> None:
        """Count a refused frame as the other node's mode when its 8-byte PDU is a genuine one
        (its CRC right for no session or this one; random bytes: 2 in 256)."""
        if verdict not in (Check.BAD_MAC, Check.BAD_LENGTH) or \
                len(data) not in (PDU_LENGTH, AUTH_FRAME_LENGTH):
            return
        codec = self.receiver.codec(frame_id)
        register = implied_crc_register(data[:PDU_LENGTH])
        if codec is None or register not in (codec.crc_start(NO_SESSION),
                                             codec.crc_start(self.session)):
            return
        alive = alive_counter(data)
        last, run = self._mode_runs.get(frame_id, (-1, 0))
        run = run + 1 if alive == (last + 1) % 16 else 1
        self._mode_runs[frame_id] = (alive, run)
        self.mode_evidence = max(self.mode_evidence, run)
        if verdict == Check.BAD_MAC:
            self.modes["other_key"] += 1
        elif len(data) == PDU_LENGTH:
            self.modes["plain"] += 1
        elif self.auth is None:
            self.modes["authenticated"] += 1

    def mismatch(self) -> str:
        """Why the other node's frames are all refused, if it is their mode ("" if not).

        Examples
        --------
        >>> from hil.link.contract import load_contract
        >>> c = load_contract()
        >>> link = SessionLink(c.host_receiver(), ())
        >>> status = c.bench_status.sender_state().pack(0, 1, 1, 0, 0, 0)  # a bench's power-on
        >>> _ = link.check(c.bench_status.frame_id, status + bytes(12))  # authenticated there
        >>> link.mismatch()
        '1 frame(s) from the other node were authenticated (--auth there, not here)'
        """
        modes = self.modes
        if modes["authenticated"]:
            return (f"{modes['authenticated']} frame(s) from the other node were authenticated "
                    f"(--auth there, not here)")
        if modes["plain"]:
            return (f"{modes['plain']} frame(s) from the other node were plain, not "
                    f"authenticated (--auth here, not there)")
        if modes["other_key"]:
            return (f"{modes['other_key']} frame(s) from the other node failed their MAC (the "
                    f"nodes' --auth keys differ)")
        return ""

    def strangers(self) -> list[str]:
        """Other nodes on the bus, in words, as this node's checks found them (may be empty).

        A confirmed second sender of this node's own frames (:class:`~hil.link.contract.
        SenderEvidence`), and a bench that never joined the session: a BenchStatus right for no
        session that reads as a power-on status (INIT, ``power_on``; a bench started after the
        offer sends only that). Random bytes read so with p = 2**-20 per frame (CRC 8 bits,
        state 4, reason 8).
        """
        rx = self.receiver
        found = [f"a second sender of frame 0x{fid:03X} in the current session"
                 for fid in sorted(rx.second_sender)]
        for fid, data in sorted(rx.outside_session.items()):
            codec = rx.codec(fid)
            if codec is None or codec.name != "BenchStatus":
                continue
            check, _, values = codec.decode(data, codec.crc_start(NO_SESSION))
            if check < Check.BAD_CRC and values is not None and \
                    (int(values[0]), int(values[1])) == (State.INIT, Reason.POWER_ON):
                found.append("a second bench that never joined the current session (its power-on "
                             "BenchStatus)")
        return found

    def bus_report(self) -> dict[str, Any]:
        """JSON-ready: verdict counts, foreign frames of own IDs, mismatch, other nodes."""
        rx = self.receiver
        return {
            "checks": {Check(i).name.lower(): n for i, n in enumerate(rx.counts) if n},
            "foreign_frames": {f"0x{fid:03X}": n for fid, n in sorted(rx.evidence.seen.items())},
            "mode_mismatch": self.mismatch(),
            "other_nodes": self.strangers(),
        }
