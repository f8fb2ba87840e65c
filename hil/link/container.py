"""Container frames: the frames one node sends in one exchange, in one CAN FD frame.

On an FD-capable bus the host's command and, every tenth exchange, its status go out as one
frame, and so do the bench's feedback and status: the layout of AUTOSAR's container I-PDU with
short headers. Each contained frame is preceded by a 4-byte header, its 24-bit frame ID and its
8-bit length (big-endian); a header of zeros, or the end of the frame, ends the list; the
frame is padded with zeros to the next CAN FD data length. The contained frames are the
contract's frames unchanged, each with its own CRC and alive counter (and MAC in authenticated
mode): the receiver checks them one by one as if each had come alone, so a container lost
loses its frames and a corrupted one is refused frame by frame.

One frame per direction and exchange instead of two on a status exchange: on the bus, one
arbitration and one frame overhead fewer; on the nodes, one ``sendto`` and one receive fewer
(``bench/exchange_breakdown.py`` measures both nodes with and without).

Examples
--------
>>> data = pack_container([(0x100, bytes(8)), (0x710, bytes(range(8)))])
>>> len(data)
24
>>> [(hex(i), d.hex()) for i, d in unpack_container(data)]
[('0x100', '0000000000000000'), ('0x710', '0001020304050607')]
"""

from __future__ import annotations

import collections
import functools
import struct
from collections.abc import Iterable, Sequence

from hil.link.datagram import FrameReceiver
from hil.link.errors import ContractError

__all__ = ["BENCH_CONTAINER_ID", "CONTAINER_IDS", "CONTAINER_ID_OF", "FD_LENGTHS",
           "HEADER_LENGTH", "HOST_CONTAINER_ID", "MAX_CONTAINER_LENGTH", "ContainerLayout",
           "ContainerReceiver", "container_length", "pack_container", "unpack_container"]

#: the frame IDs of the host's and the bench's container frames (beside their command and
#: feedback, 0x100 and 0x101: the same priority band)
HOST_CONTAINER_ID = 0x102
BENCH_CONTAINER_ID = 0x103
CONTAINER_IDS = frozenset({HOST_CONTAINER_ID, BENCH_CONTAINER_ID})
#: the container frame of each sending node (DBC node names)
CONTAINER_ID_OF = {"Host": HOST_CONTAINER_ID, "Bench": BENCH_CONTAINER_ID}
#: bytes of a contained frame's header (24-bit ID, 8-bit length)
HEADER_LENGTH = 4
#: the data lengths a CAN FD frame can have [bytes] (ISO 11898-1:2015)
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
#: the longest CAN FD frame [bytes]
MAX_CONTAINER_LENGTH = FD_LENGTHS[-1]


def container_length(frame_lengths: Iterable[int]) -> int:
    """The CAN FD data length of a container of frames of these lengths [bytes].

    >>> container_length([8, 8]), container_length([20, 20])
    (24, 48)
    """
    return _fd_length(sum(HEADER_LENGTH + n for n in frame_lengths))


def _fd_length(used: int) -> int:
    if used > MAX_CONTAINER_LENGTH:
        raise ContractError(f"container: {used} bytes of frames and headers, more than a CAN FD "
                            f"frame carries ({MAX_CONTAINER_LENGTH})")
    return _FD_LENGTH_OF[used]


#: the CAN FD data length that holds n bytes, n = 0..64
_FD_LENGTH_OF = tuple(next(n for n in FD_LENGTHS if n >= used)
                      for used in range(MAX_CONTAINER_LENGTH + 1))


@functools.lru_cache(maxsize=64)
def _header(frame_id: int, length: int) -> bytes:
    if not 0 < frame_id < 1 << 24 or not 0 < length < 256:
        raise ContractError(f"container: frame 0x{frame_id:X} of {length} bytes: expected an ID "
                            f"in 1..0xFFFFFF and 1..255 bytes")
    return frame_id.to_bytes(3, "big") + bytes((length,))


def pack_container(frames: Sequence[tuple[int, bytes]]) -> bytes:
    """The container frame's data carrying ``frames`` (frame ID, data), in order (a node
    sending the same frames over and over keeps their :class:`ContainerLayout`)."""
    return ContainerLayout([(frame_id, len(data)) for frame_id, data in frames]).pack(
        *(data for _, data in frames))


class ContainerLayout:
    """The container of frames of fixed IDs and lengths (an exchange's), packed by one
    ``struct`` call over the headers made once: little to run after a sleep.

    >>> ContainerLayout(((0x100, 2), (0x710, 1))).pack(b"ab", b"c")
    b'\\x00\\x01\\x00\\x02ab\\x00\\x07\\x10\\x01c\\x00'
    """

    def __init__(self, frames: Sequence[tuple[int, int]]) -> None:
        self.frames = tuple(frames)
        used = sum(HEADER_LENGTH + n for _, n in self.frames)
        self._layout = struct.Struct(">" + "".join(f"I{n}s" for _, n in self.frames)
                                     + f"{_fd_length(used) - used}x")
        #: the struct's arguments: each header, then a slot for its frame's data
        self._args: list[int | bytes] = []
        for frame_id, n in self.frames:
            self._args += [int.from_bytes(_header(frame_id, n), "big"), b""]

    def pack(self, *data: bytes) -> bytes:
        """The container's data: the frames' data, in the layout's order and lengths."""
        if len(data) != len(self.frames):
            raise ContractError(f"container: expected {len(self.frames)} frames, got "
                                f"{len(data)}")
        args = self._args
        args[1::2] = data
        return self._layout.pack(*args)


def unpack_container(data: bytes) -> list[tuple[int, bytes]]:
    """The frames a container frame's data carries (frame ID, data), in order.

    Raises
    ------
    ContractError
        If a header promises more bytes than the frame has left.
    """
    frames = []
    at = 0
    while at + HEADER_LENGTH <= len(data):
        frame_id = int.from_bytes(data[at:at + 3], "big")
        length = data[at + 3]
        if frame_id == 0 and length == 0:
            break  # the padding
        start = at + HEADER_LENGTH
        if length == 0 or start + length > len(data):
            raise ContractError(f"container: the frame 0x{frame_id:X} at byte {at} claims "
                                f"{length} bytes, {len(data) - start} left (expected 1..that)")
        frames.append((frame_id, bytes(data[start:start + length])))
        at = start + length
    return frames


class ContainerReceiver:
    """A frame receiver that hands over the frames inside a container frame one by one, each
    with the container's receive timestamp; every other frame passes as it came.

    A container that does not unpack passes as it came too: the receiver's checks refuse its
    ID as they refuse any frame that is not the contract's, and count it.

    Attributes
    ----------
    containers : int
        Container frames received and unpacked.
    """

    def __init__(self, receive: FrameReceiver) -> None:
        self._receive = receive
        self._pending: collections.deque[tuple[int, bytes, float]] = collections.deque()
        self.containers = 0

    def __call__(self, timeout: float = 0.0) -> tuple[int, bytes, float] | None:
        if self._pending:
            return self._pending.popleft()
        frame = self._receive(timeout)
        if frame is None or frame[0] not in CONTAINER_IDS:
            return frame
        try:
            contained = unpack_container(frame[1])
        except ContractError:
            return frame
        if not contained:
            return frame
        self.containers += 1
        stamp = frame[2]
        self._pending.extend((frame_id, data, stamp) for frame_id, data in contained[1:])
        return contained[0][0], contained[0][1], stamp
