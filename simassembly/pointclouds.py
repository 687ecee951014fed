"""Point-cloud helpers in numpy only (policies use them without importing the simulator)."""

from __future__ import annotations

import numpy as np

from .errors import SimAssemblyError


def farthest_point_sample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points spread evenly over the cloud (or all of them repeated at random when fewer)."""
    m = len(points)
    if m == 0:
        raise SimAssemblyError("perception: an object is not visible in any camera")
    if m <= n:
        extra = rng.choice(m, size=n - m, replace=True)
        return np.concatenate([points, points[extra]])
    # subsample first: FPS is O(n*m) and the cloud is dense
    if m > 8 * n:
        points = points[rng.choice(m, size=8 * n, replace=False)]
        m = len(points)
    idx = np.empty(n, dtype=int)
    idx[0] = int(rng.integers(m))
    d2 = np.sum((points - points[idx[0]]) ** 2, axis=1)
    for i in range(1, n):
        idx[i] = int(np.argmax(d2))
        d2 = np.minimum(d2, np.sum((points - points[idx[i]]) ** 2, axis=1))
    return points[idx]
