"""The verdict of a run as every run command shows it: console lines, the ``verdict`` object of
the ``--json`` summary, and the attribute of the HDF5 recording (hil.offline.verdict)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hil.commands._common import rom_artifacts
from hil.offline.verdict import Verdict, judge_run, stamp_recording


def run_verdict(args: argparse.Namespace, summary: dict[str, Any], signals: dict[str, Any],
                scenario: Any) -> Verdict:
    """Judge a finished run of ``args`` and store the verdict in its ``--out`` recording."""
    verdict = judge_run(summary, signals, scenario, rom_artifacts(args.brakes, args.roms),
                        getattr(args, "verdict", None))
    out = getattr(args, "out", None)
    if out is not None and Path(out).is_file():
        stamp_recording(Path(out), verdict)
    return verdict


def verdict_lines(verdict: Verdict) -> str:
    return "\n".join(verdict.lines())
