"""Exceptions of hil: one root, each subclass also inherits the builtin it refines."""

from __future__ import annotations

__all__ = [
    "BusConfigError",
    "ConfigError",
    "ContractError",
    "HilError",
    "HilTimeoutError",
    "TransportError",
]


class HilError(Exception):
    """Root of every error raised by ``hil`` (host, bus, clock, transport, contract)."""


class HilTimeoutError(HilError, TimeoutError):
    """Something did not happen within its time budget (no feedback, transport did not start)."""


class BusConfigError(HilError, ValueError):
    """A bus specification or bus option is malformed or names an unknown interface.

    Attributes
    ----------
    spec : str
        The specification as given.
    """

    def __init__(self, message: str, *, spec: str = "") -> None:
        super().__init__(message)
        #: the bus specification that was rejected
        self.spec = spec


class TransportError(HilError, RuntimeError):
    """The loopback transport process failed to start, died, or could not be stopped.

    Attributes
    ----------
    returncode : int or None
        Exit status of the transport process if it has exited.
    """

    def __init__(self, message: str, *, returncode: int | None = None) -> None:
        super().__init__(message)
        #: exit status of the transport child (None while it runs or if unknown)
        self.returncode = returncode


class ContractError(HilError, ValueError):
    """The CAN contract (DBC) is inconsistent, or a value cannot be encoded under it.

    Root of the contract errors shared by host and bench (``hil.link.contract`` re-exports it).

    Attributes
    ----------
    problems : tuple of str
        Every problem found (configuration is validated completely, then raised once).
    """

    def __init__(self, message: str, *, problems: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        #: every problem found, one string each
        self.problems = problems


class ConfigError(HilError, ValueError):
    """A run's configuration is invalid; raised before anything starts (CLI exit code 2).

    Attributes
    ----------
    field : str
        The option or parameter at fault (``--bus``, ``--roms``, ``M``...).
    """

    def __init__(self, message: str, *, field: str = "") -> None:
        super().__init__(f"{field}: {message}" if field else message)
        #: the option or parameter at fault
        self.field = field
