"""Extrinsic refinement (sim/registration.py): a mis-calibrated camera is put back on the known workcell,
degenerate and implausible registrations keep the believed pose, the ideal sensor is untouched, and the
objects' geometry is never used."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from simassembly.errors import ConfigError
from simassembly.eval.trial import setup_trial
from simassembly.geometry import axis_angle_to_matrix
from simassembly.seeding import scan_rng
from simassembly.sim.perception import CameraConfig, Scanner, scan_clouds
from simassembly.sim.registration import RegistrationConfig, WorkcellSurface, refine_camera_pose, workcell_geoms
from simassembly.sim.sensor import get_sensor
from simassembly.tasks import get_task

REALISTIC = get_sensor("realistic")


def _surface_of(mesh: trimesh.Trimesh, n: int = 40_000) -> WorkcellSurface:
    p, faces = trimesh.sample.sample_surface(mesh, n, seed=0)
    return WorkcellSurface(p, mesh.face_normals[faces])


def _corner_scene() -> trimesh.Trimesh:
    """A table top, a back wall and a box on the table: every degree of freedom is fixed by some face."""
    table = trimesh.creation.box(extents=(1.0, 1.0, 0.02), transform=trimesh.transformations.translation_matrix((0, 0, -0.01)))
    wall = trimesh.creation.box(extents=(0.02, 1.0, 0.6), transform=trimesh.transformations.translation_matrix((0.5, 0, 0.3)))
    block = trimesh.creation.box(extents=(0.2, 0.1, 0.15), transform=trimesh.transformations.translation_matrix((0.1, 0.2, 0.075)))
    return trimesh.util.concatenate([table, wall, block])


def _visible_points(mesh: trimesh.Trimesh, eye: np.ndarray, n: int = 8000) -> np.ndarray:
    """World points of ``mesh`` seen from ``eye`` (faces turned towards it), a stand-in for a camera's pixels."""
    p, faces = trimesh.sample.sample_surface(mesh, 4 * n, seed=1)
    facing = np.einsum("ij,ij->i", mesh.face_normals[faces], eye - p) > 0
    return p[facing][:n]


def _camera(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return np.stack([right, up, -fwd], axis=1)  # camera axes in the world (MuJoCo: looks along -z)


def test_a_displaced_camera_is_put_back_on_the_workcell():
    scene = _corner_scene()
    eye, target = np.array([-0.6, -0.5, 0.7]), np.array([0.2, 0.1, 0.1])
    R_true = _camera(eye, target)
    world = _visible_points(scene, eye)
    points_cam = (world - eye) @ R_true  # the camera's view in its own frame
    # the believed pose: 6 mm and 0.5° off
    dR = axis_angle_to_matrix(np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), math.radians(0.5))
    R_bel, t_bel = dR @ R_true, eye + np.array([0.004, -0.003, 0.0035])
    believed_err = np.linalg.norm(points_cam @ R_bel.T + t_bel - world, axis=1).max()
    fix = refine_camera_pose(points_cam, t_bel, R_bel, _surface_of(scene), RegistrationConfig(), np.random.default_rng(0))
    refined_err = np.linalg.norm(points_cam @ fix.cam_mat.T + fix.cam_pos - world, axis=1).max()
    assert believed_err > 5e-3
    assert fix.accepted
    assert refined_err < 0.6e-3, f"refined pose still {refined_err * 1000:.2f} mm off"
    assert fix.rms_after_m < fix.rms_before_m


def test_a_single_plane_fixes_too_little_and_the_believed_pose_is_kept():
    table = trimesh.Trimesh([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]], [[0, 1, 2], [0, 2, 3]])
    eye = np.array([-0.6, -0.5, 0.7])
    R = _camera(eye, np.zeros(3))
    points_cam = (_visible_points(table, eye) - eye) @ R
    fix = refine_camera_pose(points_cam, eye + 0.003, R, _surface_of(table), RegistrationConfig(), np.random.default_rng(0))
    assert not fix.accepted
    np.testing.assert_array_equal(fix.cam_pos, eye + 0.003)
    np.testing.assert_array_equal(fix.cam_mat, R)


