"""Tests of hil.link.contract.crc: the table and the CRC against an independent CRC library."""

from __future__ import annotations

import numpy as np
from crccheck.crc import Crc8SaeJ1850

from hil.link.contract.crc import (
    CRC8_TABLE,
    crc8_sae_j1850,
    crc_register,
    implied_crc_register,
)


def test_every_table_entry_agrees_with_crccheck() -> None:
    """A one-byte CRC runs the register 0xFF ^ b through the table once: all 256 entries."""
    for byte in range(256):
        assert crc8_sae_j1850(bytes([byte])) == Crc8SaeJ1850.calc(bytes([byte])), byte
    assert sorted(CRC8_TABLE) == list(range(256))  # a permutation: the inverse exists


def test_random_messages_agree_with_crccheck() -> None:
    rng = np.random.default_rng(7)
    for _ in range(500):
        data = rng.integers(0, 256, size=int(rng.integers(0, 40)), dtype=np.uint8).tobytes()
        assert crc8_sae_j1850(data) == Crc8SaeJ1850.calc(data)


def test_the_implied_register_inverts_the_crc() -> None:
    rng = np.random.default_rng(8)
    for _ in range(200):
        start = crc_register(int(rng.integers(0, 1 << 16)), int(rng.integers(0, 1 << 32)))
        body = rng.integers(0, 256, size=7, dtype=np.uint8).tobytes()
        frame = bytes([crc8_sae_j1850(body, start)]) + body
        assert implied_crc_register(frame) == start
