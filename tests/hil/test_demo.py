"""`hil demo`'s configuration: its run.h5 carries the provenance of the ROMs it used."""

from __future__ import annotations

from hil.commands.demo import DEMO_BRAKES, demo_config
from hil.offline.roms import CONFIG_METHODS, artifact_path


def test_the_demo_records_its_rom_artifacts(tmp_path) -> None:
    """Before, the demo's HostConfig had no rom_artifacts: run.h5 had no rom_*_path/sha256."""
    config = demo_config(tmp_path / "demo", 45.0, tmp_path / "roms")
    assert config.rom_artifacts == {
        brake: artifact_path(tmp_path / "roms", brake, method)
        for brake, method in CONFIG_METHODS[DEMO_BRAKES].items()}
    assert set(config.rom_artifacts) == {"front", "rear"}
