"""The signals a hybrid run records: names in column order and SI units, the one home of both.

The kernels (models.hybrid) write rows in this order; every recorder and reader (hil.host.signals
adds the descriptions) takes the names and units from here.
"""

from __future__ import annotations

#: SI unit of every recorded signal, in column order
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
#: recorded signals, in column order
SIGNALS: tuple[str, ...] = tuple(SIGNAL_UNITS)
#: column of each signal
(S_T, S_V, S_X, S_W_EN, S_W_VD, S_W_RW, S_W_FW, S_TAU_EN, S_TAU_VD, S_TAU_RW, S_TAU_FW, S_THR,
 S_F_BR) = range(len(SIGNALS))
N_SIGNALS = len(SIGNALS)
