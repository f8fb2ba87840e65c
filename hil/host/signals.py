"""Names, SI units and descriptions of everything a recording holds.

The kernel's signals, their order and units are :mod:`models.signals`; this module adds what a
recording holds besides (descriptions, the delay series). Every writer (HDF5, MF4, Rerun) and
reader (plot, export, view) takes units and descriptions from here.
"""

from __future__ import annotations

from models.signals import SIGNAL_UNITS as SIGNAL_UNITS  # re-exported, in recording order

#: one line per recorded signal: what it is, where it comes from
SIGNAL_DESCRIPTIONS: dict[str, str] = {
    "t": "simulated time of the exchange (t_k = k T)",
    "v": "vehicle forward speed (body NS)",
    "x": "distance travelled (body NS)",
    "w_en": "crankshaft speed, fed back by the eCVT (PS)",
    "w_vd": "eCVT output-shaft speed, commanded by the host (body NS)",
    "w_rw": "rear wheel speed (body NS)",
    "w_fw": "front wheel speed (body NS)",
    "tau_en": "engine torque, commanded to the eCVT (engine NS)",
    "tau_vd": "eCVT output torque, fed back by the eCVT (PS)",
    "tau_rw": "rear brake torque (brake NS: FOM or ROM)",
    "tau_fw": "front brake torque (brake NS: FOM or ROM)",
    "thr": "throttle opening, 0 closed to 1 open (scenario)",
    "F_br": "brake lever force (scenario)",
}

#: names and units of the per-exchange delay series recorded next to the signals (`delays`)
DELAY_UNITS: dict[str, str] = {"rtt_us": "us", "feedback_age": "periods",
                               "compute_us": "us", "lateness_us": "us"}

#: one line per delay series
DELAY_DESCRIPTIONS: dict[str, str] = {
    "t": "simulated time of the exchange the delays belong to (one row per exchange)",
    "rtt_us": "round trip: command k sent -> its feedback received (NaN: never answered)",
    "feedback_age": "exchanges between the feedback used and the command being computed",
    "compute_us": "host compute time of the exchange (receive, step, send, record)",
    "lateness_us": "wake-up of the exchange after its due time",
}

#: the source's Table 3 (brake torques) and Table 4 (coupled responses) signals
TABLE3_SIGNALS: tuple[str, ...] = ("tau_rw", "tau_fw")
TABLE4_SIGNALS: tuple[str, ...] = ("w_rw", "w_fw", "w_en", "w_vd", "tau_en", "tau_vd", "v")