def test_a_view_far_from_the_workcell_keeps_the_believed_pose():
    scene = _corner_scene()
    eye = np.array([-0.6, -0.5, 0.7])
    R = _camera(eye, np.zeros(3))
    points_cam = (_visible_points(scene, eye) - eye) @ R
    believed = eye + np.array([0.0, 0.0, 0.08])  # 8 cm off: nothing lies within the first threshold
    fix = refine_camera_pose(points_cam, believed, R, _surface_of(scene), RegistrationConfig(), np.random.default_rng(0))
    assert not fix.accepted
    np.testing.assert_array_equal(fix.cam_pos, believed)


def test_a_correction_beyond_the_plausible_is_refused():
    scene = _corner_scene()
    eye = np.array([-0.6, -0.5, 0.7])
    R = _camera(eye, np.array([0.2, 0.1, 0.1]))
    world = _visible_points(scene, eye)
    points_cam = (world - eye) @ R
    believed = eye + np.array([0.006, 0.0, 0.0])
    cfg = RegistrationConfig(max_correction_m=0.002)  # the 6 mm the ICP finds is more than this allows
    fix = refine_camera_pose(points_cam, believed, R, _surface_of(scene), cfg, np.random.default_rng(0))
    assert not fix.accepted
    assert RegistrationConfig().max_correction_m > 0.006  # and the default accepts it
    assert refine_camera_pose(points_cam, believed, R, _surface_of(scene), RegistrationConfig(), np.random.default_rng(0)).accepted


@pytest.mark.parametrize("key, value", [("max_points", 0), ("iterations", 1.5), ("start_distance_m", -1.0),
                                        ("end_distance_m", 0.5), ("max_correction_rad", math.nan), ("min_points", True)])
def test_bad_settings_are_refused_by_name(key, value):
    with pytest.raises(ConfigError, match=key):
        RegistrationConfig(**{key: value})


def test_workcell_surface_refuses_mismatched_arrays():
    with pytest.raises(ConfigError, match="WorkcellSurface"):
        WorkcellSurface(np.zeros((3, 3)), np.zeros((2, 3)))


@pytest.fixture(scope="module")
def plug_setup():
    return setup_trial(get_task("plug"), 3)


def test_the_reference_holds_no_object_geom(plug_setup):
    s = plug_setup.scene
    known = workcell_geoms(s.model, np.concatenate([s.a_geoms, s.b_geoms]))
    assert len(known) > 10  # the robot's visual geoms, the table and the wall
    assert not np.isin(known, s.a_geoms).any() and not np.isin(known, s.b_geoms).any()
    names = {s.model.geom(int(g)).name for g in known}
    assert {"table", "wall"} <= names


