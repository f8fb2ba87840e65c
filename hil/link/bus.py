"""Open CAN buses from one-line specifications, through ``can.Bus`` only (no own backend layer).

Specification: ``INTERFACE:CHANNEL[,key=value...]``, split at the *first* colon, so
``remote:ws://127.0.0.1:54701/`` works; or ``auto``. Examples::

    socketcan:vcan0                       # Linux SocketCAN (vcan0, can0) - the first-class path
    virtual:hil                           # python-can in-process bus (one process only)
    remote:ws://127.0.0.1:54701/          # python-can-remote client (see hil.link.transport)
    udp_multicast:239.74.163.2            # python-can UDP multicast (inside a network namespace)
    virtual:hil,receive_own_messages=true # extra keyword arguments for can.Bus

``auto`` means SocketCAN ``vcan0`` when ``/sys/class/net/vcan0`` exists, otherwise python-can's
``udp_multicast`` on the fixed interface-local IPv6 group :data:`AUTO_GROUP` and port
:data:`AUTO_PORT` (environment ``HIL_AUTO_PORT`` overrides the port): no broker, so a
``vps-emulator --bus auto`` and a ``hil-host --bus auto`` started by hand in two shells meet. The
kernel never puts interface-local (``ff01::/16``) multicast on a wire: Linux delivers the loopback
copy and drops it at the interface. A pair that must meet nobody else (``--spawn-vps``, parallel
tests) gets the same group on a port of its own (:func:`resolve_bus`).

udp_multicast loops every frame back to its own sender as well (python-can 4.6 cannot turn that
off: ``receive_own_messages=True`` is not implemented and ``False`` does not stop the kernel's
loopback copy), so :class:`OwnFrameFilterBus` drops the copies of the frames it sent itself: a
node never takes its own frames for the other node's.

The websocket transport (:class:`hil.link.transport.LoopbackTransport`) stays available as
``remote:ws://...``; `hil transport` runs it detached.
"""

from __future__ import annotations

import collections
import contextlib
import ipaddress
import logging
import os
import socket
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS, GeneralPurposeUdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from hil.link.errors import BusConfigError
from hil.link.transport import RemoteBus

__all__ = ["AUTO", "AUTO_GROUP", "AUTO_PORT", "BusSpec", "OwnFrameFilterBus", "auto_spec",
           "open_bus", "parse_bus_spec", "private_spec", "resolve_bus", "vcan_available"]

logger = logging.getLogger(__name__)

#: the automatic choice: socketcan vcan0 if present, else interface-local UDP multicast
AUTO = "auto"
#: interface-local (scope 1) IPv6 multicast group of ``auto``: never leaves the host
AUTO_GROUP = "ff01::7079:7468:6f6e"
#: UDP port of ``auto`` (shared by separately started processes); ``HIL_AUTO_PORT`` overrides it
AUTO_PORT = 47100
#: own frames sent but not yet seen looped back; beyond it the oldest are forgotten
OWN_FRAME_MEMORY = 256
#: network interface the ``auto`` choice looks for
AUTO_VCAN = "vcan0"
_SYS_CLASS_NET = Path("/sys/class/net")
#: the kernel's IPv6 routes, multicast ones included (Linux)
_IPV6_ROUTES = Path("/proc/net/ipv6_route")
_FORMS = (
    "'INTERFACE:CHANNEL[,key=value...]' (e.g. 'socketcan:vcan0', 'virtual:hil', "
    "'remote:ws://127.0.0.1:54701/', 'udp_multicast:ff01::7079:7468:6f6e,port=47100') or 'auto'"
)


