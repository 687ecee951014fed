"""Evaluate a pose network of your own through the Python API: a policy object made in this process.

    python examples/evaluate_outside_policy.py [--trials 3] [--task bread]

The "network" here is a stand-in that sees only the camera clouds (as every policy but the oracles): it
places each object's frame at its cloud's centroid with the identity rotation, a deliberately crude estimate.
Replace ``CentroidPolicy.predict`` with your model's forward pass. The trials, their seeds, the sensor and
the success check are the suite's own: the same as ``python -m simassembly.run``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import simassembly
from simassembly.policies import Policy, PosePrediction


class CentroidPolicy(Policy):
    """Each object's pose estimate: its cloud's centroid, no rotation (M_X = inv(T_world_X), as the suite asks)."""

    name = "centroid"
    fingerprint = "example-centroid-v1"  # what identifies the model in results files

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        def m_of(cloud: np.ndarray) -> np.ndarray:
            T = np.eye(4)
            T[:3, 3] = cloud.mean(axis=0) if len(cloud) else 0.0
            return np.linalg.inv(T)

        return PosePrediction(m_of(cloud_a), m_of(cloud_b))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="bread", help="task, or tasks comma-separated [bread]")
    p.add_argument("--trials", type=int, default=3, help="trials per task [3]")
    a = p.parse_args(argv)
    ev = simassembly.evaluate(CentroidPolicy(), tasks=a.task.split(","), trials=a.trials)
    print(ev.table())
    print(f"\n{ev.successes}/{ev.n_trials} successes; trial seeds {', '.join(str(t.seed) for t in ev.trials())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
