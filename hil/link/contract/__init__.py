"""The CAN contract shared by host and bench: one DBC file and its codec."""

from hil.link.contract.codec import (
    NO_SESSION,
    Check,
    Contract,
    E2EReceiver,
    E2ESender,
    FrameCodec,
    Reason,
    Request,
    SignalLayout,
    State,
    crc8_sae_j1850,
    implied_crc_register,
    load_contract,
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
    "FrameCodec",
    "Reason",
    "Request",
    "SignalLayout",
    "State",
    "crc8_sae_j1850",
    "implied_crc_register",
    "load_contract",
    "new_session_id",
]
