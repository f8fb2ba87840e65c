"""Names and SI units of the recorded interface signals (the HDF5 and Rerun layout)."""

from __future__ import annotations

#: unit of every recorded signal, in recording order (models.hybrid.SIGNALS)
SIGNAL_UNITS: dict[str, str] = {
    "t": "s",
    "v": "m/s",
    "x": "m",
    "w_en": "rad/s",
    "w_vd": "rad/s",
    "w_rw": "rad/s",
    "w_fw": "rad/s",
    "tau_en": "N m",
    "tau_vd": "N m",
    "tau_rw": "N m",
    "tau_fw": "N m",
    "thr": "1",
    "F_br": "N",
}

#: the source's Table 3 (brake torques) and Table 4 (coupled responses) signals
TABLE3_SIGNALS: tuple[str, ...] = ("tau_rw", "tau_fw")
TABLE4_SIGNALS: tuple[str, ...] = ("w_rw", "w_fw", "w_en", "w_vd", "tau_en", "tau_vd", "v")
