"""The contract's database: the packaged DBC loaded with cantools, validated against every rule
the codec relies on, and one :class:`~hil.link.contract.codec.FrameCodec` compiled per frame."""

from __future__ import annotations

import functools
import importlib.resources
from enum import IntEnum
from pathlib import Path
from typing import Any

import cantools

from hil.link.container import CONTAINER_IDS
from hil.link.contract.codec import (
    ALIVE_SIGNAL,
    CRC_SIGNAL,
    FRAME_LENGTH,
    SNA_NAME,
    FrameCodec,
    SignalLayout,
)
from hil.link.contract.e2e import E2EReceiver
from hil.link.errors import ContractError

__all__ = ["Contract", "Reason", "Request", "State", "load_contract"]

_DBC_RESOURCE = "motorcycle.dbc"


class State(IntEnum):
    """Node state carried in the status frames (DBC ``state``)."""

    INIT = 0
    READY = 1
    RUNNING = 2
    SAFE_STOP = 3
    FAULT = 4


class Reason(IntEnum):
    """Reason code carried in the status frames (DBC ``reason``)."""

    NONE = 0
    POWER_ON = 1
    HOST_REQUEST = 2
    WATCHDOG = 3
    E2E_ERROR = 4
    OUT_OF_RANGE = 5
    NAN_CODED = 6
    DEADLINE_OVERRUN = 7
    CONFIG_INVALID = 8
    CONTRACT_MISMATCH = 9
    INTERNAL_ERROR = 10
    PEER_FAULT = 11
    #: contract 2: another node sends this node's frames, or a second peer answers
    SECOND_NODE = 12
    #: contract 2: a valid frame whose values fail a plausibility check (range / rate)
    IMPLAUSIBLE = 13
    #: contract 2: a session offer refused (while running, or issued too far from our clock)
    SESSION_INVALID = 14
    #: contract 2, authenticated mode: frames failed their MAC or freshness check
    AUTH_ERROR = 15
    #: the bench's operator stopped it (SIGINT / SIGTERM): ramped to its safe state
    OPERATOR_STOP = 16


class Request(IntEnum):
    """Request carried in the control frame (DBC ``request``)."""

    NONE = 0
    CONFIGURE = 1
    START = 2
    STOP = 3
    RESET = 4


#: DBC signal name -> the IntEnum that must mirror its VAL_ table (checked at load)
_ENUMS: dict[str, type[IntEnum]] = {"state": State, "reason": Reason, "request": Request}

