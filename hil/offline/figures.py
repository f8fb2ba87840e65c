"""The study's figures (PNG): FOM histories, mean brake torques and coupled responses with a
zoomed braking detail, ROM surfaces, Sobol' indices and ROM convergence.

Drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas (no pyplot state, no
display); matplotlib is imported only when a figure is drawn.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.host.recording.metadata import git_revision
from hil.host.signals import SIGNAL_UNITS
from hil.offline.labels import LABELS, ROM_ORDER, SIGNAL_LABELS, STYLES
from hil.offline.roms import BRAKES, CONFIG_METHODS, METHODS
from models.rom.layout import (
    artifact_path,
    cached_design_points,
    convergence_dir,
    convergence_path,
    designs_dir,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from hil.offline.study import StudyResult
    from models._typing import FloatArray

#: the braking ramp-plateau-release window of the paper scenario [s]
BRAKING_WINDOW_S = (20.0, 37.0)


def _unit(signal: str) -> str:
    return SIGNAL_UNITS.get(signal, "")


def _figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it
    from matplotlib.figure import Figure  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path, stamp: str = "") -> Path:
    """Write the figure with a line under it naming the git revision it was drawn at (and
    ``stamp``: what it was drawn from), so that a figure in a document can be traced."""
    revision = git_revision()
    line = "; ".join(part for part in (f"git {revision}" if revision else "", stamp) if part)
    if line:  # in a strip the constrained layout leaves free at the bottom
        fig.get_layout_engine().set(rect=(0.0, 0.03, 1.0, 0.97))
        fig.text(0.01, 0.005, line, fontsize=6, color="0.4")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def _zoom_window(t: FloatArray) -> tuple[float, float]:
    """A detail of the braking window (or, for short runs, of the last tenth of the run)."""
    t_end = float(t[-1]) if t.size else 0.0
    lo, _hi = BRAKING_WINDOW_S
    if t_end >= lo + 8.0:  # the plateau is reached: zoom on 2 s of it
        return lo + 6.0, lo + 8.0
    return max(0.0, 0.9 * t_end), t_end


def _thin(t: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Every k-th sample so a full history draws with <= ~4000 points (zooms stay full rate)."""
    k = max(1, t.size // 4000)
    return t[::k], y[::k]


def _zoom(ax: Axes, zoom: Axes, t: FloatArray, curves: dict[str, FloatArray]) -> None:
    """Draw the braking detail of ``curves`` in ``zoom`` and mark its window on ``ax``."""
    from matplotlib.ticker import MaxNLocator  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it

    t0, t1 = _zoom_window(t)
    sel = (t >= t0) & (t <= t1)
    if sel.sum() < 2:
        zoom.set_visible(False)
        return
    values = []
    for config, y in curves.items():
        zoom.plot(t[sel], y[sel], **STYLES.get(config, {}))
        values.append(y[sel])
    v = np.concatenate(values)
    pad = 0.08 * (float(v.max() - v.min()) or max(abs(float(v.max())), 1e-9))
    zoom.set_xlim(t0, t1)
    zoom.set_ylim(float(v.min()) - pad, float(v.max()) + pad)
    zoom.tick_params(labelsize=7)
    zoom.xaxis.set_major_locator(MaxNLocator(4))
    zoom.grid(alpha=0.3)
    zoom.set_title(f"zoom {t0:g}-{t1:g} s", fontsize=8)
    for spine in zoom.spines.values():
        spine.set_edgecolor("tab:orange")
    ax.axvspan(t0, t1, color="tab:orange", alpha=0.15, linewidth=0)


def _rows_with_zoom(fig: Figure, n: int) -> tuple[list[Axes], list[Axes]]:
    """``n`` rows of (full history, zoomed detail) axes sharing the time axis per column."""
    axes = np.atleast_2d(fig.subplots(n, 2, width_ratios=(3.0, 1.25), squeeze=False))
    main, zoom = list(axes[:, 0]), list(axes[:, 1])
    for ax in main[1:]:
        ax.sharex(main[0])
    for ax in zoom[1:]:
        ax.sharex(zoom[0])
    for ax in main[:-1] + zoom[:-1]:
        ax.tick_params(labelbottom=False)
    main[-1].set_xlabel("t [s]")
    zoom[-1].set_xlabel("t [s]")
    return main, zoom


def figure_fom_histories(result: StudyResult, path: Path) -> Path | None:
    """Source Fig. 4: FOM tau_fw and v of every prototype, and their mean."""
    t = result.t
    hist = result.fom_histories
    if t.size == 0 or hist["v"].size == 0:
        return None
    fig = _figure(8.0, 5.6)
    axes = fig.subplots(2, 1, sharex=True)
    n = hist["v"].shape[0]
    for ax, signal in zip(axes, ("tau_fw", "v"), strict=True):
        for row in hist[signal]:
            ax.plot(*_thin(t, row), color="0.6", linewidth=0.6, alpha=0.7)
        ax.plot(*_thin(t, hist[signal].mean(axis=0)), color="black", linewidth=2.0)
        ax.plot([], [], color="0.6", linewidth=0.8, label=f"prototypes (n = {n})")
        ax.plot([], [], color="black", linewidth=2.0, label="mean")
        ax.set_ylabel(f"{SIGNAL_LABELS[signal]} [{_unit(signal)}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("FOM hybrid model: front brake torque and speed over all prototypes "
                 "(cf. source Fig. 4)", fontsize=10)
    return _save(fig, path)


def figure_brake_torques(result: StudyResult, path: Path) -> Path | None:
    """Source Fig. 5: mean brake torques of the FOM and the single-method ROM hybrid models
    (FFNN, PCE and their NARX twins; the mixed ones repeat them brake by brake)."""
    configs = [c for c in ("fom", "ffnn", "pce", "narx-ffnn", "narx-pce") if c in result.means]
    if not configs:
        return None
    t = result.t
    fig = _figure(10.0, 5.8)
    main, zoom = _rows_with_zoom(fig, 2)
    for ax, zax, signal in zip(main, zoom, ("tau_rw", "tau_fw"), strict=True):
        curves = {c: result.means[c][signal] for c in configs}
        for c, y in curves.items():
            ax.plot(*_thin(t, y), label=f"{LABELS[c]} (n = {result.counts[c]})", **STYLES[c])
        ax.set_ylabel(f"mean {SIGNAL_LABELS[signal]} [{_unit(signal)}]")
        ax.grid(alpha=0.3)
        _zoom(ax, zax, t, curves)
    main[0].legend(loc="upper left", fontsize=8)
    fig.suptitle("Mean brake torques, FOM vs FFNN vs PCE brakes (cf. source Fig. 5)",
                 fontsize=10)
    return _save(fig, path)


def figure_responses(result: StudyResult, signals: tuple[str, ...], path: Path, title: str
                     ) -> Path | None:
    """Source Figs. 6-7: mean coupled responses of all hybrid models, zoomed braking detail."""
    configs = [c for c in ("fom", *ROM_ORDER) if c in result.means]
    if not configs:
        return None
    t = result.t
    fig = _figure(10.0, 2.35 * len(signals) + 0.9)
    main, zoom = _rows_with_zoom(fig, len(signals))
    for ax, zax, signal in zip(main, zoom, signals, strict=True):
        curves = {c: result.means[c][signal] for c in configs}
        for c, y in curves.items():
            ax.plot(*_thin(t, y), label=LABELS[c], **STYLES[c])
        ax.set_ylabel(f"mean {SIGNAL_LABELS[signal]}\n[{_unit(signal)}]")
        ax.grid(alpha=0.3)
        _zoom(ax, zax, t, curves)
    handles, labels = main[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(configs), fontsize=9)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _load_artifacts(roms_dir: Path, used: set[tuple[str, str]] | None = None
                    ) -> tuple[dict[tuple[str, str], Any], list[str]]:
    """Load the (brake, method) ROM artifacts the study used (all when ``used`` is None) that
    exist; notes say what is missing. An artifact the run did not use is never drawn."""

    notes: list[str] = []
    try:
        from models.rom.store import load_rom  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    except ImportError as err:
        return {}, [f"ROM artifacts not loaded: models.rom.store unavailable ({err})"]
    found = {}
    for brake in BRAKES:
        for method in METHODS:
            if used is not None and (brake, method) not in used:
                continue
            path = artifact_path(roms_dir, brake, method)
            if not path.exists():
                notes.append(f"missing ROM artifact {path}")
                continue
            try:
                found[brake, method] = load_rom(path)
            except Exception as err:  # report, do not fail the whole report
                notes.append(f"cannot load {path}: {type(err).__name__}: {err}")
    return found, notes


def _design_points(artifact: Any, roms_dir: Path) -> tuple[FloatArray, FloatArray] | None:
    """(X, y) of the design an artifact was fitted on, read from the design cache only
    (:func:`models.rom.layout.cached_design_points`): the report never re-evaluates a design."""
    meta = getattr(artifact, "metadata", {}) or {}
    digest = meta.get("design_hash")
    if not digest:
        return None
    return cached_design_points(roms_dir, digest)


def figure_rom_surfaces(roms_dir: Path, path: Path, used: set[tuple[str, str]] | None = None
                        ) -> tuple[Path | None, list[str]]:
    """Design points and fitted PCE / FFNN surfaces of each brake (torque over force, speed)."""
    artifacts, notes = _load_artifacts(roms_dir, used)
    if not artifacts:
        return None, [*notes, "ROM surface figure skipped: no ROM artifact"]
    keys = sorted(artifacts, key=lambda k: (k[0], k[1]))
    fig = _figure(5.0 * min(len(keys), 2), 4.4 * math.ceil(len(keys) / 2))
    ncols = min(len(keys), 2)
    nrows = math.ceil(len(keys) / ncols)
    for j, (brake, method) in enumerate(keys):
        art = artifacts[brake, method]
        est = art.estimator
        bounds = np.asarray(est.bounds_, dtype=np.float64)
        f = np.linspace(bounds[0, 0], bounds[0, 1], 40)
        w = np.linspace(bounds[1, 0], bounds[1, 1], 40)
        ff, ww = np.meshgrid(f, w)
        tau = np.asarray(est.predict(np.column_stack([ff.ravel(), ww.ravel()]))).reshape(ff.shape)
        ax = fig.add_subplot(nrows, ncols, j + 1, projection="3d")
        ax.plot_surface(ff, ww, tau, cmap="viridis", alpha=0.65, linewidth=0)
        points = _design_points(art, roms_dir)
        if points is not None:
            X, y = points
            ax.scatter(X[:, 0], X[:, 1], y, color="black", s=6, label="design points")
            ax.legend(loc="upper left", fontsize=7)
        else:
            notes.append(f"{brake} {method}: design points not shown (no design cache in "
                         f"{designs_dir(roms_dir)})")
        ax.set_xlabel("F_br [N]", fontsize=8)
        ax.set_ylabel(r"$\omega$ [rad/s]", fontsize=8)
        ax.set_zlabel(r"$\tau$ [N m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(f"{brake} brake, {LABELS[method]}", fontsize=9)
    fig.suptitle("Brake ROMs: experimental design and fitted surfaces", fontsize=10)
    return _save(fig, path), notes


def figure_convergence(roms_dir: Path, path: Path, stamp: str = ""
                       ) -> tuple[Path | None, list[str]]:
    """Test NRMSE against the design size per brake and method (`hil rom convergence` JSONs);
    ``stamp``: a line under the figure (where it came from)."""
    import matplotlib.ticker  # noqa: PLC0415  matplotlib 0.8 s, only plotting needs it


    found = {(b, m): json.loads(convergence_path(roms_dir, b, m).read_text(encoding="utf-8"))
             for b in BRAKES for m in METHODS if convergence_path(roms_dir, b, m).is_file()}
    if not found:
        return None, [f"convergence figure skipped: no `hil rom convergence` result under "
                      f"{convergence_dir(roms_dir)}"]
    fig = _figure(8.4, 3.6)
    axes = np.atleast_1d(fig.subplots(1, len(BRAKES), sharey=True))
    for ax, brake in zip(axes, BRAKES, strict=True):
        for k, method in enumerate(METHODS):
            colour = f"C{k}"
            doc = found.get((brake, method))
            if doc is None:
                continue
            recs = doc["records"]
            ax.scatter([r["points"] for r in recs], [r["test_nrmse_pct"] for r in recs],
                       s=12, color=colour, alpha=0.5)
            med = doc["median_test_nrmse_pct"]
            ax.plot([int(n) for n in med], list(med.values()), "o-", color=colour,
                    label=f"{method.upper()} median of {len({r['seed'] for r in recs})} seeds")
        ax.set_xscale("log")
        ax.set_yscale("log")
        sizes = sorted({r["points"] for d in found.values() for r in d["records"]})
        ax.set_xticks(sizes, [str(n) for n in sizes], minor=False)
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xlabel("design points")
        ax.set_title(f"{brake} brake", fontsize=9)
        ax.grid(alpha=0.3, which="both")
        if ax.get_legend_handles_labels()[0]:  # a brake without any result has no legend
            ax.legend(fontsize=7)
    axes[0].set_ylabel(f"test NRMSE [%] ({next(iter(found.values()))['test_points']} points)")
    fig.suptitle("ROM convergence in the design size (independent test design)", fontsize=10)
    return _save(fig, path, stamp), []


def figure_sobol(roms_dir: Path, path: Path, used: set[tuple[str, str]] | None = None
                 ) -> tuple[Path | None, list[str], dict[str, Any]]:
    """First-order and total Sobol' indices of each brake's PCE."""
    artifacts, notes = _load_artifacts(roms_dir, used)
    pces = {b: a for (b, m), a in artifacts.items() if m == "pce"}
    if not pces:
        return None, [n for n in notes if "pce" in n] + ["Sobol' figure skipped: no PCE "
                                                          "artifact"], {}
    fig = _figure(4.2 * len(pces), 3.6)
    axes = np.atleast_1d(fig.subplots(1, len(pces), sharey=True))
    table: dict[str, Any] = {}
    for ax, (brake, art) in zip(axes, sorted(pces.items()), strict=True):
        est = art.estimator
        names = list((getattr(art, "metadata", {}) or {}).get("input_names", ["F_br", "omega"]))
        first = np.asarray(est.sobol_first_, dtype=np.float64)
        total = np.asarray(est.sobol_total_, dtype=np.float64)
        x = np.arange(len(names))
        ax.bar(x - 0.18, first, width=0.36, label="first order", color="tab:blue")
        ax.bar(x + 0.18, total, width=0.36, label="total", color="tab:orange")
        for xi, (a, b) in enumerate(zip(first, total, strict=True)):
            ax.text(xi - 0.18, a + 0.01, f"{a:.3f}", ha="center", fontsize=7)
            ax.text(xi + 0.18, b + 0.01, f"{b:.3f}", ha="center", fontsize=7)
        ax.set_xticks(x, names)
        ax.set_ylim(0.0, 1.1)
        ax.set_title(f"{brake} brake PCE", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
        table[brake] = {"inputs": names, "first": first.tolist(), "total": total.tolist()}
    axes[0].set_ylabel("Sobol' index")
    axes[0].legend(fontsize=8)
    fig.suptitle("PCE Sobol' indices of the brake torque", fontsize=10)
    return _save(fig, path), notes, table


def draw_figures(result: StudyResult, out_dir: Path
                 ) -> tuple[dict[str, Path | None], list[str], Any]:
    """Draw every figure under ``out_dir/figures``: (figures, notes, Sobol' indices)."""
    fig_dir = out_dir / "figures"
    cfg = result.config
    figures: dict[str, Path | None] = {}
    notes: list[str] = []
    figures["fom_histories"] = figure_fom_histories(result, fig_dir / "fig4_fom_histories.png")
    figures["brake_torques"] = figure_brake_torques(result, fig_dir / "fig5_brake_torques.png")
    figures["speeds"] = figure_responses(
        result, ("w_rw", "w_fw", "w_en", "w_vd"), fig_dir / "fig6_speeds.png",
        "Mean coupled responses: speeds of the four hybrid models (cf. source Fig. 6)")
    figures["torques_v"] = figure_responses(
        result, ("tau_en", "tau_vd", "v"), fig_dir / "fig7_torques_v.png",
        "Mean coupled responses: torques and speed of the four hybrid models (cf. source Fig. 7)")

    used = {(b, CONFIG_METHODS[c][b]) for c in cfg.configs if c in CONFIG_METHODS for b in BRAKES}
    figures["rom_surfaces"], n1 = figure_rom_surfaces(cfg.roms_dir, fig_dir / "rom_surfaces.png",
                                                      used)
    figures["sobol"], n2, sobol = figure_sobol(cfg.roms_dir, fig_dir / "sobol.png", used)
    figures["rom_convergence"], n3 = figure_convergence(cfg.roms_dir,
                                                        fig_dir / "rom_convergence.png")
    notes += sorted(set(n1 + n2 + n3))
    for name, p in figures.items():
        if p is None and name not in ("rom_surfaces", "sobol", "rom_convergence"):
            notes.append(f"figure {name} skipped: no complete run to draw")

    return figures, notes, sobol
