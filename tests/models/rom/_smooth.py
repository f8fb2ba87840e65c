"""A smooth brake-like 2-D map and seeded samples of it, shared by the ROM tests."""

from __future__ import annotations

import numpy as np

#: (force [N], omega [rad/s]) box of the samples
BOUNDS = np.array([[0.0, 50.0], [0.0, 51.3]])


def smooth(X: np.ndarray) -> np.ndarray:
    """Torque-like map: rises with force, saturates in speed, mildly non-linear."""
    return 0.3 * X[:, 0] * np.tanh(X[:, 1] / 5.0) + 0.01 * X[:, 0] ** 1.5


def smooth_data(seed: int, n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """``n`` uniform points in :data:`BOUNDS` (seeded) and the map's values there."""
    X = np.random.default_rng(seed).uniform(BOUNDS[:, 0], BOUNDS[:, 1], size=(n, 2))
    return X, smooth(X)
