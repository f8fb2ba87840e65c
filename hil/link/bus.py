"""Open CAN buses from one-line specifications, through ``can.Bus`` only (no own backend layer).

Specification: ``INTERFACE:CHANNEL[,key=value...]``, split at the *first* colon, so
``remote:ws://127.0.0.1:54701/`` works; or ``auto``. Examples::

    socketcan:vcan0                       # Linux SocketCAN (vcan0, can0) - the first-class path
    virtual:hil                           # python-can in-process bus (one process only)
    remote:ws://127.0.0.1:54701/          # python-can-remote client (see hil.link.transport)
    udp_multicast:239.74.163.2            # python-can UDP multicast (inside a network namespace)
    virtual:hil,receive_own_messages=true # extra keyword arguments for can.Bus

``auto`` means SocketCAN ``vcan0`` when ``/sys/class/net/vcan0`` exists, otherwise the loopback
transport (:class:`hil.link.transport.LoopbackTransport`) started on demand and stopped with the bus.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from hil.link.errors import BusConfigError
from hil.link.transport import LoopbackTransport, RemoteBus

__all__ = ["AUTO", "BusSpec", "open_bus", "parse_bus_spec", "resolve_bus", "vcan_available"]

logger = logging.getLogger(__name__)

#: the automatic choice: socketcan vcan0 if present, else the loopback transport
AUTO = "auto"
#: network interface the ``auto`` choice looks for
AUTO_VCAN = "vcan0"
_SYS_CLASS_NET = Path("/sys/class/net")
_FORMS = (
    "'INTERFACE:CHANNEL[,key=value...]' (e.g. 'socketcan:vcan0', 'virtual:hil', "
    "'remote:ws://127.0.0.1:54701/') or 'auto'"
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
    return BusSpec(interface, channel, options)


def vcan_available(name: str = AUTO_VCAN) -> bool:
    """True if the network interface ``name`` exists (``/sys/class/net/<name>``)."""
    return (_SYS_CLASS_NET / name).exists()


@contextlib.contextmanager
def resolve_bus(spec: str | BusSpec) -> Iterator[BusSpec]:
    """Resolve ``auto`` to a concrete spec for the duration of the block.

    ``auto`` yields ``socketcan:vcan0`` when it exists, otherwise starts the loopback transport,
    yields its ``remote:ws://127.0.0.1:PORT/`` spec and stops it on exit. Other specs are
    parsed and yielded unchanged. Use it where one process (the host) owns the bus and hands the
    concrete spec to another (the bench subprocess).
    """
    parsed = parse_bus_spec(spec)
    if parsed.interface != AUTO:
        yield parsed
        return
    if vcan_available():
        yield BusSpec("socketcan", AUTO_VCAN)
        return
    with LoopbackTransport() as transport:
        yield parse_bus_spec(transport.spec)


def open_bus(spec: str | BusSpec, **kw: Any) -> can.BusABC:
    """Open a bus through ``can.Bus(interface=..., channel=..., **options, **kw)``.

    python-can errors (missing device, refused connection...) pass through unchanged.

    Parameters
    ----------
    spec : str or BusSpec
        See :func:`parse_bus_spec`; ``auto`` starts the loopback transport if there is no vcan0
        and stops it when the returned bus is shut down (single-process use only: a second
        process must be given the concrete spec, see :func:`resolve_bus`).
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
        if vcan_available():
            return open_bus(BusSpec("socketcan", AUTO_VCAN), **kw)
        transport = LoopbackTransport().start()
        try:
            bus = open_bus(transport.spec, **kw)
        except BaseException:
            transport.close()
            raise
        _stop_with_bus(bus, transport)
        return bus
    options = {**parsed.options, **kw}
    logger.debug("opening bus %s", parsed)
    if parsed.interface == "remote":
        # bounded connect/handshake/send/shutdown (python-can-remote's own client waits forever)
        return RemoteBus(parsed.channel, **options)
    return can.Bus(interface=parsed.interface, channel=parsed.channel, **options)


def _stop_with_bus(bus: can.BusABC, transport: LoopbackTransport) -> None:
    """Make ``bus.shutdown()`` also stop the transport it runs on (after the bus closed)."""
    bus_shutdown = bus.shutdown

    def shutdown() -> None:
        try:
            bus_shutdown()
        finally:
            transport.close()

    bus.shutdown = shutdown  # type: ignore[method-assign]
    bus.hil_transport = transport  # type: ignore[attr-defined]
