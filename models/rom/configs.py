"""The brake configurations a run can use: the one home of their names, below every layer that
checks them (the host's configuration, the offline tools and the CLIs read them from here)."""

from __future__ import annotations

__all__ = ["BRAKES", "BRAKE_CONFIGS", "CONFIG_METHODS", "FOM_CONFIGS", "METHODS", "NARX_METHODS"]

#: the brake substructures a ROM can replace
BRAKES: tuple[str, ...] = ("front", "rear")
#: ROM method name -> (module, estimator class), imported lazily where an artifact is rebuilt
METHODS: dict[str, tuple[str, str]] = {
    "pce": ("models.rom.pce", "PolynomialChaos"),
    "ffnn": ("models.rom.ffnn", "BayesianFFNN"),
    "narx-pce": ("models.rom.narx", "NarxPCE"),
    "narx-ffnn": ("models.rom.narx", "NarxFFNN"),
}
#: the dynamic methods (a state per brake, models.rom.narx_evaluator)
NARX_METHODS: tuple[str, ...] = ("narx-pce", "narx-ffnn")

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
