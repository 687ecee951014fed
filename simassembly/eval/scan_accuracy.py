"""Point accuracy of the simulated scan: how far the clouds a policy gets lie from the objects' true surfaces.

For each task and trial seed, the trial's scene at its initial pose (:func:`.trial.setup_trial`) is scanned as
a trial scans it (``seeding.scan_rng(seed)``) once per sensor model (``sim/sensor.py``), and each point of the
resampled clouds (the policy's input) is measured against the mesh of its own object, placed by the object's
true pose. ``bench_scan_accuracy.py`` is its command line.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..seeding import scan_rng
from ..sim.sensor import SensorModel
from ..tasks import TaskSpec
from .trial import setup_trial


class SurfaceDistance:
    """A mesh's surface for distance queries: a dense surface sample (every face's centre included) in a k-d tree.

    :meth:`distance` is the exact point-to-triangle distance to the faces under the ``k`` nearest samples, so it
    is never below the true distance and equals it unless the nearest face is not among them (trimesh's exact
    query needs the optional ``rtree`` package)."""

    def __init__(self, mesh: trimesh.Trimesh, n_samples: int = 50_000):
        samples, faces = trimesh.sample.sample_surface(mesh, n_samples, seed=0)
        self.mesh = mesh
        self.triangles = mesh.triangles
        self.faces = np.concatenate([faces, np.arange(len(mesh.faces))])
        self.tree = cKDTree(np.concatenate([samples, mesh.triangles_center]))

    def distance(self, points: np.ndarray, k: int = 8) -> np.ndarray:
        """Distance [m] (N,) from each point (N,3) [m] to the surface."""
        _, idx = self.tree.query(points, k=k)
        repeated = np.repeat(points, k, axis=0)
        closest = trimesh.triangles.closest_point(self.triangles[self.faces[idx].ravel()], repeated)
        return np.linalg.norm(closest - repeated, axis=1).reshape(len(points), k).min(axis=1)


@dataclass(frozen=True)
class AccuracyRow:
    """One task under one sensor, over its seeds: distances [mm] of the scanned points to the true surfaces,
    A's and B's points apart, and the mean number of raw points per scan (before resampling)."""

    task: str
    sensor: str
    n_scans: int
    median_a_mm: float
    p95_a_mm: float
    median_b_mm: float
    p95_b_mm: float
    max_mm: float
    raw_a: float
    raw_b: float


def scan_accuracy(task: TaskSpec, sensors: Mapping[str, SensorModel], seeds: Iterable[int]) -> list[AccuracyRow]:
    """One :class:`AccuracyRow` per sensor (in ``sensors``' order) for ``task``'s trials of ``seeds``; each scene is
    built once and scanned with every sensor."""
    from ..sim.perception import CameraConfig, Scanner

    dist: dict[str, tuple[list, list, list, list]] = {name: ([], [], [], []) for name in sensors}
    seeds = list(seeds)
    for seed in seeds:
        setup = setup_trial(task, seed)
        scene = setup.scene
        surface_a = SurfaceDistance(setup.pair.a.mesh.copy().apply_transform(scene.pose_a()))
        surface_b = SurfaceDistance(setup.pair.b.mesh.copy().apply_transform(scene.pose_b()))
        for name, sensor in sensors.items():
            scanner = Scanner(scene, CameraConfig(sensor=sensor))
            raw_a, raw_b = scanner.raw_clouds(scan_rng(seed))
            cloud_a, cloud_b = scanner.scan(scan_rng(seed))
            da, db, na, nb = dist[name]
            da.append(surface_a.distance(cloud_a))
            db.append(surface_b.distance(cloud_b))
            na.append(len(raw_a))
            nb.append(len(raw_b))
    rows = []
    for name, (da, db, na, nb) in dist.items():
        a, b = np.concatenate(da) * 1e3, np.concatenate(db) * 1e3
        rows.append(AccuracyRow(task.name, name, len(seeds), float(np.median(a)), float(np.percentile(a, 95)),
                                float(np.median(b)), float(np.percentile(b, 95)), float(max(a.max(), b.max())),
                                float(np.mean(na)), float(np.mean(nb))))
    return rows


def format_accuracy_table(rows: list[AccuracyRow]) -> str:
    """A markdown table of :func:`scan_accuracy` rows."""
    head = ("| task | sensor | scans | A median [mm] | A p95 [mm] | B median [mm] | B p95 [mm] | max [mm] | raw points A | raw points B |\n"
            "|---|---|---|---|---|---|---|---|---|---|")
    lines = [head] + [f"| {r.task} | {r.sensor} | {r.n_scans} | {r.median_a_mm:.2f} | {r.p95_a_mm:.2f} | {r.median_b_mm:.2f} | "
                      f"{r.p95_b_mm:.2f} | {r.max_mm:.1f} | {r.raw_a:.0f} | {r.raw_b:.0f} |" for r in rows]
    return "\n".join(lines)
