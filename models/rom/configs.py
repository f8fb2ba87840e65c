"""The brake configurations a run can use: the one home of their names, below every layer that
checks them (the host's configuration, the offline tools and the CLIs read them from here)."""

from __future__ import annotations

__all__ = ["BRAKE_CONFIGS", "CONFIG_METHODS", "FOM_CONFIGS"]

#: which ROM each brake uses in each hybrid configuration (mixed = FFNN front + PCE rear; narx-*
#: are the dynamic ROMs, narx-mixed = NARX-FFNN front + NARX-PCE rear)
CONFIG_METHODS: dict[str, dict[str, str]] = {
    "pce": {"front": "pce", "rear": "pce"},
    "ffnn": {"front": "ffnn", "rear": "ffnn"},
    "mixed": {"front": "ffnn", "rear": "pce"},
    "narx-pce": {"front": "narx-pce", "rear": "narx-pce"},
    "narx-ffnn": {"front": "narx-ffnn", "rear": "narx-ffnn"},
    "narx-mixed": {"front": "narx-ffnn", "rear": "narx-pce"},
}
#: full-order configurations: the efficient FOM (exact bristles, 50 us hydraulic RK4) and the
#: 1 us all-RK4 reference it is checked against (models.brake)
FOM_CONFIGS: tuple[str, ...] = ("fom", "fom-reference")
#: every brake configuration a run can use, in the order the study reports them
BRAKE_CONFIGS: tuple[str, ...] = (*FOM_CONFIGS, *CONFIG_METHODS)
