"""The ``hil-udp-multicast`` python-can interface: python-can's ``udp_multicast`` bound to its
group, without the looped-back copies of a node's own frames, filtering before it unpacks.

udp_multicast loops every frame back to its own sender as well (python-can 4.6 cannot turn that
off: ``receive_own_messages=True`` is not implemented and ``False`` does not stop the kernel's
loopback copy), so :class:`OwnFrameFilterBus` drops the copies of the frames it sent itself: a
node never takes its own frames for the other node's. On Linux the kernel drops them: the node
sends from a socket of its own (its own source port) and a socket filter (classic BPF, as
SocketCAN filters frames in the kernel) on the receiving socket refuses datagrams from that
port, so an own copy never wakes the node, costs no system call and no comparison (on the
loop's path that was the largest single cost of a received frame here: ~29 µs with the caches
cold after a sleep, against 12 µs for a ``sendto``). Where no socket filter can be attached,
the copies are recognised in user space, byte for byte. Frame filters (``can_filters``) are
applied to the frame ID read straight from the datagram, before anything is unpacked: a frame
nobody asked for costs a comparison, not a ``can.Message`` (python-can's ``udp_multicast`` has
no kernel filter: every datagram to the group reaches every member).

Registered under the ``can.interface`` entry point; ``udp_multicast:`` bus specs open it
(:func:`hil.link.bus.open_bus`).
"""

from __future__ import annotations

import collections
import ctypes
import ipaddress
import logging
import select
import socket
import struct
import time
from pathlib import Path
from typing import Any

import can
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS, GeneralPurposeUdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from hil.link.datagram import DatagramTemplates
from hil.link.errors import BusConfigError

__all__ = ["OwnFrameFilterBus", "multicast_ifindex", "peek_arbitration_id"]

logger = logging.getLogger(__name__)

#: UDP port python-can's udp_multicast uses by default (the project's ``auto`` port)
DEFAULT_PORT = 47100
#: own frames sent but not yet seen looped back; beyond it the oldest are forgotten
OWN_FRAME_MEMORY = 256
#: frame IDs whose filter verdict is remembered (the contract's few; random IDs from noise
#: start the memory over rather than grow it)
MAX_FILTER_VERDICTS = 64
#: datagram templates kept by a bus (a node sends a few frame IDs; more start over)
MAX_TEMPLATES = 64
#: the kernel's IPv6 routes, multicast ones included (Linux)
_IPV6_ROUTES = Path("/proc/net/ipv6_route")
#: python-can's packed frame: a msgpack map whose first entries are the timestamp (a float64)
#: and the arbitration ID; the ID's encoding starts at byte 35
_PACKED_PREFIX = b"\x8b\xa9timestamp\xcb"
_ID_KEY = b"\xaearbitration_id"
_ID_AT = 35
#: Linux SO_ATTACH_FILTER and the classic BPF instructions the filters use (linux/filter.h)
SO_ATTACH_FILTER = 26
_BPF_LD_H_ABS = 0x28  # A = the 16-bit word at offset k (a UDP socket's filter sees the UDP header)
_BPF_JEQ_K = 0x15  # if A == k skip jt instructions, else skip jf
_BPF_RET_K = 0x06  # accept k bytes (0: drop)
_BPF_ACCEPT = 0xFFFFFFFF


def _bpf_program(*instructions: tuple[int, int, int, int]) -> tuple[bytes, ctypes.Array]:
    """``struct sock_fprog`` for ``instructions`` (code, jt, jf, k) and the buffer it points to
    (kept alive until the filter is attached: the kernel copies it)."""
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *i) for i in instructions))
    return struct.pack("HL", len(instructions), ctypes.addressof(code)), code


def refuse_source_port(sock: socket.socket, port: int) -> None:
    """Attach a socket filter that drops every UDP datagram whose source port is ``port``."""
    program, _code = _bpf_program((_BPF_LD_H_ABS, 0, 0, 0), (_BPF_JEQ_K, 0, 1, port),
                                  (_BPF_RET_K, 0, 0, 0), (_BPF_RET_K, 0, 0, _BPF_ACCEPT))
    sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, program)


def refuse_all(sock: socket.socket) -> None:
    """Attach a socket filter that drops every datagram (a socket that only sends)."""
    program, _code = _bpf_program((_BPF_RET_K, 0, 0, 0))
    sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, program)


