"""The python-can ``udp_multicast`` datagram of a frame, packed from a template made once.

python-can packs every frame it sends on ``udp_multicast`` as a msgpack map of the
:class:`can.Message` fields (``can.interfaces.udp_multicast.utils.pack_message``). For one frame
ID, data length and kind (classic or FD) only two fields of that map change from frame to frame:
the timestamp (a msgpack float 64, 8 bytes) and the data (a msgpack bin of fixed length). A
:class:`DatagramTemplate` packs the map once, at construction, through python-can itself, and
then packs a frame as one ``struct`` call over the constant pieces and the two fields: the same
bytes as ``pack_message``, without a :class:`can.Message` and a dict per frame (after a sleep,
as on the real-time path, the message and its packing cost ~35 µs here and the template ~5 µs:
``bench/frame_path.py``, docs/realtime.md).
"""

from __future__ import annotations

import struct
from typing import Protocol, cast

import can
from can.interfaces.udp_multicast.utils import pack_message

#: marker values, found back in python-can's packing to locate the two fields
_MARK_TIMESTAMP = 1234.5678
_MARK_BYTE = 0xA5


class DatagramTemplate:
    """The datagram of frames with one ID, data length and kind, packed by :meth:`pack`.

    >>> t = DatagramTemplate(0x100, 8)
    >>> msg = can.Message(arbitration_id=0x100, data=bytes(range(8)), is_extended_id=False,
    ...                   timestamp=1.5)
    >>> t.pack(bytes(range(8)), 1.5) == pack_message(msg)
    True
    """

    def __init__(self, arbitration_id: int, length: int, *, is_fd: bool = False,
                 is_extended_id: bool = False) -> None:
        self.arbitration_id = arbitration_id
        self.length = length
        marker = bytes([_MARK_BYTE]) * length
        blob = pack_message(can.Message(arbitration_id=arbitration_id, data=marker,
                                        is_extended_id=is_extended_id, is_fd=is_fd,
                                        timestamp=_MARK_TIMESTAMP))
        stamp = b"\xcb" + struct.pack(">d", _MARK_TIMESTAMP)  # msgpack float 64
        # a bin 8 header (0xc4, length) then the data; lengths up to 64 (CAN FD)
        data = bytes([0xC4, length]) + marker
        t_at, d_at = blob.find(stamp), blob.find(data)
        if t_at < 0 or d_at < t_at or blob.count(stamp) != 1 or blob.count(data) != 1:
            raise ValueError("python-can's udp_multicast packing has changed: no template")
        head, middle, tail = blob[:t_at + 1], blob[t_at + 9:d_at + 2], blob[d_at + 2 + length:]
        self._struct = struct.Struct(f">{len(head)}sd{len(middle)}s{length}s{len(tail)}s")
        self._head, self._middle, self._tail = head, middle, tail

    def pack(self, data: bytes, timestamp: float) -> bytes:
        """The datagram of the frame with ``data`` (exactly :attr:`length` bytes) and
        ``timestamp`` [s]."""
        if len(data) != self.length:
            raise ValueError(f"frame 0x{self.arbitration_id:X}: expected {self.length} data "
                             f"bytes, got {len(data)}")
        return self._struct.pack(self._head, timestamp, self._middle, data, self._tail)


class FrameSender(Protocol):
    """A bus's send of a standard-ID data frame without a :class:`can.Message`."""

    def __call__(self, arbitration_id: int, data: bytes, timestamp: float, *,
                 is_fd: bool = False) -> None: ...


def direct_sender(bus: can.BusABC) -> FrameSender | None:
    """``bus.send_frame`` when the bus's own class has one (the project's ``udp_multicast``),
    else None: then frames go as :class:`can.Message` through ``bus.send``. A wrapper that must
    see every frame (the fault injector) is not such a class, whatever it lends from the bus it
    wraps."""
    if callable(getattr(type(bus), "send_frame", None)):
        return cast(FrameSender, bus.send_frame)  # type: ignore[attr-defined]
    return None
