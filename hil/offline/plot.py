"""`hil plot`: a picture of one run (``make demo`` writes results/demo/summary.png with it).

Top: the interface signals (crankshaft speed, engine torque, output-shaft speed, output torque)
against an offline reference when one is given; middle: vehicle speed and the brake torques;
bottom: histograms of the per-exchange delays (round trip, feedback age, compute, lateness) of a
real-time run. One unit per axis, the unit in the label.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hil.host.recording.hdf5 import read_group, read_recording
from hil.host.signals import DELAY_UNITS, SIGNAL_UNITS

#: (signal, title) of the time-series panels, in reading order
PANELS: tuple[tuple[str, str], ...] = (
    ("w_en", "crankshaft speed"), ("tau_en", "engine torque"),
    ("w_vd", "output-shaft speed"), ("tau_vd", "eCVT output torque"),
    ("v", "vehicle speed"), ("F_br", "brake lever force"), ("tau_fw", "front brake torque"),
    ("tau_rw", "rear brake torque"),
)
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

    Returns the PNG path written (``out``, default :func:`default_png`).
    """
    import matplotlib  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    data, attrs = read_recording(run)
    delays = read_group(run, "delays")
    reference = read_recording(against)[0] if against is not None else None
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
    fig.savefig(png, dpi=110)
    plt.close(fig)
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


def plot_comparison(comparisons: Any, out: Path) -> Path:
    """Difference plot of one or more :class:`hil.offline.compare.Comparison`: one panel per
    signal, ``other - reference`` against time, the NRMSE in the legend."""
    import matplotlib  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    comparisons = list(comparisons)
    names = [s.name for s in comparisons[0].signals]
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 2.9 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        for cmp in comparisons:
            err = {s.name: s for s in cmp.signals}[name]
            ax.plot(cmp.t, cmp.difference[name], lw=0.8,
                    label=f"{Path(cmp.other).name} - {Path(cmp.reference).name}: "
                          f"NRMSE {err.nrmse_pct:.3g} %")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_title(f"{name}: other - reference", fontsize=10)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"d{name} [{SIGNAL_UNITS.get(name, '')}]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    fig.suptitle("NRMSE = RMSE(reference, other) / (max - min of the reference) x 100",
                 fontsize=10)
    fig.tight_layout()
    png = Path(out)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return png
