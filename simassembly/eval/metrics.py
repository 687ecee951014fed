"""Pose metrics as the 2BY2 / SE(3)-Assembly anchors compute them (docs/guides/training.md, "The network"), symmetry-aware.

A prediction and its ground truth are each ``M = T_canonical_observed`` (4x4).
Errors are taken where the network works, at the observed cloud's centroid
``c``: rotation ``R = M[:3,:3]`` and translation ``t = M @ c`` (the canonical
position of the centroid), so a world offset does not leak into them.

Symmetry: ``M`` and ``S^T M`` describe the same placement when ``S`` is a
symmetry of the object (body convention ``T_world_obj @ S``), so the ground
truth is first aligned to the prediction over the object's symmetry group.

* RMSE(R) [deg]: Euler 'XYZ' angles of prediction and aligned truth, each
  difference wrapped to [0, 180], per-sample sqrt(mean of squares), then the
  mean over samples;
* RMSE(T) [m]: per-sample sqrt(mean over xyz of squared differences), mean over
  samples; MAE(T) [m]: mean absolute difference (what the released code prints);
* geodesic [deg]: symmetry-aware angle between the rotations (median reported);
* Chamfer distance [m^2]: the observed cloud moved by the prediction vs by the
  truth, mean squared nearest distance both ways, summed.

And one robot-run metric: :func:`success_interval`, the two-sided 95% Clopper-Pearson interval of a
success rate (the HTML report's error bars).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import Symmetry, matrix_to_euler_xyz, transform_points


@dataclass(frozen=True)
class PoseErrors:
    """Per-sample errors of one object: arrays over samples."""

    rmse_r_deg: np.ndarray
    rmse_t: np.ndarray
    mae_t: np.ndarray
    geodesic_deg: np.ndarray
    chamfer: np.ndarray


def aligned_truth(M_pred: np.ndarray, M_true: np.ndarray, symmetry: Symmetry) -> np.ndarray:
    """``S^T @ M_true`` for the symmetry S that brings the truth closest to the prediction."""
    R_body = symmetry.align(M_pred[:3, :3].T, M_true[:3, :3].T)  # = R_true_body @ S
    S = M_true[:3, :3] @ R_body  # R_true_body^T @ R_true_body @ S
    out = M_true.copy()
    out[:3, :] = S.T @ M_true[:3, :]
    return out


def _wrapped_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.abs(np.degrees(a - b)) % 360.0
    return np.minimum(d, 360.0 - d)


def chamfer_distance(p: np.ndarray, q: np.ndarray) -> float:
    """mean squared nearest distance p->q plus q->p [m^2]."""
    d1, _ = cKDTree(q).query(p)
    d2, _ = cKDTree(p).query(q)
    return float(np.mean(d1**2) + np.mean(d2**2))


def pose_errors(M_pred: np.ndarray, M_true: np.ndarray, clouds: np.ndarray, symmetries: list[Symmetry]) -> PoseErrors:
    """Errors over samples: ``M_*`` (S,4,4), ``clouds`` (S,N,3) observed, one symmetry per sample."""
    rr, rt, mt, geo, cd = [], [], [], [], []
    for Mp, Mt, cloud, sym in zip(M_pred, M_true, clouds, symmetries, strict=True):
        Ma = aligned_truth(Mp, Mt, sym)
        c = cloud.mean(axis=0)
        dt = (Mp[:3, :3] @ c + Mp[:3, 3]) - (Ma[:3, :3] @ c + Ma[:3, 3])
        rt.append(np.sqrt(np.mean(dt**2)))
        mt.append(np.mean(np.abs(dt)))
        de = _wrapped_deg(matrix_to_euler_xyz(Mp[:3, :3]), matrix_to_euler_xyz(Ma[:3, :3]))
        rr.append(np.sqrt(np.mean(de**2)))
        geo.append(np.degrees(sym.rotation_error(Mp[:3, :3].T, Mt[:3, :3].T)))
        cd.append(chamfer_distance(transform_points(Mp, cloud), transform_points(Ma, cloud)))
    return PoseErrors(*(np.asarray(x) for x in (rr, rt, mt, geo, cd)))


def success_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided Clopper-Pearson (exact binomial) interval on the success probability after ``k`` of ``n``
    trials; ``(0, 1)`` when ``n == 0`` (no trial says nothing). The one-sided lower bound a run prints is
    ``eval.results.success_lower_bound``."""
    if not 0 <= k <= n:
        raise ValueError(f"success_interval: need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)
