"""The CAN contract shared by host and bench: one DBC file and its codec."""

from hil.link.contract.codec import (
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
    load_contract,
)
from hil.link.errors import ContractError

__all__ = [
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
    "load_contract",
]