class Contract:
    """The CAN contract: the DBC (cantools) plus one :class:`FrameCodec` per frame.

    Load once (``load_contract()`` caches the packaged one); the codecs never call cantools.

    Attributes
    ----------
    db : cantools.database.can.Database
        The parsed DBC (for cross-checks, tools and logging; not used in the hot path).
    version : int
        DBC attribute ``ContractVersion`` (also carried in the control frame).
    frames : dict of str to FrameCodec
        Codec per DBC message name.
    by_id : dict of int to FrameCodec
        Codec per CAN identifier.
    session_offer, control, command, feedback, host_status, bench_status : FrameCodec
        The six frames by role.
    path : str
        Where the DBC was read from.
    """

    def __init__(self, db: cantools.database.can.Database, *, path: str = "") -> None:
        self.db = db
        self.path = path
        problems = _validate(db)
        if problems:
            raise ContractError(
                f"DBC {path or '<string>'}: {len(problems)} problem(s): " + "; ".join(problems),
                problems=tuple(problems),
            )
        version_attr = db.dbc.attributes.get("ContractVersion") if db.dbc else None
        self.version = int(version_attr.value) if version_attr is not None else 0
        self.frames: dict[str, FrameCodec] = {}
        for msg in db.messages:
            assert msg.dbc is not None  # _validate found E2EDataID on every message
            layouts = [_layout(sig) for sig in msg.signals if sig.name not in _E2E_SIGNALS]
            self.frames[msg.name] = FrameCodec(
                name=msg.name,
                frame_id=msg.frame_id,
                data_id=int(msg.dbc.attributes["E2EDataID"].value),
                layouts=layouts,
                sender=msg.senders[0] if msg.senders else "",
                cycle_time_ms=msg.cycle_time,
            )
        self.by_id = {c.frame_id: c for c in self.frames.values()}
        self.session_offer = self.frames["HostSession"]
        self.control = self.frames["HostControl"]
        self.command = self.frames["HostCommand"]
        self.feedback = self.frames["BenchFeedback"]
        self.host_status = self.frames["HostStatus"]
        self.bench_status = self.frames["BenchStatus"]

    def __getitem__(self, name: str) -> FrameCodec:
        try:
            return self.frames[name]
        except KeyError:
            known = sorted(self.frames)
            raise KeyError(f"unknown frame '{name}'; expected one of {known}") from None

    def __repr__(self) -> str:
        return f"Contract(version={self.version}, frames={sorted(self.frames)})"

    @classmethod
    def from_file(cls, path: str | Path) -> Contract:
        """Load a DBC file (strict cantools parse) and compile its codecs."""
        try:
            db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
        except (OSError, cantools.database.UnsupportedDatabaseFormatError) as err:
            raise ContractError(f"DBC {path}: cannot load: {err}") from err
        return cls(_can_database(db, str(path)), path=str(path))

    @classmethod
    def from_string(cls, text: str) -> Contract:
        """Load DBC text (tests, tools)."""
        try:
            db = cantools.database.load_string(text, database_format="dbc", strict=True)
        except cantools.database.UnsupportedDatabaseFormatError as err:
            raise ContractError(f"DBC <string>: cannot load: {err}") from err
        return cls(_can_database(db, "<string>"))

    @staticmethod
    def dbc_text() -> str:
        """Text of the packaged DBC (``hil/link/contract/motorcycle.dbc``)."""
        return importlib.resources.files("hil.link.contract").joinpath(_DBC_RESOURCE).read_text()

    @property
    def period_range_s(self) -> tuple[float, float]:
        """Exchange periods the control frame can carry [s]: ``period_us``'s nominal range.

        Examples
        --------
        >>> load_contract().period_range_s  # 20 Hz .. 20 kHz
        (5e-05, 0.05)
        """
        lay = self.control.layouts["period_us"]
        return lay.minimum / 1e6, lay.maximum / 1e6

    def can_filters(self) -> list[dict[str, int]]:
        """python-can ``can_filters`` passing exactly the contract's frame IDs (and the container
        frames that carry them, hil.link.container): a node that opens
        its bus with them never handles another ID (kernel filters on socketcan; before
        unpacking on udp_multicast; in the relay on ``remote:``).

        Examples
        --------
        >>> [hex(f["can_id"]) for f in load_contract().can_filters()][:2]
        ['0x80', '0x81']
        """
        return [{"can_id": fid, "can_mask": 0x7FF, "extended": False}
                for fid in sorted({*self.by_id, *CONTAINER_IDS})]

    def frames_of(self, node: str) -> tuple[str, ...]:
        """Names of the frames ``node`` (``Host`` or ``Bench``) sends, in DBC order."""
        return tuple(name for name, codec in self.frames.items() if codec.sender == node)

    def host_receiver(self, **kw: Any) -> E2EReceiver:
        """E2E receiver for the frames the host accepts (feedback, bench status).

        The host's own frames coming in are ``SECOND_SENDER`` (another host on the bus).
        """
        return E2EReceiver(self, self.frames_of("Bench"), own=self.frames_of("Host"), **kw)

    def bench_receiver(self, **kw: Any) -> E2EReceiver:
        """E2E receiver for the frames the bench accepts (session, control, command, status).

        The session offer is checked without a session; the bench's own frames coming in are
        ``SECOND_SENDER`` (another bench on the bus).
        """
        return E2EReceiver(self, self.frames_of("Host"), own=self.frames_of("Bench"),
                           plain=("HostSession",), **kw)


_E2E_SIGNALS = frozenset({CRC_SIGNAL, ALIVE_SIGNAL})
#: local names of the generated codec functions; signals may not use them
_RESERVED_NAMES = ("c", "data", "r", "s", "w", "x")


