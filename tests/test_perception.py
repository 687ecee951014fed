"""Perception: scanned points lie on the true surfaces of A and B (median ~1 mm or better, as documented), and
the scan's rendering (one shared context, one pass per camera, skipped geoms) gives the clouds a fresh
mujoco.Renderer gives."""

from __future__ import annotations

import functools
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's import, which reads it

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import trimesh  # noqa: E402

from simassembly.bench_trial import reference_scan  # noqa: E402
from simassembly.eval.scan_accuracy import SurfaceDistance  # noqa: E402
from simassembly.eval.trial import setup_trial  # noqa: E402
from simassembly.geometry import make_pose, rot_z  # noqa: E402
from simassembly.sim import offscreen  # noqa: E402
from simassembly.sim.perception import CameraConfig, Scanner, release_renderers, scan_clouds  # noqa: E402
from simassembly.sim.sensor import get_sensor  # noqa: E402
from simassembly.tasks import get_task, task_names  # noqa: E402

MEDIAN_MAX = 1e-3  # [m] the documented ~1 mm; measured <= 0.0001 mm on every task (noise-free depth)
P95_MAX = 2e-3  # [m] measured <= 0.001 mm; the worst single point 0.55 mm


Surface = SurfaceDistance  # the suite's own surface-distance query (eval/scan_accuracy.py)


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


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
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


# ----------------------------------------------------------------------------- how the scan is rendered
# One offscreen context for the process, one pass per camera, geoms that cannot cover A or B skipped
# (simassembly/sim/offscreen.py, docs/guides/sensors.md, "Rendering the scan"): the clouds must be those of the scan as it was
# before (bench_trial.reference_scan: a fresh mujoco.Renderer per model, depth and segmentation in two passes).


@functools.cache
def _scene(task: str, seed: int):
    return setup_trial(get_task(task), seed).scene


