"""Display names and plot styles of the hybrid models and the recorded signals (the study's
figures and report tables use the same)."""

from __future__ import annotations

from typing import Any

#: display names of the hybrid models (every brake configuration of models.rom.configs)
LABELS: dict[str, str] = {"fom": "FOM (efficient)", "fom-reference": "FOM (1 us reference)",
                          "pce": "PCE", "ffnn": "FFNN", "mixed": "mixed",
                          "narx-pce": "NARX-PCE", "narx-ffnn": "NARX-FFNN",
                          "narx-mixed": "NARX mixed"}
#: plot style of each hybrid model: the static ROMs dashed/dotted, their NARX twins alike in a
#: lighter colour
STYLES: dict[str, dict[str, Any]] = {
    "fom": {"color": "black", "linestyle": "-", "linewidth": 1.8},
    "fom-reference": {"color": "dimgray", "linestyle": "-", "linewidth": 1.0},
    "ffnn": {"color": "tab:blue", "linestyle": "--", "linewidth": 1.4},
    "pce": {"color": "tab:red", "linestyle": ":", "linewidth": 1.8},
    "mixed": {"color": "tab:green", "linestyle": "-.", "linewidth": 1.3},
    "narx-ffnn": {"color": "tab:cyan", "linestyle": "--", "linewidth": 1.4},
    "narx-pce": {"color": "tab:orange", "linestyle": ":", "linewidth": 1.8},
    "narx-mixed": {"color": "tab:olive", "linestyle": "-.", "linewidth": 1.3},
}
#: the ROM configurations in the order the report's tables list them
ROM_ORDER: tuple[str, ...] = ("ffnn", "pce", "mixed", "narx-ffnn", "narx-pce", "narx-mixed")

SIGNAL_LABELS: dict[str, str] = {
    "v": "v", "w_en": r"$\omega_{en}$", "w_vd": r"$\omega_{vd}$", "w_rw": r"$\omega_{rw}$",
    "w_fw": r"$\omega_{fw}$", "tau_en": r"$\tau_{en}$", "tau_vd": r"$\tau_{vd}$",
    "tau_rw": r"$\tau_{rw}$", "tau_fw": r"$\tau_{fw}$",
}
