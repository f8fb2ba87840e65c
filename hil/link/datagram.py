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

The same template reads a received datagram back (:meth:`DatagramTemplate.data_of`): a datagram
of its layout is its constant pieces around a timestamp and the data, so the data is a slice
once the pieces compare equal. :class:`DatagramTemplates` keeps the templates of a bus, for its
sends and for the layouts it has received (learnt from python-can's own unpacking of the first
frame of each), so that a receive needs no ``msgpack`` map and no :class:`can.Message` either.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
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
        self.is_fd = is_fd
        #: the datagram's length [bytes]
        self.size = len(blob)
        self._middle_at = t_at + 9
        self._data_at = d_at + 2
        self._tail_at = d_at + 2 + length

    def pack(self, data: bytes, timestamp: float) -> bytes:
        """The datagram of the frame with ``data`` (exactly :attr:`length` bytes) and
        ``timestamp`` [s]."""
        if len(data) != self.length:
            raise ValueError(f"frame 0x{self.arbitration_id:X}: expected {self.length} data "
                             f"bytes, got {len(data)}")
        return self._struct.pack(self._head, timestamp, self._middle, data, self._tail)

    def data_of(self, datagram: bytes) -> bytes | None:
        """The frame data if ``datagram`` is a frame of this template (any timestamp), else None.

        >>> t = DatagramTemplate(0x100, 2)
        >>> t.data_of(t.pack(b"ab", 3.0)), DatagramTemplate(0x101, 2).data_of(t.pack(b"ab", 3.0))
        (b'ab', None)
        """
        data_at, tail_at = self._data_at, self._tail_at
        if len(datagram) != self.size or not datagram.startswith(self._head) \
                or datagram[self._middle_at:data_at] != self._middle \
                or datagram[tail_at:] != self._tail:
            return None
        return datagram[data_at:tail_at]


class DatagramTemplates:
    """A bus's templates: one per (frame ID, data length, FD) it sends, and one per layout it
    has received, looked up by the datagram's length (a bus carries a few frame types).

    Bounded to ``capacity`` templates each way (random frames must not grow it: then it starts
    again, and a layout is learnt anew from the next frame of it).
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._sent: dict[tuple[int, int, bool], DatagramTemplate] = {}
        self._received: dict[int, list[DatagramTemplate]] = {}
        self._learnt = 0
        #: (frame ID, datagram length) of frames whose layout no template reproduces
        self._unlearnable: set[tuple[int, int]] = set()

    def for_frame(self, arbitration_id: int, length: int, is_fd: bool) -> DatagramTemplate:
        """The template a frame is sent from (made on first use)."""
        key = (arbitration_id, length, is_fd)
        template = self._sent.get(key)
        if template is None:
            if len(self._sent) >= self.capacity:
                self._sent.clear()
            template = self._sent[key] = DatagramTemplate(arbitration_id, length, is_fd=is_fd)
        return template

    def parse(self, datagram: bytes) -> tuple[DatagramTemplate, bytes] | None:
        """The template of a received datagram and its frame data, if its layout was learnt."""
        for template in self._received.get(len(datagram), ()):
            data = template.data_of(datagram)
            if data is not None:
                return template, data
        return None

    def learn(self, msg: can.Message, datagram: bytes) -> None:
        """Learn the layout of ``datagram`` from python-can's unpacking of it, ``msg``: a data
        frame whose template packs it back byte for byte (the timestamp aside) is parsed by
        :meth:`parse` from then on."""
        key = (msg.arbitration_id, len(datagram))
        if msg.is_remote_frame or msg.is_error_frame or msg.channel is not None \
                or msg.bitrate_switch or msg.error_state_indicator or key in self._unlearnable:
            return
        template = DatagramTemplate(msg.arbitration_id, len(msg.data), is_fd=msg.is_fd,
                                    is_extended_id=msg.is_extended_id)
        if template.data_of(datagram) != bytes(msg.data):  # e.g. a dlc python-can would not set
            if len(self._unlearnable) >= self.capacity:
                self._unlearnable.clear()
            self._unlearnable.add(key)
            return
        if self._learnt >= self.capacity:
            self._received.clear()
            self._learnt = 0
        self._received.setdefault(len(datagram), []).append(template)
        self._learnt += 1


class FrameSender(Protocol):
    """A bus's send of a standard-ID data frame without a :class:`can.Message`."""

    def __call__(self, arbitration_id: int, data: bytes, timestamp: float, *,
                 is_fd: bool = False) -> None: ...


class FrameReceiver(Protocol):
    """A bus's receive of a frame within ``timeout`` [s] (0: a look without waiting) as its ID,
    data and receive timestamp [s], or None."""

    def __call__(self, timeout: float = 0.0) -> tuple[int, bytes, float] | None: ...


def direct_sender(bus: can.BusABC) -> FrameSender | None:
    """``bus.send_frame`` when the bus's own class has one (the project's ``udp_multicast``),
    else None: then frames go as :class:`can.Message` through ``bus.send``. A wrapper that must
    see every frame (the fault injector) is not such a class, whatever it lends from the bus it
    wraps."""
    if callable(getattr(type(bus), "send_frame", None)):
        return cast(FrameSender, bus.send_frame)  # type: ignore[attr-defined]
    return None


def direct_receiver(bus: can.BusABC) -> FrameReceiver | None:
    """``bus.recv_frame`` when the bus's own class has one (as :func:`direct_sender`), else
    None: then frames come as :class:`can.Message` from ``bus.recv``."""
    if callable(getattr(type(bus), "recv_frame", None)):
        return cast(FrameReceiver, bus.recv_frame)  # type: ignore[attr-defined]
    return None


def frame_receiver(bus: can.BusABC,
                   on_message: Callable[[can.Message], None] | None = None) -> FrameReceiver:
    """The bus's direct receiver; or, where the bus has none or ``on_message`` must see each
    received :class:`can.Message` (a frame log), one over ``bus.recv`` that hands over the
    same."""
    direct = direct_receiver(bus) if on_message is None else None
    if direct is not None:
        return direct

    def receive(timeout: float = 0.0) -> tuple[int, bytes, float] | None:
        msg = bus.recv(timeout)
        if msg is None:
            return None
        if on_message is not None:
            on_message(msg)
        return msg.arbitration_id, bytes(msg.data), msg.timestamp
    return receive
