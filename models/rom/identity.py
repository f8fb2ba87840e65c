"""Who made a ROM artifact: hashes of the training code, its hyperparameters and its design.

An artifact's identity is derived, never typed: :func:`training_code_hash` hashes the source of
every module that trains, packs or splits for a method, so any change to a trainer changes the
identity of the artifacts it makes (and an artifact made by other code is refused on load).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
from typing import Any

_COMMON = ("models.rom.box", "models.rom.floor", "models.rom.metrics", "models.rom.validation")
_STATIC = ("models.rom.builder", "models.rom.design", "models.rom.evaluator", "models.rom.pce")
_NARX = ("models.rom.dynamic_design", "models.rom.evaluator", "models.rom.narx",
         "models.rom.narx_common", "models.rom.narx_evaluator", "models.rom.pce")
#: method -> the modules whose source defines how its artifacts are trained and packed
TRAINING_MODULES: dict[str, tuple[str, ...]] = {
    "pce": (*_COMMON, *_STATIC),
    "ffnn": (*_COMMON, *_STATIC, "models.rom.ffnn"),
    "narx-pce": (*_COMMON, *_NARX),
    "narx-ffnn": (*_COMMON, *_NARX),
}


def _source(module: str) -> bytes:
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ValueError(f"training module '{module}' not found")
    with open(spec.origin, "rb") as fh:
        return fh.read()


def training_code_hash(method: str) -> str:
    """sha256 (hex) of the source of :data:`TRAINING_MODULES` ``[method]``, module by module."""
    if method not in TRAINING_MODULES:
        raise ValueError(f"unknown ROM method '{method}'; expected one of "
                         f"{sorted(TRAINING_MODULES)}") from None
    digest = hashlib.sha256()
    for module in sorted(TRAINING_MODULES[method]):
        digest.update(module.encode("utf-8") + b"\0")
        digest.update(hashlib.sha256(_source(module)).digest())
    return digest.hexdigest()


def params_hash(params: dict[str, Any]) -> str:
    """sha256 (hex) of the canonical JSON of an estimator's hyperparameters."""
    blob = json.dumps(params, sort_keys=True, separators=(",", ":"), allow_nan=True,
                      default=repr)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def artifact_identity(method: str, params: dict[str, Any], design_hash: str) -> dict[str, str]:
    """``code_sha256``, ``params_sha256``, ``design_hash`` and their combined ``sha256``."""
    parts = {"code_sha256": training_code_hash(method), "params_sha256": params_hash(params),
             "design_hash": str(design_hash)}
    combined = hashlib.sha256(json.dumps(parts, sort_keys=True).encode("utf-8")).hexdigest()
    return {**parts, "sha256": combined}
