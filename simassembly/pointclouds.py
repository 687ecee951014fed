"""Point-cloud helpers in numpy only (policies use them without importing the simulator)."""

from __future__ import annotations

import numpy as np

from .errors import SimAssemblyError


def farthest_point_sample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points spread evenly over the cloud (or all of them repeated at random when fewer).

    ``points`` is (M,3) in any length unit; the result is (n,3) in the same unit. Draws from ``rng``:
    the repeats when ``M <= n``; otherwise a subsample of ``8 n`` points when ``M > 8 n`` (FPS is
    O(n M)), then the start index. The greedy choice is :func:`farthest_point_indices`.
    """
    m = len(points)
    if m == 0:
        raise SimAssemblyError("perception: an object is not visible in any camera")
    if m <= n:
        extra = rng.choice(m, size=n - m, replace=True)
        return np.concatenate([points, points[extra]])
    if m > 8 * n:
        points = points[rng.choice(m, size=8 * n, replace=False)]
        m = len(points)
    return points[farthest_point_indices(points, n, int(rng.integers(m)))]


def farthest_point_indices(points: np.ndarray, n: int, start: int) -> np.ndarray:
    """Indices (n,) of greedy farthest-point sampling of ``points`` (M,3), beginning at index ``start``.

    Each next index is the point whose squared distance to the chosen set is largest; ties go to the
    lowest index (``argmax``'s first). Squared distances are summed ``(dx² + dy²) + dz²`` in the points'
    floating dtype (float64 for integers), so the choice is exactly that of the plain per-point loop.
    The work arrays are allocated once and updated in place: one pass over the cloud per index.
    """
    dtype = points.dtype if np.issubdtype(points.dtype, np.floating) else np.float64
    coords = np.ascontiguousarray(np.asarray(points, dtype=dtype).T)  # (3,M): one row per axis
    m = coords.shape[1]
    idx = np.empty(n, dtype=int)
    diff = np.empty_like(coords)
    dist = np.empty(m, dtype=dtype)  # squared distance to the newest index
    min_dist = np.full(m, np.inf, dtype=dtype)  # squared distance to the chosen set
    i = int(start)
    for k in range(n):
        idx[k] = i
        if k == n - 1:
            break
        np.subtract(coords, coords[:, i:i + 1], out=diff)
        np.multiply(diff, diff, out=diff)
        np.add(diff[0], diff[1], out=dist)
        np.add(dist, diff[2], out=dist)
        np.minimum(min_dist, dist, out=min_dist)
        i = int(min_dist.argmax())
    return idx
