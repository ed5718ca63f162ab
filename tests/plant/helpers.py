"""Helpers shared by the plant tests."""
from __future__ import annotations

import numpy as np


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """Joint angles over the workspace and modal amplitudes of a few cm."""
    g = rng.uniform([-np.pi, -1.2, -1.2], [np.pi, 1.2, 1.2])
    p = rng.uniform(-0.05, 0.05, 2)
    return np.concatenate([g, p])
