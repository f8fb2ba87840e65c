"""`hil plot`: a picture of one run (``make demo`` writes results/demo/summary.png with it).

Top: the interface signals (crankshaft speed, engine torque, output-shaft speed, output torque)
against an offline reference when one is given, its NRMSE in the legend; middle: vehicle speed
and the brake torques; with a reference, a row of differences (run - reference); bottom:
histograms of the per-exchange delays (round trip, feedback age, compute, lateness) of a
real-time run, log counts, the deadline (one exchange period) drawn. The run's verdict
(hil.offline.verdict) heads the figure. One unit per axis, the unit in the label.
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
    fig = summary_figure(run, against=against)  # selects the Agg backend first
    import matplotlib.pyplot as plt  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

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


def summary_figure(run: Path, *, against: Path | None = None) -> Any:
    """The matplotlib figure :func:`plot_run` saves (the caller closes it)."""
    recording = load_recording(run)
    data, attrs = recording.signals, recording.attrs
    delays = recording.groups.get("delays", {})
    reference = load_recording(against, "--against").signals if against is not None else None
    import matplotlib  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    errors = _errors(data, reference)
    n_rows = 2 + (1 if errors else 0) + (1 if delays else 0)
    fig, axes = plt.subplots(n_rows, 4, figsize=(16, 3.4 * n_rows), squeeze=False)
    for ax, (name, title) in zip(axes.flat, PANELS, strict=False):
        _series(ax, name, title, data, reference, errors)
    if errors:
        for ax, name in zip(axes[2], DIFFERENCES, strict=True):
            _difference(ax, name, errors)
    if delays:
        period_us = float(attrs.get("exchange_period_s", 1e-3)) * 1e6
        exchanges = int((attrs.get("delays") or {}).get("exchanges", len(delays.get("t", []))))
        for ax, (name, title) in zip(axes[-1], HISTOGRAMS, strict=True):
            _histogram(ax, name, title, delays, period_us, exchanges)
    fig.suptitle(_title(run, attrs, against), fontsize=11, y=0.995)
    _verdict_box(fig, attrs)
    fig.tight_layout(rect=(0, 0, 1, 0.945 if attrs.get("verdict") else 0.975))
    return fig


#: signals of the difference row (run - reference): the feedback of the bench, the brakes
DIFFERENCES: tuple[str, ...] = ("w_en", "tau_vd", "tau_fw", "tau_rw")
#: what the eCVT torque's periodic swing is, so that it is not read as an instability
TAU_VD_NOTE = ("~4 Hz swing above ~12 m/s: the rear tyre unloads over\n"
               "the road's 3 m waves (docs/models.md), not an instability")
#: delay series whose deadline is one exchange period
DEADLINED = ("rtt_us", "lateness_us")


def _errors(data: dict[str, np.ndarray], reference: dict[str, np.ndarray] | None) -> Any:
    """The comparison of the run with its reference (None without one)."""
    if reference is None:
        return None
    from hil.offline.compare import compare_signals  # noqa: PLC0415  same layer; only with a reference

    names = [n for n, _ in PANELS if n in data and n in reference]
    return compare_signals(reference, data, signals=names, names=("reference", "run"))


def _series(ax: Any, name: str, title: str, data: dict[str, np.ndarray],
            reference: dict[str, np.ndarray] | None, errors: Any = None) -> None:
    if name not in data:
        ax.set_visible(False)
        return
    if reference is not None and name in reference:
        ax.plot(reference["t"], reference[name], color="0.6", lw=2.0, label="reference")
    nrmse = {} if errors is None else errors.nrmse()
    label = f"run, NRMSE {nrmse[name]:.3g} %" if np.isfinite(nrmse.get(name, np.nan)) else "run"
    ax.plot(data["t"], data[name], lw=0.9, label=label)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{name} [{SIGNAL_UNITS.get(name, '')}]")
    ax.grid(alpha=0.3)
    if name == "tau_vd":
        ax.set_title(f"{title}\n{TAU_VD_NOTE}", fontsize=7.5)
    if reference is not None:
        ax.legend(fontsize=8, loc="upper right")


def _difference(ax: Any, name: str, errors: Any) -> None:
    by_name = {s.name: s for s in errors.signals}
    if name not in by_name:
        ax.set_visible(False)
        return
    err = by_name[name]
    ax.plot(errors.t, errors.difference[name], lw=0.7, color="C3")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_title(f"{name}: run - reference, NRMSE {err.nrmse_pct:.3g} %\n"
                 f"max |error| {err.max_error:.3g} {err.unit} at {err.t_max_error:.2f} s",
                 fontsize=9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"d{name} [{SIGNAL_UNITS.get(name, '')}]")
    ax.grid(alpha=0.3)


def _histogram(ax: Any, name: str, title: str, delays: dict[str, np.ndarray],
               period_us: float = 1000.0, exchanges: int = 0) -> None:
    values = delays.get(name, np.empty(0))
    values = values[np.isfinite(values)]
    unit = DELAY_UNITS.get(name, "")
    if values.size == 0:
        ax.text(0.5, 0.5, "no samples", ha="center", va="center", transform=ax.transAxes)
    elif name == "feedback_age":
        ages, counts = np.unique(values.astype(int), return_counts=True)
        ax.bar(ages, counts, width=0.8, log=True)
        ax.axvline(1.0, color="C2", lw=0.8, label="1: the Jacobi scheme's ideal")
        ax.legend(fontsize=8)
    else:
        ax.hist(values, bins=80, log=True)
        p50, p99 = np.percentile(values, [50, 99])
        ax.axvline(p99, color="C3", lw=0.8, label=f"p99 {p99:.0f} {unit}")
        ax.axvline(p50, color="C2", lw=0.8, label=f"p50 {p50:.0f} {unit}")
        if name in DEADLINED:
            ax.axvline(period_us, color="k", lw=1.0, ls="--",
                       label=f"deadline: one period, {period_us:.0f} {unit}")
        ax.legend(fontsize=8)
    ax.set_title(_histogram_title(name, title, values.size, exchanges), fontsize=10)
    ax.set_xlabel(f"{name} [{unit}]")
    ax.set_ylabel("exchanges (log)")


def _histogram_title(name: str, title: str, count: int, exchanges: int) -> str:
    """The sample count; a round trip exists only for a command whose feedback echoed it."""
    if name == "rtt_us" and exchanges and count != exchanges:
        return (f"{title}: {count} of {exchanges} commands answered\n(the others lost or "
                f"overtaken by a\nnewer command before the bench's tick)")
    return f"{title} ({count} exchanges)"


def _figure(value: float) -> str:
    """A criterion's figure as a reader writes it: whole counts whole, others to 3 digits."""
    return f"{value:.0f}" if float(value).is_integer() else f"{value:.3g}"


def _verdict_box(fig: Any, attrs: dict[str, Any]) -> None:
    """The verdict (hil.offline.verdict) under the title, coloured by its status."""
    stored = attrs.get("verdict")
    if not stored:
        return
    from hil.offline.verdict import INVALID, VALID, Verdict  # noqa: PLC0415  same layer; only a judged run

    verdict = Verdict.from_dict(stored)
    colour = {VALID: "#1a7f37", INVALID: "#b42318"}.get(verdict.status, "#9a6700")
    tripped = [f"{c.name} {_figure(c.figure)} {c.unit} ({c.status})" for c in verdict.tripped()]
    more = f", +{len(tripped) - 4} more" if len(tripped) > 4 else ""
    text = f"verdict: {verdict.status}" + (": " + ", ".join(tripped[:4]) + more
                                           if tripped else "")
    fig.text(0.5, 0.962, text, ha="center", va="top", fontsize=8.5, color=colour,
             weight="bold", wrap=True)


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
