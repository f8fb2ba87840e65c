"""Cheap ROM artifacts for the tests of what reads them (verdict, split): degree-1 PCEs of a
linear torque map on the brakes' design boxes, saved with the artifact store."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.offline.roms import artifact_path
from models.brake import FRONT_DESIGN_BOUNDS, REAR_DESIGN_BOUNDS
from models.rom.pce import PolynomialChaos
from models.rom.store import load_rom, save_rom


def save_linear_roms(roms_dir: Path) -> dict[str, Path]:
    """``{brake: artifact path}`` of two linear PCE artifacts (front, rear) in ``roms_dir``."""
    Path(roms_dir).mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    paths = {}
    for brake, bounds, gain in (("front", FRONT_DESIGN_BOUNDS, 0.68),
                                ("rear", REAR_DESIGN_BOUNDS, 0.48)):
        b = np.asarray(bounds)
        X = b[:, 0] + rng.random((20, 2)) * (b[:, 1] - b[:, 0])
        pce = PolynomialChaos(bounds=b, degree=1).fit(X, gain * X[:, 0])
        paths[brake] = save_rom(artifact_path(roms_dir, brake, "pce"), pce, brake=brake,
                                design_hash="linear-test-map", metrics={})
    return paths


def slots_of(paths: dict[str, Path]) -> tuple[tuple[str, np.ndarray], tuple[str, np.ndarray]]:
    return (("rom", load_rom(paths["front"]).packed), ("rom", load_rom(paths["rear"]).packed))
