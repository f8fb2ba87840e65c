"""The bus-load budget: how much of a real CAN bus the contract's frames take at an exchange rate.

Worst-case frame lengths with bit stuffing, 11-bit identifiers (Davis, Burns, Bril, Lukkien,
"Controller Area Network (CAN) schedulability analysis", Real-Time Systems 35, 2007, for classic
CAN; ISO 11898-1:2015 for CAN FD):

* classic CAN, ``n`` data bytes: ``47 + 8 n`` bits, of which ``34 + 8 n`` (SOF to CRC) may be
  stuffed, one stuff bit per 4 bits at worst: ``+ floor((34 + 8 n - 1) / 4)``; 135 bits for
  8 bytes (135 us at 1 Mbit/s);
* CAN FD with bit-rate switch: the arbitration phase (SOF to BRS, 17 bits, stuffed) and the
  trailer (CRC delimiter, ACK, ACK delimiter, EOF, intermission: 13 bits) at the nominal bit
  rate; ESI, DLC and the data (stuffed at worst one bit per 4), the stuff count (4 bits) and the
  CRC (17 bits up to 16 data bytes, 21 above) with their fixed stuff bits (one per 4 bits, one
  before the stuff count) at the data bit rate.

Frames per second come from the DBC's ``GenMsgCycleTime`` in exchange periods (1: every
exchange, 10: every tenth; 0: sent on events only, left out of the budget).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from hil.link.auth import AUTH_FRAME_LENGTH
from hil.link.container import CONTAINER_ID_OF, FD_LENGTHS, container_length

if TYPE_CHECKING:
    from hil.link.contract import Contract

__all__ = ["FD_LENGTHS", "SIMULATED_INTERFACES", "BusBudget", "FrameLoad", "budget",
           "bus_budget", "classic_bits", "fd_bits", "is_real_can"]

#: load above which a configuration is warned about [fraction of the bit rate]
WARN_LOAD = 0.7
#: python-can interfaces with no bit timing: what a real bus would carry is told, not enforced
SIMULATED_INTERFACES = frozenset({"virtual", "udp_multicast", "remote", "hil-remote",
                                  "hil-udp-multicast"})
#: the CAN FD data-phase bit rate assumed when a bus spec says ``fd=true`` and no
#: ``data_bitrate`` [bit/s]
DEFAULT_DATA_BITRATE = 5e6


def classic_bits(n_bytes: int) -> int:
    """Worst-case bits of a classic CAN frame with an 11-bit ID and ``n_bytes`` (0..8) of data.

    Examples
    --------
    >>> classic_bits(8), classic_bits(0)
    (135, 55)
    """
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"classic CAN data length: expected 0..8 bytes, got {n_bytes}")
    stuffed = 34 + 8 * n_bytes
    return 13 + stuffed + (stuffed - 1) // 4


def fd_bits(n_bytes: int) -> tuple[int, int]:
    """Worst-case bits of a CAN FD frame (11-bit ID, bit-rate switch): ``(nominal, data)``, the
    bits sent at the nominal and at the data bit rate. ``n_bytes`` is padded up to the next
    CAN FD length.

    Examples
    --------
    >>> fd_bits(8), fd_bits(20)
    ((34, 113), (34, 238))
    """
    length = next((n for n in FD_LENGTHS if n >= n_bytes), None)
    if length is None or n_bytes < 0:
        raise ValueError(f"CAN FD data length: expected 0..64 bytes, got {n_bytes}")
    arbitration = 17 + (17 - 1) // 4
    crc = 17 if length <= 16 else 21
    dynamic = 5 + 8 * length  # ESI, DLC, data
    data_phase = dynamic + dynamic // 4 + 4 + crc + (4 + crc + 3) // 4
    return arbitration + 13, data_phase


@dataclass(frozen=True)
class FrameLoad:
    """One frame's share of the bus.

    Attributes
    ----------
    name : str
        DBC frame name.
    frame_id : int
        CAN identifier.
    n_bytes : int
        Data length on the bus [bytes].
    per_s : float
        Frames per second [1/s].
    time_us : float
        Worst-case time on the bus of one frame [us].
    load : float
        Fraction of the bus it takes (per_s * time).
    """

    name: str
    frame_id: int
    n_bytes: int
    per_s: float
    time_us: float
    load: float


@dataclass(frozen=True)
class BusBudget:
    """The frames of a contract on one bus at one exchange rate, and their total load.

    Attributes
    ----------
    rate_hz : float
        Exchange rate [Hz].
    bitrate : float
        Nominal bit rate [bit/s].
    data_bitrate : float or None
        CAN FD data-phase bit rate [bit/s] (None: classic CAN).
    frames : tuple of FrameLoad
        Every cyclic frame.
    load : float
        Total fraction of the bus taken (1.0: full).
    """

    rate_hz: float
    bitrate: float
    data_bitrate: float | None
    frames: tuple[FrameLoad, ...]
    load: float

    @property
    def kind(self) -> str:
        """``"1 Mbit/s classic CAN"`` or ``"CAN FD 1/5 Mbit/s"``."""
        if self.data_bitrate is None:
            return f"{self.bitrate / 1e6:g} Mbit/s classic CAN"
        return f"CAN FD {self.bitrate / 1e6:g}/{self.data_bitrate / 1e6:g} Mbit/s"

    def verdict(self) -> str:
        """One line: the load and whether the bus can carry it."""
        line = f"bus load {self.load * 100:.0f} % of {self.kind} at {self.rate_hz:g} Hz"
        if self.load > 1.0:
            return f"{line}: it cannot carry this exchange rate"
        if self.load > WARN_LOAD:
            return f"{line}: above {WARN_LOAD * 100:.0f} %, little margin for retries and others"
        return line


def is_real_can(interface: str) -> bool:
    """True for an interface whose frames occupy a CAN bus with a bit rate (socketcan, vcan
    standing for one, and the hardware interfaces); False for the simulated buses."""
    return interface not in SIMULATED_INTERFACES


def bus_budget(contract: Contract, rate_hz: float, options: Mapping[str, Any], *,
               auth: bool = False) -> BusBudget:
    """The budget on the bus a spec's options describe: ``bitrate`` (default 1 Mbit/s),
    ``fd`` and ``data_bitrate`` (CAN FD, default 5 Mbit/s) as python-can names them;
    authenticated mode's 20-byte frames need CAN FD. On CAN FD the nodes send an exchange's
    frames in one container frame (hil.link.container)."""
    bitrate = float(options.get("bitrate", 1e6))
    fd = bool(options.get("fd", False)) or auth or "data_bitrate" in options
    data_bitrate = float(options.get("data_bitrate", DEFAULT_DATA_BITRATE)) if fd else None
    return budget(contract, rate_hz, bitrate=bitrate, data_bitrate=data_bitrate,
                  n_bytes=AUTH_FRAME_LENGTH if auth else None, containers=fd)


def budget(contract: Contract, rate_hz: float, *, bitrate: float = 1e6,
           data_bitrate: float | None = None, n_bytes: int | None = None,
           containers: bool = False) -> BusBudget:
    """The bus-load budget of ``contract`` at ``rate_hz`` exchanges per second.

    Parameters
    ----------
    contract : Contract
        The loaded contract (frames, lengths, cycle times in exchange periods).
    rate_hz : float
        Exchange rate [Hz].
    bitrate : float
        Nominal bit rate [bit/s].
    data_bitrate : float, optional
        CAN FD data-phase bit rate [bit/s]; None for classic CAN.
    n_bytes : int, optional
        Data length on the bus of every frame (20 in authenticated mode, an FD length); default
        the DBC's.
    containers : bool
        CAN FD only: a node's slower frames ride in one container frame with its exchange frame
        whenever both are due (hil.link.container), instead of each in its own.

    Examples
    --------
    >>> from hil.link.contract import load_contract
    >>> budget(load_contract(), 1000.0).verdict()
    'bus load 30 % of 1 Mbit/s classic CAN at 1000 Hz'
    >>> for f in budget(load_contract(), 1000.0, data_bitrate=5e6, containers=True).frames:
    ...     print(f"{f.name} 0x{f.frame_id:X} {f.n_bytes} bytes {f.per_s:g}/s")
    HostCommand 0x100 8 bytes 900/s
    BenchFeedback 0x101 8 bytes 900/s
    HostCommand+HostStatus 0x102 24 bytes 100/s
    BenchFeedback+BenchStatus 0x103 24 bytes 100/s
    """
    if not rate_hz > 0 or not bitrate > 0 or (data_bitrate is not None and not data_bitrate > 0):
        raise ValueError(f"rate, bitrate and data bitrate: expected > 0, got {rate_hz}, "
                         f"{bitrate}, {data_bitrate}")

    def frame_time_s(length: int) -> float:
        if data_bitrate is None:
            return classic_bits(length) / bitrate
        nominal, data = fd_bits(length)
        return nominal / bitrate + data / data_bitrate

    rows = _frame_rows(contract, rate_hz, n_bytes, containers and data_bitrate is not None)
    frames = [FrameLoad(name, frame_id, length, per_s, frame_time_s(length) * 1e6,
                        per_s * frame_time_s(length)) for name, frame_id, length, per_s in rows]
    return BusBudget(rate_hz, bitrate, data_bitrate, tuple(frames),
                     sum(f.load for f in frames))


def _frame_rows(contract: Contract, rate_hz: float, n_bytes: int | None,
                containers: bool) -> list[tuple[str, int, int, float]]:
    """The cyclic frames on the bus, by ID: (name, frame ID, data length, frames per second);
    with ``containers``, a node's slower frames ride with its exchange frame."""
    def length_of(name: str) -> int:
        return contract.db.get_message_by_name(name).length if n_bytes is None else n_bytes

    cyclic = [(codec, codec.cycle_time_ms or 0) for codec in contract.frames.values()
              if (codec.cycle_time_ms or 0) > 0]
    per_s = {codec.name: rate_hz / cycle for codec, cycle in cyclic}
    rows = []  # (name, frame ID, length)
    exchange_frame = {codec.sender: codec for codec, cycle in cyclic if cycle == 1}
    for codec, cycle in cyclic:
        partner = exchange_frame.get(codec.sender)
        if containers and cycle > 1 and partner is not None:
            name = f"{partner.name}+{codec.name}"
            per_s[name] = rate_hz / cycle
            per_s[partner.name] -= rate_hz / cycle
            rows.append((name, CONTAINER_ID_OF[codec.sender],
                         container_length((length_of(partner.name), length_of(codec.name)))))
        else:
            rows.append((codec.name, codec.frame_id, length_of(codec.name)))
    return [(name, frame_id, length, per_s[name])
            for name, frame_id, length in sorted(rows, key=lambda row: row[1])]
