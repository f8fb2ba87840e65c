"""The CAN contract shared by host and bench: one DBC file, its codecs, E2E and the CRC.

``crc`` (CRC8 SAE-J1850 and its registers), ``codec`` (a frame's generated encode/decode),
``e2e`` (alive counters, receiver checks, second-sender evidence), ``dbc`` (the database loaded
and validated), ``plausibility`` (value range and rate checks), ``repetition`` (state-changing
events repeated by their sender and believed in agreement).
"""

from hil.link.contract.codec import FrameCodec, SignalLayout
from hil.link.contract.crc import NO_SESSION, crc8_sae_j1850, implied_crc_register
from hil.link.contract.dbc import Contract, Reason, Request, State, load_contract
from hil.link.contract.e2e import (
    Check,
    E2EReceiver,
    E2ESender,
    EvidenceRule,
    SenderEvidence,
    SenderState,
    new_session_id,
)
from hil.link.errors import ContractError

__all__ = [
    "NO_SESSION",
    "Check",
    "Contract",
    "ContractError",
    "E2EReceiver",
    "E2ESender",
    "EvidenceRule",
    "FrameCodec",
    "Reason",
    "Request",
    "SenderEvidence",
    "SenderState",
    "SignalLayout",
    "State",
    "crc8_sae_j1850",
    "implied_crc_register",
    "load_contract",
    "new_session_id",
]
