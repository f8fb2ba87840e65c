"""Authenticated mode after AUTOSAR SecOC: a truncated MAC and a freshness value on every frame.

The plain contract (CRC8, 4-bit counter, session identifier) guards against accidents and naive
nodes; anyone who can read the DBC can still build frames it accepts. In authenticated mode
(``--auth KEYFILE`` on both programs) every frame goes on the bus as a CAN FD frame of
:data:`AUTH_FRAME_LENGTH` = 20 bytes (python-can ``virtual``, ``udp_multicast`` and the loopback
transport carry FD frames)::

    bytes 0..7    the E2E-protected PDU, exactly as in plain mode (CRC, alive counter, signals)
    bytes 8..11   freshness value FV, its low 32 bits (little-endian)
    bytes 12..19  MAC: HMAC-SHA256(key, data_id | session | FV | PDU), first 8 bytes

``data_id`` (2 bytes) and ``session`` (4 bytes) are little-endian, FV 8 bytes little-endian: the
MAC binds a frame to its frame ID, to the session and to its place in the session's sequence.

Freshness (SecOC's freshness value manager, kept per frame ID):

* counter freshness for every frame of a session: the sender counts 1, 2, ... per frame ID; the
  receiver accepts only an FV above the last one it accepted, by at most 2^31 (the full 64-bit
  value is rebuilt from the low 32 bits). A repeat or an older frame is ``BAD_FRESHNESS``;
* time freshness for the session offer (``HostSession``, sent before a session exists): FV is
  the sender's wall clock in milliseconds; the receiver accepts it within
  :data:`OFFER_WINDOW_MS` of its own clock (and above the last offer). An offer copied from an
  old log is refused, so are the frames of that old session (their MAC has the old session).

Verdicts: ``BAD_LENGTH`` (not a 20-byte frame: plain frames are refused in this mode),
``BAD_FRESHNESS``, ``BAD_MAC``; an accepted frame's 8-byte PDU then goes through the usual
:class:`~hil.link.contract.E2EReceiver`.

The key file holds 16 to 64 bytes of key, raw or as hex text; it must not be readable by group
or others (like an ssh key), otherwise :class:`AuthKeyError`.
"""

from __future__ import annotations

import hmac
import os
import stat
import time
from collections.abc import Iterable
from pathlib import Path

from hil.link.contract import NO_SESSION, Check, Contract
from hil.link.errors import ConfigError

__all__ = [
    "AUTH_FRAME_LENGTH",
    "OFFER_WINDOW_MS",
    "AuthKeyError",
    "Authenticator",
    "load_key",
]

PDU_LENGTH = 8
FV_BYTES = 4
MAC_BYTES = 8
#: a CAN FD length (DLC 11): PDU + truncated freshness + truncated MAC
AUTH_FRAME_LENGTH = PDU_LENGTH + FV_BYTES + MAC_BYTES
#: a session offer is fresh within this distance of the receiver's clock [ms]
OFFER_WINDOW_MS = 30_000
KEY_MIN_BYTES, KEY_MAX_BYTES = 16, 64
#: the largest key file read: a 64-byte key as hex text with a line break or two
KEY_FILE_MAX_BYTES = 2 * KEY_MAX_BYTES + 8
_LOW_MASK = (1 << (8 * FV_BYTES)) - 1


class AuthKeyError(ConfigError):
    """The key file is missing, unreadable, too short/long, or readable by others."""


def load_key(path: str | Path) -> bytes:
    """Read a key file: 16..64 bytes raw, or the same as hex text; mode must be 0600 or tighter.

    Nothing is read before the file is known to be a small regular file: it is opened without
    blocking (a FIFO never waits for a writer), checked with ``fstat`` on that very descriptor
    (regular file, mode, size at most :data:`KEY_FILE_MAX_BYTES`), and read at most that far
    (``/dev/zero`` is no regular file; a file that grows meanwhile is refused too).

    Raises
    ------
    AuthKeyError
        Naming the file and what is wrong (the option is ``--auth``).
    """
    where = f"key file {path}"
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError as err:
        raise AuthKeyError(f"{where}: cannot read the key file ({err.strerror})",
                           field="--auth") from None
    try:
        raw = _read_small_regular(fd, where)
    finally:
        os.close(fd)
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = raw
    if not KEY_MIN_BYTES <= len(key) <= KEY_MAX_BYTES:
        raise AuthKeyError(f"{where}: expected a key of {KEY_MIN_BYTES}..{KEY_MAX_BYTES} bytes "
                           f"(raw or hex), got {len(key)}", field="--auth")
    return key


def _read_small_regular(fd: int, where: str) -> bytes:
    """The bytes of an open key file, after every check that needs no read."""
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        raise AuthKeyError(f"{where}: expected a regular file", field="--auth")
    if info.st_mode & 0o077:
        raise AuthKeyError(f"{where}: readable by group or others (mode "
                           f"{stat.S_IMODE(info.st_mode):04o}); expected 0600 or 0400",
                           field="--auth")
    if info.st_size > KEY_FILE_MAX_BYTES:
        raise AuthKeyError(f"{where}: expected at most {KEY_FILE_MAX_BYTES} bytes (a key of "
                           f"{KEY_MIN_BYTES}..{KEY_MAX_BYTES} bytes, raw or hex), got "
                           f"{info.st_size}", field="--auth")
    try:
        raw = os.read(fd, KEY_FILE_MAX_BYTES + 1)
    except OSError as err:
        raise AuthKeyError(f"{where}: cannot read the key file ({err.strerror})",
                           field="--auth") from None
    if len(raw) > KEY_FILE_MAX_BYTES:
        raise AuthKeyError(f"{where}: grew beyond {KEY_FILE_MAX_BYTES} bytes while read",
                           field="--auth")
    return raw


