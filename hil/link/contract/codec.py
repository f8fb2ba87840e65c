"""The frame codec: encode/decode functions generated from one frame's DBC layout at load."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hil.link.contract.crc import CRC8_TABLE, CRC8_XOROUT, NO_SESSION, SESSION_BITS, crc_register
from hil.link.contract.e2e import Check, E2ESender
from hil.link.errors import ContractError

__all__ = ["ALIVE_MODULUS", "FRAME_LENGTH", "FrameCodec", "SignalLayout", "alive_counter"]

#: every frame: CRC in byte 0, alive counter in the low nibble of byte 1
CRC_SIGNAL = "crc"
ALIVE_SIGNAL = "alive"
ALIVE_MODULUS = 16
#: the VAL_ name that marks a physical signal's reserved "not available / NaN" raw value
SNA_NAME = "SNA"
#: classic CAN only: every frame is exactly this long
FRAME_LENGTH = 8


def alive_counter(pdu: bytes) -> int:
    """The alive counter of a frame's 8-byte PDU (read without checking the frame)."""
    return pdu[1] & (ALIVE_MODULUS - 1)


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
        self.source = _generate_source(self.name, layouts, crc_register(data_id, NO_SESSION))
        namespace: dict[str, Any] = {
            "_T": CRC8_TABLE,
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
        >>> from hil.link.contract import load_contract
        >>> fb = load_contract().feedback
        >>> data = fb.encode(0, 100.0, 12.5, crc=fb.crc_start(0x1234ABCD))
        >>> fb.decode(data, crc=fb.crc_start(0x1234ABCD))[0].name, fb.decode(data)[0].name
        ('OK', 'BAD_CRC')
        """
        if not 0 <= session < 1 << SESSION_BITS:
            raise ValueError(f"session: expected 0..2**32-1, got {session}")
        return crc_register(self.data_id, session)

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
        f"    if (c ^ {CRC8_XOROUT}) != (w & 255):",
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
    enc.append(f"    return (w | (c ^ {CRC8_XOROUT})).to_bytes({FRAME_LENGTH}, 'little')")
    dec.append(f"    return (s, (w >> 8) & 15, ({args},))")
    return f"# generated from the DBC for frame {name}\n" + "\n".join([*enc, "", *dec]) + "\n"

