"""Open CAN buses from one-line specifications through python-can's own dispatch, ``can.Bus``.

Specification: ``INTERFACE:CHANNEL[,key=value...]``, split at the *first* colon, so
``remote:ws://127.0.0.1:54701/`` works; or ``auto``. Examples::

    socketcan:vcan0                       # Linux SocketCAN (vcan0, can0) - the first-class path
    virtual:hil                           # python-can in-process bus (one process only)
    remote:ws://127.0.0.1:54701/          # the loopback transport's relay (hil.link.transport)
    udp_multicast:ff01::7079:7468:6f6e    # UDP multicast, interface-local (never leaves the host)
    virtual:hil,receive_own_messages=true # extra keyword arguments for can.Bus

The project's two bus backends are python-can interfaces of their own, registered under the
``can.interface`` entry point (pyproject.toml), so ``can.Bus(interface="hil-remote", ...)`` opens
them for anyone: ``hil-remote`` (:class:`hil.link.remote.RemoteBus`, bounded waits) and
``hil-udp-multicast`` (:class:`hil.link.multicast.OwnFrameFilterBus`, without the looped-back
copies of a node's own frames). A spec naming ``remote`` or ``udp_multicast`` opens them
(:data:`PROJECT_INTERFACES`).

``auto`` means SocketCAN ``vcan0`` when ``/sys/class/net/vcan0`` exists, otherwise
``udp_multicast`` on the fixed interface-local IPv6 group :data:`AUTO_GROUP` and port
:data:`AUTO_PORT` (environment ``HIL_AUTO_PORT`` overrides the port): no broker, so a
``vps-emulator --bus auto`` and a ``hil-host --bus auto`` started by hand in two shells meet. The
kernel never puts interface-local (``ff01::/16``) multicast on a wire: Linux delivers the loopback
copy and drops it at the interface. A pair that must meet nobody else (``--spawn-vps``, parallel
tests) gets the same group on a port of its own (:func:`private_spec`).

A bus whose frames leave the host (:func:`exposure`: udp_multicast on an IPv4 group or an IPv6
scope wider than interface-local, ``remote:`` to a non-loopback host) is opened with a warning
naming where the frames go.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import socket
import urllib.parse
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from hil.link.errors import BusConfigError

__all__ = ["AUTO", "AUTO_GROUP", "AUTO_PORT", "PROJECT_INTERFACES", "BusSpec", "auto_spec",
           "exposure", "open_bus", "parse_bus_spec", "private_spec", "vcan_available"]

logger = logging.getLogger(__name__)

#: spec interface -> the project's python-can interface that opens it (entry point names)
PROJECT_INTERFACES = {"remote": "hil-remote", "udp_multicast": "hil-udp-multicast"}
#: IPv6 multicast scopes (RFC 4291 / 7346) by the 4-bit scope field
_SCOPES = {1: "interface-local", 2: "link-local", 3: "realm-local", 4: "admin-local",
           5: "site-local", 8: "organization-local", 14: "global"}
#: the automatic choice: socketcan vcan0 if present, else interface-local UDP multicast
AUTO = "auto"
#: interface-local (scope 1) IPv6 multicast group of ``auto``: never leaves the host
AUTO_GROUP = "ff01::7079:7468:6f6e"
#: UDP port of ``auto`` (shared by separately started processes); ``HIL_AUTO_PORT`` overrides it
AUTO_PORT = 47100
#: network interface the ``auto`` choice looks for
AUTO_VCAN = "vcan0"
_SYS_CLASS_NET = Path("/sys/class/net")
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


def exposure(spec: str | BusSpec) -> str:
    """Where the frames of a bus go beyond this host, in words ("" if they stay on it).

    Examples
    --------
    >>> exposure("udp_multicast:ff01::7079:7468:6f6e"), exposure("remote:ws://127.0.0.1:5/")
    ('', '')
    >>> exposure("udp_multicast:ff02::1:2")
    'udp_multicast group ff02::1:2 is link-local: its frames reach every host on the network link'
    """
    parsed = parse_bus_spec(spec)
    if parsed.interface in ("udp_multicast", "hil-udp-multicast"):
        return _multicast_exposure(parsed.channel)
    if parsed.interface in ("remote", "hil-remote"):
        url = parsed.channel if "://" in parsed.channel else "ws://" + parsed.channel
        host = urllib.parse.urlsplit(url).hostname or ""
        if host == "localhost" or _is_loopback(host):
            return ""
        return f"remote bus {url}: its frames travel over the network to host {host}"
    return ""


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _multicast_exposure(group: str) -> str:
    try:
        address = ipaddress.ip_address(group)
    except ValueError:
        return f"udp_multicast group {group!r}: not an IP address; its frames may leave the host"
    if address.version == 4:
        return (f"udp_multicast group {group} is IPv4 multicast: its frames go out on the "
                f"network of the default multicast route (every host there that joins it)")
    scope = address.packed[1] & 0x0F
    if scope <= 1:
        return ""
    name = _SCOPES.get(scope, f"scope {scope}")
    reach = "every host on the network link" if scope == 2 else f"the {name} network"
    return f"udp_multicast group {group} is {name}: its frames reach {reach}"


def open_bus(spec: str | BusSpec, **kw: Any) -> can.BusABC:
    """Open a bus through ``can.Bus(interface=..., channel=..., **options, **kw)``.

    python-can errors (missing device, refused connection...) pass through unchanged.
    ``remote`` and ``udp_multicast`` open the project's interfaces (:data:`PROJECT_INTERFACES`).
    A bus whose frames leave the host is opened with a warning saying where (:func:`exposure`).

    Parameters
    ----------
    spec : str or BusSpec
        See :func:`parse_bus_spec`; ``auto`` is :func:`auto_spec`.
    **kw
        Extra keyword arguments for ``can.Bus`` (override the spec's options), e.g.
        ``can_filters`` (applied before unpacking on udp_multicast, by the relay on remote, by
        the kernel on socketcan).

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
    away = exposure(parsed)
    if away:
        logger.warning("bus %s: %s", parsed, away)
    options = {**parsed.options, **kw}
    logger.debug("opening bus %s", parsed)
    interface = PROJECT_INTERFACES.get(parsed.interface, parsed.interface)
    return can.Bus(interface=interface, channel=parsed.channel, **options)
