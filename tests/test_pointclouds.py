"""Farthest-point sampling: the in-place implementation chooses exactly what the plain loop chose."""

from __future__ import annotations

import numpy as np
import pytest

from simassembly.errors import SimAssemblyError
from simassembly.pointclouds import farthest_point_indices, farthest_point_sample


def reference_farthest_point_sample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """The original algorithm, kept as the definition: one fresh distance array per chosen point."""
    m = len(points)
    if m <= n:
        extra = rng.choice(m, size=n - m, replace=True)
        return np.concatenate([points, points[extra]])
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


def _clouds(rng: np.random.Generator):
    """(name, points, n): random, subsampled, duplicated, gridded (exact ties), degenerate, too small."""
    yield "random", rng.normal(size=(500, 3)) * 0.05, 64
    yield "subsampled", rng.uniform(-0.1, 0.1, size=(3000, 3)), 32  # > 8 n: the subsample draw
    yield "duplicates", np.repeat(rng.normal(size=(40, 3)), 4, axis=0), 100  # more picks than distinct points
    grid = np.stack(np.meshgrid(*(np.arange(6.0),) * 3, indexing="ij"), -1).reshape(-1, 3) * 0.001
    yield "grid", grid, 150  # equal distances everywhere: ties go to the first index
    yield "one point", np.zeros((30, 3)), 10
    yield "float32", rng.normal(size=(400, 3)).astype(np.float32), 50
    yield "fewer than n", rng.normal(size=(20, 3)), 50
    yield "exactly n", rng.normal(size=(50, 3)), 50


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fps_matches_reference_bit_for_bit(seed):
    for name, pts, n in _clouds(np.random.default_rng(seed)):
        rng_new, rng_ref = np.random.default_rng(100 + seed), np.random.default_rng(100 + seed)
        got, want = farthest_point_sample(pts, n, rng_new), reference_farthest_point_sample(pts, n, rng_ref)
        assert got.dtype == want.dtype and np.array_equal(got, want), name
        assert rng_new.random() == rng_ref.random(), f"{name}: the generator was drawn differently"


def test_fps_indices_are_distinct_and_start_where_told():
    pts = np.random.default_rng(3).normal(size=(200, 3))
    idx = farthest_point_indices(pts, 60, 17)
    assert idx[0] == 17 and len(set(idx.tolist())) == 60


def test_fps_of_nothing_raises():
    with pytest.raises(SimAssemblyError):
        farthest_point_sample(np.zeros((0, 3)), 8, np.random.default_rng(0))
