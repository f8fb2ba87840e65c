"""The figures the docs show, drawn from the committed results (each stamped with the git
revision it was drawn at and the files it was drawn from): ``python bench/docs_figures.py``.

``docs/figures/rom_convergence.png``: `hil rom convergence` results in
``bench/results/convergence`` (PCE and FFNN, both brakes).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    from hil.host.recording.metadata import git_revision
    from hil.offline.figures import figure_convergence

    results = ROOT / "bench" / "results"
    out = ROOT / "docs" / "figures" / "rom_convergence.png"
    revision = git_revision()
    path, notes = figure_convergence(
        results, out, stamp="bench/results/convergence/*.json; python bench/docs_figures.py")
    for note in notes:
        print(note, file=sys.stderr)
    if path is None:
        return 1
    print(f"written {path.relative_to(ROOT)} (git {revision})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