def wall_clock_ms() -> int:
    """Freshness of a session offer: Unix time [ms]."""
    return time.time_ns() // 1_000_000


class Authenticator:
    """Protects the frames one node sends and verifies the ones it receives (one per node).

    Parameters
    ----------
    key : bytes
        The shared key (:func:`load_key`).
    contract : Contract
        Gives every frame ID its data ID.
    timed : iterable of str
        Frames with time freshness (the session offer); all others count per session.
    session : int
        The session the MACs bind to (:meth:`set_session`).

    Attributes
    ----------
    counts : dict of Check to int
        Verification verdicts (accepted frames under ``Check.OK``).
    """

    def __init__(self, key: bytes, contract: Contract, *, timed: Iterable[str] = ("HostSession",),
                 session: int = NO_SESSION) -> None:
        self._key = bytes(key)
        self._data_ids = {c.frame_id: c.data_id.to_bytes(2, "little")
                          for c in contract.frames.values()}
        self._timed = frozenset(contract[name].frame_id for name in timed)
        self._session_bytes = b""
        self._tx_fv: dict[int, int] = {}
        self._rx_fv: dict[int, int] = {}
        self.counts: dict[Check, int] = {}
        self.session = session
        self.set_session(session)

    def set_session(self, session: int) -> None:
        """Bind MACs to ``session``; counter freshness restarts (time freshness carries on)."""
        self.session = session
        self._session_bytes = session.to_bytes(4, "little")
        self._tx_fv = {fid: fv for fid, fv in self._tx_fv.items() if fid in self._timed}
        self._rx_fv = {fid: fv for fid, fv in self._rx_fv.items() if fid in self._timed}

    def _mac(self, frame_id: int, fv: int, pdu: bytes, session: bytes) -> bytes:
        message = self._data_ids[frame_id] + session + fv.to_bytes(8, "little") + pdu
        return hmac.digest(self._key, message, "sha256")[:MAC_BYTES]

    def _session_of(self, frame_id: int) -> bytes:
        return NO_SESSION.to_bytes(4, "little") if frame_id in self._timed else self._session_bytes

    def protect(self, frame_id: int, pdu: bytes, *, now_ms: int | None = None) -> bytes:
        """The 20-byte secured frame for an 8-byte PDU (advances this ID's freshness)."""
        if frame_id in self._timed:
            fv = max(now_ms if now_ms is not None else wall_clock_ms(),
                     self._tx_fv.get(frame_id, 0) + 1)
        else:
            fv = self._tx_fv.get(frame_id, 0) + 1
        self._tx_fv[frame_id] = fv
        mac = self._mac(frame_id, fv, bytes(pdu), self._session_of(frame_id))
        return bytes(pdu) + (fv & _LOW_MASK).to_bytes(FV_BYTES, "little") + mac

    def _full_fv(self, frame_id: int, low: int, now_ms: int | None) -> int | None:
        """The 64-bit FV from its low 32 bits, or None if it is not fresh.

        Counters: the value ``last + d`` with ``d = (low - last) mod 2**32`` in ``1..2**31``
        (an older or repeated frame has ``d`` 0 or above 2**31). Time (session offer): the value
        with these low bits nearest to the receiver's clock, within :data:`OFFER_WINDOW_MS`, and
        above the last offer accepted.
        """
        last = self._rx_fv.get(frame_id, 0)
        if frame_id in self._timed:
            ref = now_ms if now_ms is not None else wall_clock_ms()
            candidate = (ref & ~_LOW_MASK) | low
            fv = min((candidate - _LOW_MASK - 1, candidate, candidate + _LOW_MASK + 1),
                     key=lambda v: abs(v - ref))
            return fv if abs(fv - ref) <= OFFER_WINDOW_MS and fv > last else None
        step = (low - last) & _LOW_MASK
        return last + step if 0 < step <= _LOW_MASK >> 1 else None

    def verify(self, frame_id: int, data: bytes | bytearray, *,
               now_ms: int | None = None) -> tuple[Check, bytes | None]:
        """``(Check.OK, pdu)`` for an authentic, fresh frame, else the verdict and None.

        Frame IDs the contract does not know pass through as ``(UNKNOWN_ID, data)``.
        """
        if frame_id not in self._data_ids:
            return self._count(Check.UNKNOWN_ID), bytes(data)
        if len(data) != AUTH_FRAME_LENGTH:
            return self._count(Check.BAD_LENGTH), None
        data = bytes(data)
        pdu, low, mac = data[:PDU_LENGTH], data[PDU_LENGTH:PDU_LENGTH + FV_BYTES], data[-MAC_BYTES:]
        fv = self._full_fv(frame_id, int.from_bytes(low, "little"), now_ms)
        if fv is None:
            return self._count(Check.BAD_FRESHNESS), None
        if not hmac.compare_digest(mac, self._mac(frame_id, fv, pdu, self._session_of(frame_id))):
            return self._count(Check.BAD_MAC), None
        self._rx_fv[frame_id] = fv
        return self._count(Check.OK), pdu

    def _count(self, check: Check) -> Check:
        self.counts[check] = self.counts.get(check, 0) + 1
        return check