def peek_arbitration_id(data: bytes) -> int | None:
    """The frame ID of a datagram packed by python-can's ``udp_multicast``, read without
    unpacking it (None: another layout; then the datagram is unpacked as usual).

    Examples
    --------
    >>> peek_arbitration_id(pack_message(can.Message(arbitration_id=0x710)))
    1808
    """
    if not data.startswith(_PACKED_PREFIX) or data[_ID_AT - len(_ID_KEY):_ID_AT] != _ID_KEY:
        return None
    tag = data[_ID_AT]
    if tag < 0x80:  # positive fixint
        return tag
    width = {0xCC: 1, 0xCD: 2, 0xCE: 4}.get(tag)
    if width is None or len(data) < _ID_AT + 1 + width:
        return None
    return int.from_bytes(data[_ID_AT + 1:_ID_AT + 1 + width], "big")


def multicast_ifindex(group: str) -> int:
    """The interface the kernel sends ``group`` out of: its most specific multicast route in
    ``/proc/net/ipv6_route`` (``ff00::/8 dev eth0`` on a plain host). A receiver bound to a
    scoped group must name that interface, and a sender pinned to it meets every receiver."""
    address = ipaddress.IPv6Address(group)
    best: tuple[int, int, str] | None = None  # (-prefix length, metric, device)
    for line in _IPV6_ROUTES.read_text().splitlines():
        dest, plen, *_, metric, _refs, _use, _flags, device = line.split()
        net = ipaddress.IPv6Network((int(dest, 16), int(plen, 16)))
        if net.is_multicast and address in net:
            best = min(best or (1, 0, ""), (-net.prefixlen, int(metric, 16), device))
    if best is None:
        raise BusConfigError(f"udp_multicast:{group}: no IPv6 multicast route on this host "
                             f"(ip -6 route show table local)", spec=group)
    return socket.if_nametoindex(best[2])


