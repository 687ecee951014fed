"""Perception accuracy: scanned points lie on the true surfaces of A and B (median ~1 mm or better, as documented)."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from simassembly.eval.trial import setup_trial
from simassembly.geometry import make_pose, rot_z
from simassembly.sim.perception import CameraConfig, scan_clouds
from simassembly.tasks import get_task, task_names

MEDIAN_MAX = 1e-3  # [m] the documented ~1 mm; measured <= 0.0001 mm on every task (noise-free depth)
P95_MAX = 2e-3  # [m] measured <= 0.001 mm; the worst single point 0.55 mm


class Surface:
    """A mesh's surface for distance queries: a dense surface sample (every face's centre included) in a k-d tree."""

    def __init__(self, mesh: trimesh.Trimesh, n_samples: int = 50_000):
        samples, faces = trimesh.sample.sample_surface(mesh, n_samples, seed=0)
        self.mesh = mesh
        self.triangles = mesh.triangles
        self.faces = np.concatenate([faces, np.arange(len(mesh.faces))])
        self.tree = cKDTree(np.concatenate([samples, mesh.triangles_center]))

    def distance(self, points: np.ndarray, k: int = 8) -> np.ndarray:
        """Distance [m] from each point to the surface: exact point-to-triangle distance to the faces under the
        k nearest samples, so never below the true distance and equal to it unless the nearest face is not among them."""
        _, idx = self.tree.query(points, k=k)
        repeated = np.repeat(points, k, axis=0)
        closest = trimesh.triangles.closest_point(self.triangles[self.faces[idx].ravel()], repeated)
        return np.linalg.norm(closest - repeated, axis=1).reshape(len(points), k).min(axis=1)


@functools.cache
def _scan(task: str):
    setup = setup_trial(get_task(task), 0)
    scene = setup.scene
    cloud_a, cloud_b = scan_clouds(scene, rng=np.random.default_rng(0))
    # the true surfaces: each part's mesh (canonical frame) placed by the object's pose in the scene
    surface_a = Surface(setup.pair.a.mesh.copy().apply_transform(scene.pose_a()))
    surface_b = Surface(setup.pair.b.mesh.copy().apply_transform(scene.pose_b()))
    return cloud_a, cloud_b, surface_a, surface_b


def on_surface(surface: Surface, points: np.ndarray) -> bool:
    d = surface.distance(points)
    return bool(np.median(d) < MEDIAN_MAX and np.percentile(d, 95) < P95_MAX)


def test_surface_distance_is_exact_on_a_box():
    box = trimesh.creation.box(extents=[0.1, 0.06, 0.04])
    points = np.array([[0.0, 0.0, 0.02], [0.05, 0.01, 0.0], [0.0, 0.0, 0.05], [0.08, 0.0, 0.0], [0.0, 0.0, 0.0],
                       [0.06, 0.04, 0.0]])
    np.testing.assert_allclose(Surface(box).distance(points), [0.0, 0.0, 0.03, 0.03, 0.02, np.hypot(0.01, 0.01)], atol=1e-12)


@pytest.mark.parametrize("task", task_names())
def test_clouds_lie_on_the_true_surfaces(task):
    cloud_a, cloud_b, surface_a, surface_b = _scan(task)
    n = CameraConfig().n_points
    assert cloud_a.shape == (n, 3) and cloud_b.shape == (n, 3)
    assert np.all(np.isfinite(cloud_a)) and np.all(np.isfinite(cloud_b))
    for name, cloud, surface in (("A", cloud_a, surface_a), ("B", cloud_b, surface_b)):
        d = surface.distance(cloud)
        median, p95 = np.median(d), np.percentile(d, 95)
        assert median < MEDIAN_MAX and p95 < P95_MAX, f"{task} {name}: median {median * 1e3:.3f} mm, 95th pct {p95 * 1e3:.3f} mm"


@pytest.mark.parametrize("task", task_names())
def test_check_fails_against_the_wrong_object(task):
    cloud_a, cloud_b, surface_a, surface_b = _scan(task)
    assert not on_surface(surface_b, cloud_a)
    assert not on_surface(surface_a, cloud_b)


@pytest.mark.parametrize("task", task_names())
@pytest.mark.parametrize("delta", [[0.02, 0.0, 0.0], [0.0, 0.0, 0.02]])
def test_check_fails_for_a_cloud_shifted_2_cm(task, delta):
    cloud_a, cloud_b, surface_a, surface_b = _scan(task)
    assert not on_surface(surface_a, cloud_a + delta)
    assert not on_surface(surface_b, cloud_b + delta)


def test_check_fails_for_a_surface_turned_10_deg():
    """The surface must be placed by the object's pose: B's turned 10 deg about its centre fails."""
    _, cloud_b, _, surface_b = _scan("bread")
    centre = surface_b.mesh.bounds.mean(axis=0)
    turn = make_pose(translation=centre) @ make_pose(rot_z(np.radians(10))) @ make_pose(translation=-centre)
    assert not on_surface(Surface(surface_b.mesh.copy().apply_transform(turn)), cloud_b)
