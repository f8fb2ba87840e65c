"""CRC8 SAE-J1850 as the contract uses it: the table, the start register of a frame, and the
register a received frame implies (run backwards)."""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "CRC8_INIT",
    "CRC8_POLY",
    "CRC8_TABLE",
    "CRC8_XOROUT",
    "NO_SESSION",
    "SESSION_BITS",
    "crc8_sae_j1850",
    "crc_register",
    "implied_crc_register",
]

#: CRC8 SAE-J1850 polynomial (x^8 + x^4 + x^3 + x^2 + 1), init 0xFF, final xor 0xFF, not reflected
CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOROUT = 0xFF
#: the CRC covers bytes 1..7 of an 8-byte frame (byte 0 holds it)
FRAME_LENGTH = 8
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


CRC8_TABLE = _crc8_table()
#: inverse of the table: _CRC8_INVERSE[CRC8_TABLE[i]] == i (the table is a permutation)
_CRC8_INVERSE = tuple(sorted(range(256), key=CRC8_TABLE.__getitem__))


def crc_register(data_id: int, session: int) -> int:
    """CRC register after the data ID (low, high) and, in a session, its 4 bytes (little-endian)."""
    reg = CRC8_INIT
    prefix = [data_id & 0xFF, (data_id >> 8) & 0xFF]
    if session != NO_SESSION:
        prefix += list(session.to_bytes(4, "little"))
    for byte in prefix:
        reg = CRC8_TABLE[reg ^ byte]
    return reg


def implied_crc_register(data: bytes | bytearray) -> int:
    """The CRC start register under which an 8-byte frame's CRC would be right.

    The CRC register update ``c -> T[c ^ b]`` is a permutation, so it can be run backwards from
    the received CRC over bytes 7..1: a frame of another session yields *that* session's register
    for its frame ID every time, a corrupted frame a register that depends on the error.
    """
    reg = data[0] ^ CRC8_XOROUT
    for byte in reversed(data[1:FRAME_LENGTH]):
        reg = _CRC8_INVERSE[reg] ^ byte
    return reg


def crc8_sae_j1850(data: bytes | bytearray | Iterable[int], start: int = CRC8_INIT) -> int:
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
        crc = CRC8_TABLE[crc ^ byte]
    return crc ^ CRC8_XOROUT
