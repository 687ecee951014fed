"""Pose metrics: zero at the truth, blind to symmetric equivalents, exact on known errors."""

import math

import numpy as np

from simassembly.eval.metrics import aligned_truth, pose_errors
from simassembly.geometry import Symmetry, invert_pose, make_pose, random_rotation, rot_x, rot_z


def _setup(rng, n=5):
    clouds = rng.normal(size=(n, 200, 3)) * 0.05 + rng.normal(size=(n, 1, 3))
    M = np.array([invert_pose(make_pose(random_rotation(rng), rng.normal(size=3))) for _ in range(n)])
    return clouds, M


def test_zero_at_truth():
    rng = np.random.default_rng(0)
    clouds, M = _setup(rng)
    e = pose_errors(M, M, clouds, [Symmetry()] * len(M))
    for arr in (e.rmse_r_deg, e.rmse_t, e.mae_t, e.geodesic_deg, e.chamfer):
        assert np.allclose(arr, 0.0, atol=1e-6)


def test_symmetric_equivalent_costs_nothing():
    rng = np.random.default_rng(1)
    clouds, M = _setup(rng)
    sym = Symmetry.from_annotation({"rotation": {"z": 0}})
    M_equiv = np.array([rot_pose @ m for m, rot_pose in zip(M, [make_pose(rot_z(a)) for a in rng.uniform(0, 6, len(M))], strict=True)])
    e = pose_errors(M_equiv, M, clouds, [sym] * len(M))
    assert np.all(e.geodesic_deg < 1e-5) and np.all(e.rmse_r_deg < 1e-4)
    assert np.allclose(aligned_truth(M_equiv[0], M[0], sym), M_equiv[0], atol=1e-9)
    # without the symmetry the same prediction is wrong
    assert np.all(pose_errors(M_equiv, M, clouds, [Symmetry()] * len(M)).geodesic_deg > 1e-3)


def test_known_errors():
    rng = np.random.default_rng(2)
    clouds, M = _setup(rng, 1)
    shift = make_pose(translation=[0.03, 0.0, 0.04])
    e = pose_errors(shift @ M, M, clouds, [Symmetry()])
    assert math.isclose(e.rmse_t[0], math.sqrt((0.03**2 + 0.04**2) / 3), rel_tol=1e-9)
    assert math.isclose(e.mae_t[0], 0.07 / 3, rel_tol=1e-9)
    assert e.rmse_r_deg[0] < 1e-9 and e.chamfer[0] > 0
    # a rotation about the centroid in the canonical frame: geodesic equals its angle
    c = M[0][:3, :3] @ clouds[0].mean(0) + M[0][:3, 3]
    R = rot_x(math.radians(20))
    turn = make_pose(R, c - R @ c)
    e = pose_errors(turn @ M, M, clouds, [Symmetry()])
    assert math.isclose(e.geodesic_deg[0], 20.0, rel_tol=1e-9) and e.rmse_t[0] < 1e-9