def _same_clouds(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
@pytest.mark.parametrize("task", task_names())
def test_scans_of_consecutive_scenes_equal_a_fresh_renderer(task):
    """A new model after another of its task reuses the context, re-uploads only meshes the robot does not
    share, and gives the clouds of a fresh renderer."""
    first, second = _scene(task, 0), _scene(task, 1)
    scan_clouds(first, rng=np.random.default_rng(5))
    builds, uploads = offscreen.CONTEXT.builds, offscreen.CONTEXT.mesh_uploads
    clouds = scan_clouds(second, rng=np.random.default_rng(6))
    assert offscreen.CONTEXT.builds == builds, "a scene of the same task must not rebuild the render context"
    robot_meshes = sum(second.model.mesh(i).name.startswith(("ur5e_", "2f85_")) for i in range(second.model.nmesh))
    assert 0 < offscreen.CONTEXT.mesh_uploads - uploads <= second.model.nmesh - robot_meshes
    assert _same_clouds(clouds, reference_scan(second, CameraConfig(), np.random.default_rng(6)))


@pytest.mark.slow
def test_scans_equal_a_fresh_renderer_over_seeds_and_tasks():
    """10 seeds x every task, tasks interleaved (the context switches between them): max |difference| 0."""
    for seed in range(10):
        for task in task_names():
            scene = setup_trial(get_task(task), seed).scene
            new = scan_clouds(scene, rng=np.random.default_rng(seed))
            assert _same_clouds(new, reference_scan(scene, CameraConfig(), np.random.default_rng(seed))), (task, seed)


def test_one_pass_images_equal_mujoco_renderer():
    """Without targets every pixel equals mujoco.Renderer's; with them the pixels of A and B do, geoms were
    skipped, and other pixels differ (so the comparison can see a skipped geom)."""
    scene = _scene("bread", 0)
    cfg = CameraConfig()
    reference = mujoco.Renderer(scene.model, cfg.height, cfg.width)
    ours = offscreen.DepthSegmentationRenderer(scene.model, cfg.height, cfg.width)
    targets = np.concatenate([scene.a_geoms, scene.b_geoms])
    elsewhere_differs = False
    try:
        for name in cfg.cameras:
            cam = scene.model.camera(name).id
            reference.update_scene(scene.data, camera=cam)
            reference.enable_depth_rendering()
            depth = reference.render()
            reference.enable_segmentation_rendering()
            seg = reference.render()
            full_depth, full_seg = ours.render(scene.data, cam)
            assert np.array_equal(full_depth, depth) and np.array_equal(full_seg, seg), name
            skip_depth, skip_seg = ours.render(scene.data, cam, targets)
            on_target = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(seg[..., 0], targets)
            assert on_target.any()
            on_target_now = (skip_seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(skip_seg[..., 0], targets)
            assert np.array_equal(on_target_now, on_target), name
            assert np.array_equal(skip_depth[on_target], depth[on_target]) and np.array_equal(skip_seg[on_target], seg[on_target])
            elsewhere_differs |= not np.array_equal(skip_seg, seg)
    finally:
        reference.close()
    assert ours.hidden > 0 and elsewhere_differs


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_a_stale_mesh_slot_changes_the_clouds(monkeypatch):
    """Negative control: if the context kept the previous scene's pair meshes, the clouds would differ."""
    first, second = _scene("cup", 0), _scene("cup", 1)
    scan_clouds(first, rng=np.random.default_rng(0))
    monkeypatch.setattr(offscreen, "same_meshes", lambda new, old: np.ones(min(new.nmesh, old.nmesh), bool))
    stale = scan_clouds(second, rng=np.random.default_rng(0))
    monkeypatch.undo()
    assert not _same_clouds(stale, reference_scan(second, CameraConfig(), np.random.default_rng(0)))
    release_renderers()  # the context now holds wrong meshes: start afresh
    assert _same_clouds(scan_clouds(second, rng=np.random.default_rng(0)),
                        reference_scan(second, CameraConfig(), np.random.default_rng(0)))


def test_same_meshes_finds_the_meshes_that_differ():
    a, b = _scene("plug", 0).model, _scene("plug", 1).model
    same = offscreen.same_meshes(b, a)
    robot = np.array([a.mesh(i).name.startswith(("ur5e_", "2f85_")) for i in range(a.nmesh)])
    assert same[robot[:len(same)]].all() and not same[a.mesh("b_visual").id]
    assert offscreen.same_meshes(a, a).all()


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_a_noisy_sensor_gets_the_whole_image():
    """A sensor that reads neighbouring pixels (sensor.py) must see every geom: nothing is skipped."""
    scene = _scene("plug", 0)
    scanner = Scanner(scene, CameraConfig(sensor=get_sensor("realistic")))
    before = scanner.renderer.hidden
    scanner.scan_visible(np.random.default_rng(0))
    assert scanner.renderer.hidden == before
    ideal = Scanner(scene)  # 320x240: another renderer than the realistic camera's 640x480
    ideal_before = ideal.renderer.hidden
    ideal.scan_visible(np.random.default_rng(0))
    assert ideal.renderer.hidden > ideal_before  # the ideal sensor's scan skips geoms


_BOXES_XML = """
<mujoco>
  <worldbody>
    <camera name="cam" pos="0 0 2" xyaxes="1 0 0 0 1 0" fovy="40"/>
    <geom name="target" type="box" size="0.05 0.05 0.05" pos="0 0 0.5"/>
    <geom name="occluder" type="box" size="0.02 0.02 0.02" pos="0.03 0 1.0"/>
    <geom name="aside" type="box" size="0.05 0.05 0.05" pos="0.5 0.3 0.5"/>
    <geom name="behind" type="box" size="0.2 0.2 0.05" pos="0 0 0.2"/>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    <geom name="around_camera" type="box" size="0.3 0.3 0.3" pos="0.6 0 2.0"/>
  </worldbody>
</mujoco>"""


def test_hidden_geoms_skips_only_what_cannot_cover_the_target():
    model = mujoco.MjModel.from_xml_string(_BOXES_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = offscreen.DepthSegmentationRenderer(model, 120, 160)
    target = np.array([model.geom("target").id])
    renderer.render(data, 0)  # fills the renderer's scene
    skipped, rect = offscreen.hidden_geoms(model, data, renderer.scene, target, 160, 120)
    names = {model.geom(renderer.scene.geoms[i].objid).name for i in skipped}
    assert names == {"aside", "behind"}  # the occluder, the plane and a box around the camera plane stay
    full_depth, full_seg = renderer.render(data, 0)
    depth, seg = renderer.render(data, 0, target)
    shows = seg[..., 0] == target[0]
    assert np.array_equal(shows, full_seg[..., 0] == target[0]) and np.array_equal(depth[shows], full_depth[shows])
    assert (full_seg[..., 0] == model.geom("occluder").id).any()  # it does cover part of the target's rectangle
    assert not np.array_equal(seg, full_seg)  # and skipping changed the image elsewhere


def _random_mesh_model(rng: np.random.Generator, n_vertices: int) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_string(_BOXES_XML)
    mesh = spec.add_mesh(name="blob")
    mesh.uservert = (rng.normal(size=(n_vertices, 3)) * 0.05).ravel().tolist()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="blob", pos=[0.0, 0.1, 0.6])
    return spec.compile()


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_one_context_serves_many_models_without_growing():
    """200 new models (a fresh mesh each): one MjrContext, one mesh upload per model, the process's memory flat
    from the 20th model to the 200th; releasing frees the context and the next render makes a new one."""
    release_renderers()
    builds, uploads = offscreen.CONTEXT.builds, offscreen.CONTEXT.mesh_uploads
    rng = np.random.default_rng(0)
    rss = {}
    for k in range(200):
        model = _random_mesh_model(rng, 400)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        offscreen.DepthSegmentationRenderer(model, 120, 160).render(data, 0)
        if k in (19, 199):
            rss[k] = _rss_mb()
    assert offscreen.CONTEXT.builds == builds + 1
    assert offscreen.CONTEXT.mesh_uploads == uploads + 199
    assert rss[199] - rss[19] < 8.0, rss  # [MB]; a leaked context (~1.5 MB of meshes and buffers each) would add >250
    release_renderers()
    assert not offscreen.CONTEXT.is_open
    offscreen.DepthSegmentationRenderer(model, 120, 160).render(data, 0)
    assert offscreen.CONTEXT.is_open and offscreen.CONTEXT.builds == builds + 2
