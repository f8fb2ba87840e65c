"""Facts about the machine and the software a study ran on (the report's reproducibility
section)."""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version
from typing import Any

#: the packages whose versions a report states
PACKAGES = ("rths-motorcycle", "numpy", "scipy", "numba", "h5py", "matplotlib", "dask",
            "distributed", "torch", "chaospy", "scikit-learn", "tqdm", "psutil")


def package_versions() -> dict[str, str]:
    """Installed versions of the packages a study depends on."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def machine_info() -> dict[str, Any]:
    """Platform, CPU model and count, memory."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info: dict[str, Any] = {"platform": platform.platform(), "python": platform.python_version(),
                            "node": platform.node(), "cpu": cpu, "cpu_count": os.cpu_count()}
    try:
        import psutil  # noqa: PLC0415  optional: host info degrades gracefully without it

        info["memory_gb"] = round(psutil.virtual_memory().total / 2**30, 1)
        info["cpu_count_physical"] = psutil.cpu_count(logical=False)
    except ImportError:
        pass
    return info