class _GroupBoundMulticast(GeneralPurposeUdpMulticastBus):
    """python-can's multicast socket, bound to the group address instead of ``("", port)``.

    Bound to the group, the socket is not a UDP listener on any host address: Linux delivers it
    only datagrams addressed to the group, so a unicast datagram from the network to the port
    is never read as a frame (python-can binds every interface). IPv6 groups are pinned to the
    interface of :func:`multicast_ifindex` (bind scope, sending and membership alike).

    Frames leave from a second socket (bound to the group too, on an ephemeral port of this
    node's own, refusing everything it could receive) and the receiving socket refuses that
    port in the kernel
    (:attr:`kernel_own_filter`; False where no socket filter can be attached: then both go
    through the one socket, as in python-can, and the bus recognises its copies itself).
    """

    #: set by _create_socket
    _tx: socket.socket | None = None
    kernel_own_filter = False

    def _create_socket(self, address_family: socket.AddressFamily) -> socket.socket:
        sock = socket.socket(address_family, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.timestamp_nanosecond = True
            group = socket.inet_pton(address_family, self.group)
            if address_family == socket.AF_INET:
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, self.hop_limit)
                sock.bind((self.group, self.port))
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                                group + struct.pack("@I", socket.INADDR_ANY))
                self._open_sender(sock, address_family, (self.group, 0))
                return sock
            index = multicast_ifindex(self.group)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, self.hop_limit)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_IF, index)
            sock.bind((self.group, self.port, 0, index))
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP,
                            group + struct.pack("@I", index))
            self._open_sender(sock, address_family, (self.group, 0, 0, index), index)
            return sock
        except OSError:
            sock.close()
            raise

    def _open_sender(self, receiver: socket.socket, family: socket.AddressFamily,
                     address: tuple, index: int = 0) -> None:
        """The sending socket, and the receiver's filter against its port (or neither)."""
        tx = socket.socket(family, socket.SOCK_DGRAM)
        try:
            if family == socket.AF_INET:
                tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, self.hop_limit)
            else:
                tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, self.hop_limit)
                tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_IF, index)
            refuse_all(tx)  # before bind: nothing sent to its port is ever queued
            tx.bind(address)
            refuse_source_port(receiver, tx.getsockname()[1])
        except (OSError, AttributeError, ValueError) as err:  # no socket filters here
            tx.close()
            logger.debug("udp_multicast: no kernel filter for own frames (%s)", err)
            return
        self._tx = tx
        self.kernel_own_filter = True

    def send(self, data: bytes, timeout: float | None = None) -> None:
        if self._tx is None:
            super().send(data, timeout)
            return
        if timeout != self._last_send_timeout:
            self._last_send_timeout = timeout
            self._tx.settimeout(timeout)
        try:
            if self._tx.sendto(data, self._send_destination) < len(data):
                raise can.CanTimeoutError()
        except TimeoutError:
            raise can.CanTimeoutError() from None
        except OSError as error:
            raise can.CanOperationError("failed to send via socket") from error

    def shutdown(self) -> None:
        if self._tx is not None:
            self._tx.close()
        super().shutdown()

    def recv(self, timeout: float | None = None) -> tuple[bytes, Any, float] | None:
        """python-can's receive; a look without waiting (``timeout`` 0, the drains of both
        loops) is one non-blocking ``recvmsg`` instead of ``select`` and then ``recvmsg``."""
        if timeout != 0.0 or not self.timestamp_nanosecond:
            return super().recv(timeout)
        try:
            data, ancillary, _flags, sender = self._socket.recvmsg(
                self.max_buffer, self.received_ancillary_buffer_size, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return None
        except OSError as exc:
            raise can.CanOperationError(f"Failed to receive from IP/UDP socket: {exc}") from exc
        return data, sender, self._kernel_timestamp(ancillary)

    def readable(self, timeout: float) -> bool:
        """True once a datagram is queued, False after ``timeout`` [s] without one."""
        try:
            return bool(select.select((self._socket,), (), (), timeout)[0])
        except OSError as exc:
            raise can.CanOperationError(f"Failed to wait on IP/UDP socket: {exc}") from exc

    def _kernel_timestamp(self, ancillary: list[tuple[int, int, bytes]]) -> float:
        """The SO_TIMESTAMPNS receive time [s] (python-can's checks)."""
        if len(ancillary) != 1:
            raise can.CanOperationError(
                "Only requested a single extra field but got a different amount")
        level, kind, payload = ancillary[0]
        if level != socket.SOL_SOCKET or kind != SO_TIMESTAMPNS:
            raise can.CanOperationError("received control message type that was not requested")
        seconds, nanoseconds = struct.unpack(self.received_timestamp_struct, payload)
        if nanoseconds >= 1_000_000_000:
            raise can.CanOperationError(
                f"Timestamp nanoseconds field was out of range: {nanoseconds} not less than 1e9")
        return float(seconds + nanoseconds * 1.0e-9)


class OwnFrameFilterBus(UdpMulticastBus):
    """python-can ``udp_multicast`` bound to its group (:class:`_GroupBoundMulticast`) that does
    not hand a node the frames it sent itself.

    With the kernel's filter (:attr:`kernel_own_filter`) the copies never arrive. Without it:
    the kernel loops every datagram back to the sending socket, in send order. Each sent
    datagram (the packed frame, its send timestamp included) is remembered until its copy comes
    back; a received datagram equal to a remembered one is that copy and is dropped unread (a
    peer's datagram never equals a pending own one: it carries the peer's timestamp, an alive
    counter and a CRC). Peers' frames pass unchanged.
    """

    def __init__(self, channel: str, port: int = DEFAULT_PORT, hop_limit: int = 1,
                 fd: bool = True, **kwargs: Any) -> None:
        if kwargs.pop("receive_own_messages", False):
            raise can.CanInterfaceNotImplementedError(
                "udp_multicast: receive_own_messages is not implemented")
        self._pass: tuple[tuple[int, int], ...] = ()
        self._verdicts: dict[int, bool] = {}
        #: the datagram templates of :meth:`send_frame` and :meth:`recv_frame`
        self._templates = DatagramTemplates(MAX_TEMPLATES)
        #: datagrams dropped by the frame filters before unpacking
        self.filtered = 0
        # UdpMulticastBus.__init__ would open python-can's own socket bound to ("", port)
        can.BusABC.__init__(self, channel, **kwargs)
        self._group_bound = _GroupBoundMulticast(channel, port, hop_limit)
        self._multicast = self._group_bound
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        self._own: collections.deque[bytes] = collections.deque(maxlen=OWN_FRAME_MEMORY)
        #: looped-back copies of own frames dropped on receive (in user space)
        self.own_dropped = 0

    @property
    def kernel_own_filter(self) -> bool:
        """True if the kernel drops this node's own frames before they reach it."""
        return self._group_bound.kernel_own_filter

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        # python-can's hook: kept as (id, mask) pairs for the check before unpacking
        self._pass = tuple((f["can_id"], f["can_mask"]) for f in filters or ())
        self._verdicts = {}

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._can_protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
            raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
        self._send_datagram(pack_message(msg), timeout)

    def send_frame(self, arbitration_id: int, data: bytes, timestamp: float, *,
                   is_fd: bool = False) -> None:
        """Send a standard-ID data frame as :meth:`send` sends its :class:`can.Message`, the
        same datagram, packed from a template of its ID and length (hil.link.datagram)."""
        if is_fd and self._can_protocol is not can.CanProtocol.CAN_FD:
            raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
        template = self._templates.for_frame(arbitration_id, len(data), is_fd)
        self._send_datagram(template.pack(data, timestamp), None)

    def _send_datagram(self, datagram: bytes, timeout: float | None) -> None:
        if not self.kernel_own_filter:
            self._own.append(datagram)
        self._multicast.send(datagram, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # python-can's own receive, with the looped-back copies of own frames recognised as the
        # datagrams they are (byte for byte) and filtered frame IDs read from the datagram,
        # before anything is unpacked: unpacking costs ~20 us a frame here
        while True:
            result = self._multicast.recv(timeout)
            if not result:
                return None, False
            data, _, timestamp = result
            if self._is_own_copy(data) or self._refused(data):
                # look once more without waiting (a peer's frame may be queued behind it);
                # BusABC.recv waits out the rest of the caller's timeout
                timeout = 0.0
                continue
            msg = self._unpack(data, timestamp)
            if msg is None:
                return None, False
            return msg, self._filtered_here(msg.arbitration_id)

    def recv_frame(self, timeout: float = 0.0) -> tuple[int, bytes, float] | None:
        """A peer's frame within ``timeout`` [s] (0: a look without waiting): its ID, data and
        receive timestamp [s] (the kernel's), or None.

        The frames :meth:`recv` hands over (own copies and filtered IDs dropped alike), without
        a :class:`can.Message`: a datagram of a layout seen before is sliced by its template
        (:class:`~hil.link.datagram.DatagramTemplates`); only the first of each layout (and any
        other) is unpacked by python-can (``bench/frame_path.py``).
        """
        frame = self._look()
        if frame is not None or timeout <= 0.0:
            return frame
        deadline = time.monotonic() + timeout
        readable = self._group_bound.readable
        while frame is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0 or not readable(remaining):
                return None
            frame = self._look()
        return frame

    def _look(self) -> tuple[int, bytes, float] | None:
        """The first queued peer frame (own copies and filtered IDs dropped), or None."""
        multicast, templates = self._multicast, self._templates
        while True:
            result = multicast.recv(0.0)
            if not result:
                return None
            datagram, _, timestamp = result
            if self._is_own_copy(datagram) or self._refused(datagram):
                continue
            parsed = templates.parse(datagram)
            if parsed is not None:
                template, data = parsed
                if template.is_fd and self._can_protocol is not can.CanProtocol.CAN_FD:
                    continue
                return template.arbitration_id, data, timestamp
            msg = self._unpack(datagram, timestamp)
            if msg is None or not self._filtered_here(msg.arbitration_id):
                continue
            templates.learn(msg, datagram)
            return msg.arbitration_id, bytes(msg.data), timestamp

    def _unpack(self, datagram: bytes, timestamp: float) -> can.Message | None:
        """python-can's unpacking of a received datagram (None: an FD frame on a classic bus)."""
        try:
            msg = unpack_message(datagram, replace={"timestamp": timestamp}, check=True)
        except Exception as err:
            raise can.CanOperationError("could not unpack received message") from err
        if self._can_protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
            return None
        return msg

    def _refused(self, data: bytes) -> bool:
        """True if the filters refuse the datagram's frame ID (counted in :attr:`filtered`)."""
        if not self._pass:
            return False
        arb_id = peek_arbitration_id(data)
        if arb_id is None or self._passes(arb_id):
            return False
        self.filtered += 1
        return True

    def _filtered_here(self, arb_id: int) -> bool:
        """True if the filters were applied to this frame already (BusABC need not again)."""
        return not self._pass or self._passes(arb_id)

    def _passes(self, arb_id: int) -> bool:
        """The filters' verdict on a frame ID, worked out once per ID (a bus carries a few)."""
        verdict = self._verdicts.get(arb_id)
        if verdict is None:
            if len(self._verdicts) >= MAX_FILTER_VERDICTS:  # random IDs must not grow it
                self._verdicts.clear()
            verdict = self._verdicts[arb_id] = any(
                (arb_id ^ can_id) & mask == 0 for can_id, mask in self._pass)
        return verdict

    def _is_own_copy(self, data: bytes) -> bool:
        own = self._own
        if not own or data not in own:
            return False
        # copies come back in send order: older pending ones were lost on the way
        while own.popleft() != data:
            pass
        self.own_dropped += 1
        return True