def _layout(sig: Any) -> SignalLayout:
    choices = sig.choices or {}
    sna = [raw for raw, label in choices.items() if str(label) == SNA_NAME]
    return SignalLayout(
        name=sig.name,
        start=sig.start,
        length=sig.length,
        scale=sig.scale,
        offset=sig.offset,
        minimum=sig.minimum if sig.minimum is not None else sig.offset,
        maximum=sig.maximum if sig.maximum is not None else ((1 << sig.length) - 1) * sig.scale
        + sig.offset,
        sna_raw=int(sna[0]) if sna else None,
        unit=sig.unit or "",
    )


def _can_database(db: object, where: str) -> cantools.database.can.Database:
    """The loaded database as a CAN database (cantools types the loaders' result as a union)."""
    if not isinstance(db, cantools.database.can.Database):
        raise ContractError(f"DBC {where}: expected a CAN database, got {type(db).__name__}")
    return db


def _validate(db: Any) -> list[str]:
    """Every rule the fast codec relies on; all problems are collected, then raised once."""
    problems: list[str] = []
    data_ids: dict[int, str] = {}
    for msg in db.messages:
        where = f'Frame "{msg.name}"'
        if msg.length != FRAME_LENGTH:
            problems.append(f"{where}: expected length {FRAME_LENGTH}, got {msg.length}")
        if msg.is_extended_frame or msg.is_fd:
            problems.append(f"{where}: expected a classic 11-bit frame")
        attr = msg.dbc.attributes.get("E2EDataID") if msg.dbc else None
        if attr is None:
            problems.append(f"{where}: missing attribute E2EDataID")
        elif int(attr.value) in data_ids:
            problems.append(
                f"{where}: E2EDataID {attr.value} already used by {data_ids[int(attr.value)]}"
            )
        else:
            data_ids[int(attr.value)] = msg.name
        names = {s.name: s for s in msg.signals}
        crc, alive = names.get(CRC_SIGNAL), names.get(ALIVE_SIGNAL)
        if crc is None or (crc.start, crc.length) != (0, 8):
            problems.append(f'{where}: expected signal "crc" at 0|8')
        if alive is None or (alive.start, alive.length) != (8, 4):
            problems.append(f'{where}: expected signal "alive" at 8|4')
        for sig in msg.signals:
            swhere = f'Signal "{sig.name}" in frame "{msg.name}"'
            if not sig.name.isidentifier() or sig.name in _RESERVED_NAMES:
                problems.append(f"{swhere}: expected a Python identifier not in {_RESERVED_NAMES}")
            if sig.byte_order != "little_endian" or sig.is_signed or sig.is_float:
                problems.append(f"{swhere}: expected unsigned little-endian integer raw")
            sna = [r for r, label in (sig.choices or {}).items() if str(label) == SNA_NAME]
            if sna and sna[0] != (1 << sig.length) - 1:
                problems.append(f"{swhere}: expected SNA = {(1 << sig.length) - 1}, got {sna[0]}")
            if not sna and (sig.scale != 1 or sig.offset != 0):
                problems.append(f"{swhere}: a scaled signal needs an SNA value")
            enum = _ENUMS.get(sig.name)
            if enum is not None:
                dbc_choices = {int(r): str(n) for r, n in (sig.choices or {}).items()}
                ours = {int(m): m.name.lower() for m in enum}
                if dbc_choices != ours:
                    problems.append(f"{swhere}: expected choices {ours}, got {dbc_choices}")
    return problems


@functools.cache
def load_contract() -> Contract:
    """The packaged contract, parsed and compiled once per process.

    Examples
    --------
    >>> c = load_contract()
    >>> c.command.signals
    ('seq', 'tau_en', 'w_vd', 'thr')
    >>> c.feedback.signals
    ('seq', 'w_en', 'tau_vd')
    """
    ref = importlib.resources.files("hil.link.contract").joinpath(_DBC_RESOURCE)
    with importlib.resources.as_file(ref) as path:
        return Contract.from_file(path)