@dataclass(frozen=True)
class BusSpec:
    """A parsed bus specification.

    Attributes
    ----------
    interface : str
        python-can interface name (``socketcan``, ``virtual``, ``remote``, ...) or ``auto``.
    channel : str
        Channel for that interface (empty for ``auto``).
    options : dict
        Extra keyword arguments for ``can.Bus`` (values parsed as bool/int/float when they look
        like one, else kept as str).
    """

    interface: str
    channel: str
    options: Mapping[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        if self.interface == AUTO:
            return AUTO
        opts = "".join(f",{k}={_format_value(v)}" for k, v in self.options.items())
        return f"{self.interface}:{self.channel}{opts}"


def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _parse_value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _allowed_interfaces() -> list[str]:
    return sorted(can.VALID_INTERFACES)


def parse_bus_spec(spec: str | BusSpec) -> BusSpec:
    """Parse ``INTERFACE:CHANNEL[,key=value...]`` (split at the first colon) or ``auto``.

    The channel ends at the first comma (channels never contain one); option keys must be
    identifiers.

    Parameters
    ----------
    spec : str or BusSpec
        The specification (a BusSpec is returned unchanged).

    Returns
    -------
    BusSpec

    Raises
    ------
    BusConfigError
        (a ValueError) Malformed, unknown interface, empty channel or bad option; the message
        names the spec and the allowed forms.

    Examples
    --------
    >>> parse_bus_spec("remote:ws://127.0.0.1:54701/")
    BusSpec(interface='remote', channel='ws://127.0.0.1:54701/', options={})
    >>> parse_bus_spec("virtual:hil,receive_own_messages=true").options
    {'receive_own_messages': True}
    """
    if isinstance(spec, BusSpec):
        return spec
    if not isinstance(spec, str):
        raise BusConfigError(f"bus spec: expected str, got {type(spec).__name__}", spec=str(spec))
    text = spec.strip()
    if text.lower() == AUTO:
        return BusSpec(AUTO, "")
    interface, sep, rest = text.partition(":")
    interface = interface.strip().lower()
    if not sep:
        raise BusConfigError(f"bus spec {spec!r}: expected {_FORMS}", spec=spec)
    if interface not in can.VALID_INTERFACES:
        raise BusConfigError(
            f"bus spec {spec!r}: unknown interface {interface!r}; expected {_FORMS} "
            f"with INTERFACE one of {_allowed_interfaces()}",
            spec=spec,
        )
    channel, *pairs = rest.split(",")
    channel = channel.strip()
    if not channel:
        raise BusConfigError(f"bus spec {spec!r}: empty channel; expected {_FORMS}", spec=spec)
    return BusSpec(interface, channel, _parse_options(spec, pairs))


def _parse_options(spec: str, pairs: list[str]) -> dict[str, Any]:
    """The ``key=value`` options of a bus spec; every bad one named in one error."""
    options: dict[str, Any] = {}
    problems = []
    for pair in pairs:
        key, eq, value = pair.partition("=")
        key = key.strip()
        if not eq or not key.isidentifier():
            problems.append(f"option {pair!r}: expected key=value")
        elif key in ("interface", "channel", "bustype"):
            problems.append(f"option {key!r}: given by the INTERFACE:CHANNEL part")
        else:
            options[key] = _parse_value(value.strip())
    if problems:
        raise BusConfigError(
            f"bus spec {spec!r}: " + "; ".join(problems) + f"; expected {_FORMS}", spec=spec
        )
    return options


def vcan_available(name: str = AUTO_VCAN) -> bool:
    """True if the network interface ``name`` exists (``/sys/class/net/<name>``)."""
    return (_SYS_CLASS_NET / name).exists()


def auto_spec() -> BusSpec:
    """The bus ``auto`` means on this machine, shared by every process that asks for it."""
    if vcan_available():
        return BusSpec("socketcan", AUTO_VCAN)
    port = os.environ.get("HIL_AUTO_PORT", "")
    try:
        number = int(port) if port else AUTO_PORT
    except ValueError:
        raise BusConfigError(f"HIL_AUTO_PORT: expected a UDP port 1..65535, got {port!r}",
                             spec=AUTO) from None
    if not 1 <= number <= 65535:
        raise BusConfigError(f"HIL_AUTO_PORT: expected a UDP port 1..65535, got {number}",
                             spec=AUTO)
    return BusSpec("udp_multicast", AUTO_GROUP, {"port": number})


def private_spec() -> BusSpec:
    """The ``auto`` group on a UDP port nobody uses now (chosen by the kernel): a bus of its own
    for a pair of processes that must not meet any other (``--spawn-vps``, parallel tests)."""
    if vcan_available():
        return BusSpec("socketcan", AUTO_VCAN)
    with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as probe:
        probe.bind(("::1", 0))
        port = probe.getsockname()[1]
    return BusSpec("udp_multicast", AUTO_GROUP, {"port": port})


@contextlib.contextmanager
def resolve_bus(spec: str | BusSpec) -> Iterator[BusSpec]:
    """Resolve ``auto`` to a concrete spec for a pair of processes that must meet nobody else.

    ``auto`` yields ``socketcan:vcan0`` when it exists, otherwise the ``auto`` group on a port of
    its own (:func:`private_spec`). Other specs are parsed and yielded unchanged (an explicit bus
    is always used as given). Use it where one process (the host) owns the bus and hands the
    concrete spec to another (the bench subprocess).
    """
    parsed = parse_bus_spec(spec)
    yield private_spec() if parsed.interface == AUTO else parsed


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
    """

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
                return sock
            index = multicast_ifindex(self.group)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, self.hop_limit)
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_IF, index)
            sock.bind((self.group, self.port, 0, index))
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP,
                            group + struct.pack("@I", index))
            return sock
        except OSError:
            sock.close()
            raise


class OwnFrameFilterBus(UdpMulticastBus):
    """python-can ``udp_multicast`` bound to its group (:class:`_GroupBoundMulticast`) that does
    not hand a node the frames it sent itself.

    The kernel loops every datagram back to the sending socket, in send order. Each sent
    datagram (the packed frame, its send timestamp included) is remembered until its copy comes
    back; a received datagram equal to a remembered one is that copy and is dropped unread (a
    peer's datagram never equals a pending own one: it carries the peer's timestamp, an alive
    counter and a CRC). Peers' frames pass unchanged.
    """

    def __init__(self, channel: str, port: int = AUTO_PORT, hop_limit: int = 1,
                 fd: bool = True, **kwargs: Any) -> None:
        if kwargs.pop("receive_own_messages", False):
            raise can.CanInterfaceNotImplementedError(
                "udp_multicast: receive_own_messages is not implemented")
        # UdpMulticastBus.__init__ would open python-can's own socket bound to ("", port)
        can.BusABC.__init__(self, channel, **kwargs)
        self._multicast = _GroupBoundMulticast(channel, port, hop_limit)
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        self._own: collections.deque[bytes] = collections.deque(maxlen=OWN_FRAME_MEMORY)
        #: looped-back copies of own frames dropped on receive
        self.own_dropped = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._can_protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
            raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
        data = pack_message(msg)
        self._own.append(data)
        self._multicast.send(data, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # python-can's own receive, with the looped-back copies of own frames recognised as the
        # datagrams they are (byte for byte) before anything is unpacked: unpacking costs ~20 us
        # a frame here, and half of what the socket delivers is our own
        while True:
            result = self._multicast.recv(timeout)
            if not result:
                return None, False
            data, _, timestamp = result
            if self._is_own_copy(data):
                # look once more without waiting (a peer's frame may be queued behind the
                # copy); BusABC.recv waits out the rest of the caller's timeout
                timeout = 0.0
                continue
            try:
                msg = unpack_message(data, replace={"timestamp": timestamp}, check=True)
            except Exception as err:
                raise can.CanOperationError("could not unpack received message") from err
            if self._can_protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
                return None, False
            return msg, False

    def _is_own_copy(self, data: bytes) -> bool:
        own = self._own
        if not own or data not in own:
            return False
        # copies come back in send order: older pending ones were lost on the way
        while own.popleft() != data:
            pass
        self.own_dropped += 1
        return True


def open_bus(spec: str | BusSpec, **kw: Any) -> can.BusABC:
    """Open a bus through ``can.Bus(interface=..., channel=..., **options, **kw)``.

    python-can errors (missing device, refused connection...) pass through unchanged.
    ``udp_multicast`` opens :class:`OwnFrameFilterBus` (the same python-can bus, without the
    looped-back copies of its own frames).

    Parameters
    ----------
    spec : str or BusSpec
        See :func:`parse_bus_spec`; ``auto`` is :func:`auto_spec`.
    **kw
        Extra keyword arguments for ``can.Bus`` (override the spec's options).

    Returns
    -------
    can.BusABC
        A context manager; ``shutdown()`` is idempotent.

    Raises
    ------
    BusConfigError
        Bad specification.

    Examples
    --------
    >>> with open_bus("virtual:doc") as a, open_bus("virtual:doc") as b:
    ...     a.send(can.Message(arbitration_id=0x100, data=b"\\x01", is_extended_id=False))
    ...     b.recv(1.0).arbitration_id
    256
    """
    parsed = parse_bus_spec(spec)
    if parsed.interface == AUTO:
        parsed = auto_spec()
    options = {**parsed.options, **kw}
    logger.debug("opening bus %s", parsed)
    if parsed.interface == "udp_multicast":
        return OwnFrameFilterBus(channel=parsed.channel, **options)
    if parsed.interface == "remote":
        # bounded connect/handshake/send/shutdown, and a shutdown that tolerates a gone server
        # (python-can-remote's own client waits forever and raises then)
        return RemoteBus(parsed.channel, **options)
    return can.Bus(interface=parsed.interface, channel=parsed.channel, **options)
