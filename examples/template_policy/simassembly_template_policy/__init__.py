"""A template pose policy for simassembly: the centroid and principal axes of each cloud.

Copy this package, rename it, and replace :meth:`CentroidPCAPolicy.predict` with your model. The
estimator here uses the two clouds only, as any policy must, and is a real but weak geometric
baseline: it cannot know where an object's canonical frame sits on the object (that is what a
learned model learns from training shapes), so it names a frame of its own:

* origin: the centroid of the observed points (a partial view, so biased towards the cameras);
* axes: the cloud's principal axes, canonical x, y, z in order of decreasing variance;
* signs: x and y point to the side of positive skewness (the longer tail of the points along
  that axis), and z = x cross y, so the frame is right-handed and repeats for the same cloud.

These frames are not the suite's canonical assembled frames, so trials with this policy end in a
named failure (``unreachable``, ``missed_grasp``, ``pose_out_of_tolerance``, ...), not in an assembly.
They show the plumbing works; the success rate is your model's to raise.

The factory, :func:`make_policy`, is what ``--policy template-centroid`` (the entry point in
``pyproject.toml``) and ``--policy simassembly_template_policy:make_policy`` call, as
``make_policy(task=<task name>, **options)`` with the ``--policy-opt key=value`` options as strings.
"""

from __future__ import annotations

import numpy as np

from simassembly.errors import ConfigError, PolicyError
from simassembly.policies import Policy, PosePrediction

__version__ = "0.1.0"
__all__ = ["CentroidPCAPolicy", "make_policy", "centroid_pca_frame"]

_MIN_POINTS = 3  # fewer points than this span no plane, so no principal axes


def centroid_pca_frame(points: np.ndarray) -> np.ndarray:
    """``T_world_obj`` (4x4): origin at the centroid of ``points`` (N,3), axes the signed principal axes."""
    centred = points - points.mean(axis=0)
    _, vectors = np.linalg.eigh(centred.T @ centred)  # eigenvalues ascending
    x, y = vectors[:, 2], vectors[:, 1]  # largest and middle variance
    x = x if np.sum((centred @ x) ** 3) >= 0.0 else -x
    y = y if np.sum((centred @ y) ** 3) >= 0.0 else -y
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    T[:3, 3] = points.mean(axis=0)
    return T


class CentroidPCAPolicy(Policy):
    """The template policy: one :func:`centroid_pca_frame` per object, from ``max_points`` random points.

    The random thinning is here to show how a policy with randomness of its own stays repeatable: the
    suite calls :meth:`reseed` with the trial seed before every trial.
    """

    name = "template-centroid"

    def __init__(self, task: str | None = None, seed: int = 0, max_points: int = 512):
        self.task = task  # a real model would load the weights trained for this task here
        self.seed = seed
        self.max_points = max_points
        self.fingerprint = f"{self.name} {__version__} seed={seed} max_points={max_points}"
        self.reseed(0)

    def reseed(self, seed: int) -> None:
        self._rng = np.random.default_rng([self.seed, seed])

    def _frame(self, cloud: np.ndarray, label: str) -> np.ndarray:
        points = np.asarray(cloud, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < _MIN_POINTS:
            raise PolicyError(f"{self.name}: cloud {label} has shape {points.shape}, expected (N, 3) with N >= {_MIN_POINTS}")
        if len(points) > self.max_points:
            points = points[self._rng.choice(len(points), self.max_points, replace=False)]
        return centroid_pca_frame(points)

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        # M_X = T_canonical_observed is the inverse of the estimated body pose T_world_X.
        T_world_a, T_world_b = self._frame(cloud_a, "A"), self._frame(cloud_b, "B")
        return PosePrediction(m_a=np.linalg.inv(T_world_a), m_b=np.linalg.inv(T_world_b))


def _int_option(key: str, text: str, lo: int) -> int:
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise ConfigError(f"policy option {key}={text!r}: expected an integer >= {lo}") from None
    if value < lo:
        raise ConfigError(f"policy option {key}={text!r}: expected an integer >= {lo}")
    return value


def make_policy(task: str | None = None, seed: str = "0", max_points: str = "512") -> CentroidPCAPolicy:
    """The factory the suite calls. Options (``--policy-opt``, strings): ``seed`` (integer >= 0, mixed
    with each trial's seed for the point thinning) and ``max_points`` (integer >= 3, points used per
    object). Keyword parameters are the options the suite accepts; any other is refused before a trial."""
    return CentroidPCAPolicy(task=task, seed=_int_option("seed", seed, 0),
                             max_points=_int_option("max_points", max_points, _MIN_POINTS))
