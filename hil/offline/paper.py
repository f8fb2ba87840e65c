"""The source's published values (Tsokanas et al., Tables 3-4 and the timing; docs/study.md):
constants, so every report compares against the same values."""

from __future__ import annotations

#: the source's Table 3: NRMSE [%] of the brake torques, mean over 30 prototypes
SOURCE_TABLE3: dict[str, dict[str, float]] = {
    "ffnn": {"tau_rw": 2.75, "tau_fw": 6.1},
    "pce": {"tau_rw": 2.04, "tau_fw": 6.54},
}


#: the source's Table 4: NRMSE [%] of the coupled responses, mean over 30 prototypes
SOURCE_TABLE4: dict[str, dict[str, float]] = {
    "ffnn": {"w_rw": 1.39, "w_fw": 1.38, "w_en": 0.13, "w_vd": 1.39, "tau_en": 1.43,
             "tau_vd": 0.09, "v": 1.47},
    "pce": {"w_rw": 1.64, "w_fw": 1.63, "w_en": 0.17, "w_vd": 1.64, "tau_en": 1.85,
            "tau_vd": 0.09, "v": 1.74},
    "mixed": {"w_rw": 1.43, "w_fw": 1.42, "w_en": 0.16, "w_vd": 1.43, "tau_en": 1.68,
              "tau_vd": 0.07, "v": 1.51},
}


#: the source's computation time of the 45 s scenario per hybrid model [s] ("~")
SOURCE_COMPUTE_S: dict[str, float] = {"fom": 42.0, "ffnn": 19.0, "pce": 20.0, "mixed": 21.0}


SOURCE_DURATION_S = 45.0


SOURCE_PROTOTYPES = 30


NRMSE_DEFINITION = (
    "NRMSE = RMSE(reference, other) / (max(reference) - min(reference)) x 100 [%], reference = "
    "the FOM run of the same prototype, computed on the common exchange-rate time grid of the "
    "two runs (models.rom.metrics.nrmse_pct), then mean, sample std (ddof=1) and max over the "
    "prototypes.")
