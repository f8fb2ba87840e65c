"""`hil plot`: a picture of one run (``make demo`` writes results/demo/summary.png with it).

Top: the interface signals (crankshaft speed, engine torque, output-shaft speed, output torque)
against an offline reference when one is given; middle: vehicle speed and the brake torques;
bottom: histograms of the per-exchange delays (round trip, feedback age, compute, lateness) of a
real-time run. One unit per axis, the unit in the label.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from hil.host.signals import DELAY_UNITS, SIGNAL_UNITS
from hil.offline.recordings import load_recording

#: (signal, title) of the time-series panels, in reading order
PANELS: tuple[tuple[str, str], ...] = (
    ("w_en", "crankshaft speed"), ("tau_en", "engine torque"),
    ("w_vd", "output-shaft speed"), ("tau_vd", "eCVT output torque"),
    ("v", "vehicle speed"), ("F_br", "brake lever force"), ("tau_fw", "front brake torque"),
    ("tau_rw", "rear brake torque"),
)
#: picture formats `hil plot --out` writes (matplotlib's by suffix; the default is PNG)
FIGURE_SUFFIXES: tuple[str, ...] = (".png", ".pdf", ".svg")
#: (delay series, title) of the histogram panels
HISTOGRAMS: tuple[tuple[str, str], ...] = (
    ("rtt_us", "round trip"), ("feedback_age", "feedback age"),
    ("compute_us", "compute"), ("lateness_us", "lateness"),
)


def default_png(run: Path) -> Path:
    """RUN.png beside RUN.h5."""
    return Path(run).with_suffix(".png")


def plot_run(run: Path, *, against: Path | None = None, out: Path | None = None) -> Path:
    """Draw the run summary of the recording ``run`` (optionally against ``against``).

    Returns the PNG path written (``out``, default :func:`default_png`). A file that is not
    a recording (:func:`hil.offline.recordings.load_recording`) is a ConfigError naming it
    (field ``run`` or ``--against``), raised before anything is drawn.
    """
    recording = load_recording(run)
    data, attrs = recording.signals, recording.attrs
    delays = recording.groups.get("delays", {})
    reference = load_recording(against, "--against").signals if against is not None else None
    import matplotlib  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    n_rows = 2 + (1 if delays else 0)
    fig, axes = plt.subplots(n_rows, 4, figsize=(16, 3.4 * n_rows), squeeze=False)
    for ax, (name, title) in zip(axes.flat, PANELS, strict=False):
        _series(ax, name, title, data, reference)
    if delays:
        for ax, (name, title) in zip(axes[2], HISTOGRAMS, strict=True):
            _histogram(ax, name, title, delays)
    fig.suptitle(_title(run, attrs, against), fontsize=11)
    fig.tight_layout()
    png = Path(out) if out is not None else default_png(run)
    png.parent.mkdir(parents=True, exist_ok=True)
    partial = png.with_name(f".{png.name}.partial")  # the picture appears whole or not at all
    try:
        fig.savefig(partial, dpi=110, format=png.suffix.lstrip(".").lower() or "png")
        os.replace(partial, png)
    finally:
        plt.close(fig)
        partial.unlink(missing_ok=True)
    return png


def _series(ax: Any, name: str, title: str, data: dict[str, np.ndarray],
            reference: dict[str, np.ndarray] | None) -> None:
    if name not in data:
        ax.set_visible(False)
        return
    if reference is not None and name in reference:
        ax.plot(reference["t"], reference[name], color="0.6", lw=2.0, label="reference")
    ax.plot(data["t"], data[name], lw=0.9, label="run")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{name} [{SIGNAL_UNITS.get(name, '')}]")
    ax.grid(alpha=0.3)
    if reference is not None:
        ax.legend(fontsize=8)


def _histogram(ax: Any, name: str, title: str, delays: dict[str, np.ndarray]) -> None:
    values = delays.get(name, np.empty(0))
    values = values[np.isfinite(values)]
    unit = DELAY_UNITS.get(name, "")
    if values.size == 0:
        ax.text(0.5, 0.5, "no samples", ha="center", va="center", transform=ax.transAxes)
    elif name == "feedback_age":
        ages, counts = np.unique(values.astype(int), return_counts=True)
        ax.bar(ages, counts, width=0.8)
    else:
        ax.hist(values, bins=80, log=True)
        p50, p99 = np.percentile(values, [50, 99])
        ax.axvline(p99, color="C3", lw=0.8, label=f"p99 {p99:.0f} {unit}")
        ax.axvline(p50, color="C2", lw=0.8, label=f"p50 {p50:.0f} {unit}")
        ax.legend(fontsize=8)
    ax.set_title(f"{title} ({values.size} exchanges)", fontsize=10)
    ax.set_xlabel(f"{name} [{unit}]")
    ax.set_ylabel("exchanges")


def _title(run: Path, attrs: dict[str, Any], against: Path | None) -> str:
    state = "complete" if attrs.get("complete") else \
        f"INCOMPLETE: {attrs.get('incomplete_reason', '')[:90]}"
    vs = f" against {Path(against).name}" if against is not None else ""
    return (f"{Path(run).name}{vs}: {attrs.get('source', '')}, brakes {attrs.get('brakes', '?')}, "
            f"prototype {attrs.get('prototype_label', '?')}, {state}")