@pytest.mark.slow
def test_a_scene_camera_is_refined_to_within_a_millimetre_at_the_objects(plug_setup):
    s = plug_setup.scene
    scanner = Scanner(s, CameraConfig(sensor=REALISTIC))
    scanner.raw_clouds(scan_rng(3))
    rng = scan_rng(3)
    probe = np.stack([s.pose_a()[:3, 3], s.pose_b()[:3, 3]])
    for cam, fix in zip(scanner.cam_ids, scanner.refinements, strict=True):
        T_err = REALISTIC.extrinsic_error(REALISTIC.camera_rng(rng)[0])  # the draw the scan made for this camera
        pos, mat = s.data.cam_xpos[cam], s.data.cam_xmat[cam].reshape(3, 3)
        local = (probe - pos) @ mat
        believed = local @ (mat @ T_err[:3, :3]).T + pos + mat @ T_err[:3, 3]
        refined = local @ fix.cam_mat.T + fix.cam_pos
        assert fix.accepted
        assert np.linalg.norm(refined - probe, axis=1).max() < 1.5e-3
        assert np.linalg.norm(refined - probe, axis=1).max() < np.linalg.norm(believed - probe, axis=1).max()


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_refinement_leaves_the_ideal_sensor_exact_and_changes_a_miscalibrated_scan(plug_setup):
    s = plug_setup.scene
    for a, b in zip(scan_clouds(s, CameraConfig(), scan_rng(3)), scan_clouds(s, CameraConfig(registration=None), scan_rng(3)),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    on = scan_clouds(s, CameraConfig(sensor=REALISTIC), scan_rng(3))
    off = scan_clouds(s, CameraConfig(sensor=REALISTIC, registration=None), scan_rng(3))
    assert not np.array_equal(on[0], off[0])
    # the calibration error alone: refined, the clouds land where the exact extrinsics put them
    calib_only = replace(get_sensor("ideal"), extrinsic_translation_m=REALISTIC.extrinsic_translation_m,
                         extrinsic_rotation_rad=REALISTIC.extrinsic_rotation_rad)
    exact = scan_clouds(s, CameraConfig(), scan_rng(3))
    refined = scan_clouds(s, CameraConfig(sensor=calib_only), scan_rng(3))
    unrefined = scan_clouds(s, CameraConfig(sensor=calib_only, registration=None), scan_rng(3))
    for e, r, u in zip(exact, refined, unrefined, strict=True):
        shift_r = np.linalg.norm(r.mean(0) - e.mean(0))
        shift_u = np.linalg.norm(u.mean(0) - e.mean(0))
        assert shift_r < 1.5e-3 < shift_u


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_a_scan_does_not_depend_on_the_scenes_scanned_before(monkeypatch):
    """The workcell's reference surface is kept per cell; a scene must get the same clouds whether the process built
    that surface for it or for an earlier scene of the same cell (whose arm settled a hair differently)."""
    import simassembly.sim.registration as registration

    cfg = CameraConfig(sensor=get_sensor("realistic", 2.0))

    def scan(name: str, seed: int) -> np.ndarray:
        setup = setup_trial(get_task(name), seed)
        return scan_clouds(setup.scene, cfg, rng=scan_rng(seed))[0]

    monkeypatch.setattr(registration, "_SURFACES", type(registration._SURFACES)())
    alone = scan("bread", 7)
    monkeypatch.setattr(registration, "_SURFACES", type(registration._SURFACES)())
    scan("flower", 2)
    after = scan("bread", 7)
    assert np.array_equal(alone, after)


# ----------------------------------------------------------------------------- the perception version in results
def test_resume_refuses_realistic_trials_of_an_older_pipeline_and_keeps_ideal_ones(tmp_path):
    import json

    from simassembly.eval.results import load_results, summarize
    from simassembly.eval.spec import RunSpec
    from simassembly.outputs import write_json_atomic
    from simassembly.sim.sensor import PERCEPTION_VERSION

    realistic, ideal = RunSpec(task="cup", policy="oracle", sensor="realistic"), RunSpec(task="cup", policy="oracle", sensor="ideal")
    path = tmp_path / "r.json"
    write_json_atomic(path, summarize(realistic, [], _task_of(realistic).sha256))
    assert json.loads(path.read_text())["perception"] == f"v{PERCEPTION_VERSION}"
    assert load_results(path, realistic, _task_of(realistic)) == []
    old = json.loads(path.read_text())
    del old["perception"]  # written before the version was recorded: version 1, no extrinsic refinement
    path.write_text(json.dumps(old))
    with pytest.raises(ConfigError, match=f"'perception': 'v1'.*'perception': 'v{PERCEPTION_VERSION}'"):
        load_results(path, realistic, _task_of(realistic))
    write_json_atomic(path, summarize(ideal, [], _task_of(ideal).sha256))
    old = json.loads(path.read_text())
    assert old.pop("perception") == "exact"
    path.write_text(json.dumps(old))
    assert load_results(path, ideal, _task_of(ideal)) == []  # the ideal sensor's clouds are the same in every version


def test_datasets_and_sweeps_record_the_pipeline():
    from simassembly.eval.datasets import build_dataset
    from simassembly.eval.sensor_sweep import SensorSweepConfig, base_spec
    from simassembly.eval.spec import run_identity
    from simassembly.sim.sensor import PERCEPTION_VERSION, perception_tag

    task = get_task("cup")
    data = build_dataset(task, split="train", n_shapes=1, n_points=64, progress=False, sensor="realistic")
    assert str(data["perception"]) == f"v{PERCEPTION_VERSION}" == perception_tag(REALISTIC)
    assert perception_tag(get_sensor("ideal")) == "exact"
    key = run_identity(base_spec(SensorSweepConfig(tasks=("cup",), scales=(0.0, 1.0), policy="oracle"), task), task, None,
                       vary=("sensor_noise_scale",))
    assert key["versions"]["perception"] == f"v{PERCEPTION_VERSION}"


def _task_of(spec):
    from simassembly.tasks import get_task

    return get_task(spec.task)
