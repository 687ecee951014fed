"""Pair generators: watertight meshes, exact convex pieces, clean assembly, clearances that punish a wrong pose."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
import trimesh

from simassembly.errors import ConfigError, UnknownNameError
from simassembly.families import generate_pair, get_family
from simassembly.families.base import Part
from simassembly.families.collision import collision_parts, convex_parts
from simassembly.families.primitives import box, intersection_volume, union
from simassembly.geometry import axis_angle_to_matrix, make_pose, transform_points
from simassembly.hardware import PAD_HALF_LENGTH, PAD_HALF_WIDTH
from simassembly.tasks import get_task, task_names

TASKS = task_names()  # generic checks: every task file, so a new family is covered with no edit here
FAMILY_TASKS = ["cup", "flower", "bread", "plug"]  # the checks below that know a family's own geometry
SEEDS = [0, 1, 7]


@functools.cache
def pair(task: str, seed: int):
    return get_task(task).make_pair(seed)


def _parts(p):
    out = [p.a, p.b]
    out += [r.stand for r in p.rest_poses if r.stand is not None]
    return out


def _distance_to_pieces(points: np.ndarray, pieces) -> np.ndarray:
    """Exact distance [m] from each point to the union of convex pieces (0 inside one)."""
    best = np.full(len(points), np.inf)
    for pc in pieces:
        lo, hi = pc.bounds[0] - 0.003, pc.bounds[1] + 0.003
        idx = np.nonzero(np.all((points >= lo) & (points <= hi), axis=1))[0]
        if len(idx) == 0:
            continue
        pts = points[idx]
        n, o = pc.face_normals, np.einsum("ij,ij->i", pc.face_normals, pc.triangles[:, 0])
        inside = np.all(pts @ n.T - o <= 1e-9, axis=1)
        tri = np.repeat(pc.triangles[None], len(pts), 0).reshape(-1, 3, 3)
        q = np.repeat(pts, len(pc.triangles), 0)
        d = np.linalg.norm(trimesh.triangles.closest_point(tri, q) - q, axis=1).reshape(len(pts), -1).min(1)
        d[inside] = 0.0
        best[idx] = np.minimum(best[idx], d)
    return best


# ----------------------------------------------------------------------- geometry


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("task", TASKS)
def test_meshes_and_convex_pieces(task, seed):
    p = pair(task, seed)
    for part in _parts(p):
        assert part.mesh.is_watertight and part.mesh.volume > 0, part.name
        assert part.collision, part.name
        for pc in part.collision:
            assert pc.is_watertight and pc.is_convex and pc.volume > 0, part.name
            assert len(pc.vertices) <= 100, part.name
        # the pieces cover the mesh surface ...
        pts = part.mesh.sample(1500, seed=0)
        d = _distance_to_pieces(np.asarray(pts), part.collision)
        assert np.mean(d <= 0.0015) >= 0.95, (part.name, np.percentile(d, 95))
        # ... and their union has the mesh's volume
        vol = union(list(part.collision)).volume
        assert abs(vol - part.mesh.volume) <= 0.10 * part.mesh.volume, (part.name, vol, part.mesh.volume)
        assert 0.5 <= part.friction <= 1.0 and part.mass > 0
    assert p.a.rgba != p.b.rgba


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("task", TASKS)
def test_assembled_frame_and_annotations(task, seed):
    p = pair(task, seed)
    a, b = p.a.mesh, p.b.mesh
    assert intersection_volume(a, b) < 1e-8  # < 10 mm^3: touching faces only
    if get_task(task).mount == "wall":
        assert abs(b.bounds[0][1]) < 1e-12 and np.allclose(p.insertion_axis, [0, -1, 0])
        assert abs(b.centroid[0]) < 1e-6 and abs(b.centroid[2]) < 1e-6
    else:
        lowest = min(a.bounds[0][2], b.bounds[0][2])
        assert abs(lowest) < 1e-9 and np.allclose(p.insertion_axis, [0, 0, -1])
        assert abs(b.bounds.mean(0)[0]) < 1e-6 and abs(b.bounds.mean(0)[1]) < 1e-6
    assert p.grasps
    for g in p.grasps:
        R = g.T_a_tcp[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0.999
        assert 0 < g.width <= 0.080
    assert set(get_family(get_task(task).family).shape_keys) <= set(p.params)
    for rp in p.rest_poses:
        a_rest = a.copy().apply_transform(rp.T_support_a)
        assert a_rest.bounds[0][2] >= -1e-6  # nothing below the table
        if rp.stand is None:
            assert abs(a_rest.bounds[0][2]) < 1e-6  # lying on the table
        else:
            assert intersection_volume(a_rest, rp.stand.mesh) < 1e-8
            assert a_rest.bounds[0][2] > 0.005  # A rests on the stand, clear of the table
        for g in p.grasps:  # a top-down grasp in every rest pose
            T = rp.T_support_a @ g.T_a_tcp
            assert T[2, 2] < -0.999
            assert T[2, 3] - PAD_HALF_LENGTH >= 0.005  # pads' lowest point above the table


@pytest.mark.parametrize("task", TASKS)
def test_features_are_the_familys_typed_dataclass(task):
    fam = get_family(get_task(task).family)
    for seed in SEEDS:
        f = pair(task, seed).features
        assert isinstance(f, fam.Features)
        assert all(np.all(np.isfinite(getattr(f, fl.name))) for fl in dataclasses.fields(f))


@pytest.mark.parametrize("task", FAMILY_TASKS)
def test_features_and_task_specific_clearances(task):
    for seed in SEEDS:
        p = pair(task, seed)
        f = p.features
        g = p.grasps[0].T_a_tcp
        if task == "cup":
            assert abs(f.lid_seat_z - f.rim_z) < 1e-12 and abs(p.b.mesh.bounds[1][2] - f.rim_z) < 1e-9
            disc_top = f.lid_seat_z + p.params["lid_thickness"]
            assert g[2, 3] - PAD_HALF_LENGTH >= disc_top + 0.003  # pads clear the disc
            assert g[2, 3] - PAD_HALF_LENGTH < f.knob_top_z - 0.012  # ... and still hold > 12 mm of knob
        elif task == "flower":
            for gr in p.grasps:
                z = gr.T_a_tcp[2, 3]
                assert z - PAD_HALF_WIDTH >= f.rim_z + 0.015 - 1e-9 and z <= f.head_bottom_z - 0.030 + 1e-9
            assert f.neck_bottom_z < f.rim_z
            assert abs(p.a.mesh.bounds[0][2] - f.stem_bottom_z) < 1e-9
        elif task == "bread":
            assert abs(p.a.mesh.bounds[0][2] - f.slot_floor_z) < 1e-9  # bottom on the slot floor
            assert g[2, 3] - PAD_HALF_LENGTH >= f.slot_top_z + 0.008  # pads clear the toaster top
            assert 0.010 <= f.bread_top_z - g[2, 3] <= 0.012
        elif task == "plug":
            assert f.hole_depth >= f.pin_length + 0.002
            assert abs(p.a.mesh.bounds[0][1] - (f.socket_face_y - f.pin_length)) < 1e-9
            body_bottom = -0.5 * p.params["body_height"]
            assert g[2, 3] - PAD_HALF_LENGTH >= body_bottom + 0.004
            assert g[1, 3] - PAD_HALF_WIDTH >= f.socket_face_y + 0.005
            # behind the body's middle for room to the wall, the pads on the body
            body_back = f.socket_face_y + p.params["body_length"]
            assert g[1, 3] + PAD_HALF_WIDTH <= body_back + 1e-9
            assert g[1, 3] >= min(0.5 * (f.socket_face_y + body_back) + 0.010, body_back - PAD_HALF_WIDTH) - 1e-9


# ----------------------------------------------------- a wrong pose must not fit

DISPLACEMENTS = {
    "cup": [("t", [0.02, 0, 0]), ("t", [0, 0.02, 0]), ("r", [1, 0, 0]), ("r", [0, 1, 0])],
    "flower": [("t", [0.02, 0, 0]), ("t", [0, 0.02, 0]), ("r", [1, 0, 0]), ("r", [0, 1, 0])],
    "bread": [("t", [0.02, 0, 0]), ("t", [0, 0.02, 0]), ("r", [1, 0, 0]), ("r", [0, 1, 0]), ("r", [0, 0, 1])],
    "plug": [("t", [0.02, 0, 0]), ("t", [0, 0, 0.02]), ("r", [1, 0, 0]), ("r", [0, 1, 0]), ("r", [0, 0, 1])],
}


@pytest.mark.parametrize("task", FAMILY_TASKS)
def test_displaced_a_collides_with_b(task):
    """A moved 20 mm sideways or turned 15 deg about its centroid overlaps B (> 50 mm^3)."""
    for seed in SEEDS:
        p = pair(task, seed)
        c = p.a.mesh.centroid
        for kind, v in DISPLACEMENTS[task]:
            if kind == "t":
                T = make_pose(translation=v)
            else:
                R = axis_angle_to_matrix(v, np.deg2rad(15.0))
                T = make_pose(R, c - R @ c)
            moved = p.a.mesh.copy().apply_transform(T)
            vol = intersection_volume(moved, p.b.mesh)
            assert vol > 5e-8, (task, seed, kind, v, vol)


def _mujoco_min_contact_dist(pieces_a, pieces_b, T_a=np.eye(4)) -> float:
    import mujoco

    spec = mujoco.MjSpec()
    for name, pieces, T in (("a", pieces_a, T_a), ("b", pieces_b, np.eye(4))):
        body = spec.worldbody.add_body(name=name)
        body.add_freejoint()
        for i, pc in enumerate(pieces):
            mesh = spec.add_mesh(name=f"{name}{i}")
            mesh.uservert = transform_points(T, pc.vertices).ravel().tolist()
            mesh.userface = np.asarray(pc.faces).ravel().tolist()
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=f"{name}{i}",
                contype=1 if name == "a" else 2,
                conaffinity=2 if name == "a" else 1,
            )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return min([data.contact[i].dist for i in range(data.ncon)], default=np.inf)


@pytest.mark.parametrize("task", TASKS)
def test_mujoco_collision_pieces_assembled(task):
    """The convex pieces, collided by MuJoCo, penetrate < 1 mm in the assembled pose and > 1 mm when A is 20 mm off."""
    p = pair(task, 0)
    assert _mujoco_min_contact_dist(p.a.collision, p.b.collision) > -0.001
    side = [0, 0, 0.02] if task == "plug" else [0.02, 0, 0]
    assert _mujoco_min_contact_dist(p.a.collision, p.b.collision, make_pose(translation=side)) < -0.001


# ------------------------------------------------------------ seeds and ranges


@pytest.mark.parametrize("task", TASKS)
def test_seeds_are_deterministic_and_distinct(task):
    p1, p2 = get_task(task).make_pair(3), get_task(task).make_pair(3)  # two generations, not the cache
    assert p1 is not p2
    for x, y in zip(_parts(p1), _parts(p2), strict=False):
        assert np.array_equal(x.mesh.vertices, y.mesh.vertices) and np.array_equal(x.mesh.faces, y.mesh.faces)
        for u, w in zip(x.collision, y.collision, strict=False):
            assert np.array_equal(u.vertices, w.vertices)
    assert p1.params == p2.params and p1.features == p2.features
    p3 = get_task(task).make_pair(4)
    assert p3.params != p1.params
    assert not np.allclose(p3.b.mesh.bounds, p1.b.mesh.bounds) or not np.allclose(p3.a.mesh.bounds, p1.a.mesh.bounds)


@pytest.mark.parametrize("task", TASKS)
def test_task_file_ranges_are_the_only_ranges(task):
    """The task file's [shape] gives every key of its family and nothing else; draws stay inside it."""
    spec = get_task(task)
    assert list(spec.shape_ranges) == list(get_family(spec.family).shape_keys)
    p = spec.make_pair(11)
    assert p.task == spec.name and p.shape_seed == 11
    adjusted = {"stem_length", "slot_depth", "socket_thickness"}  # may be raised for the grasp / hole depth (documented)
    for k, (lo, hi) in spec.shape_ranges.items():
        if k not in adjusted:
            assert lo <= p.params[k] <= hi


def test_plug_pairs_have_the_task_files_hole_clearance():
    """No generator default can disagree with the task file: the plug's holes are 0.3-0.6 mm per side."""
    spec = get_task("plug")
    lo, hi = spec.shape_ranges["hole_clearance"]
    for seed in SEEDS:
        f = pair("plug", seed).features
        assert lo - 1e-12 <= f.hole_half_x - f.pin_half_x <= hi + 1e-12


def test_ranges_validation():
    cup = dict(get_task("cup").shape_ranges)
    with pytest.raises(UnknownNameError, match="valid choices"):
        generate_pair("teapot", 0, cup)
    with pytest.raises(ConfigError, match="rim_radius"):
        generate_pair("cup", 0, {**cup, "rim_radius": [0.03, 0.04]})
    with pytest.raises(ConfigError, match="'height' has no range"):
        generate_pair("cup", 0, {k: v for k, v in cup.items() if k != "height"})
    for bad in ([0.11, 0.08], [0.1], ["a", "b"], [float("nan"), 0.1], [-0.1, 0.1], [True, False]):
        with pytest.raises(ConfigError, match="height"):
            generate_pair("cup", 0, {**cup, "height": bad})
    with pytest.raises(ConfigError):
        generate_pair("cup", -1, cup)
    # a narrowed range is honoured and leaves the other keys' draws alone
    base = generate_pair("cup", 5, cup)
    fixed = generate_pair("cup", 5, {**cup, "height": [0.1, 0.1]})
    assert fixed.params["height"] == 0.1
    assert all(fixed.params[k] == base.params[k] for k in base.params if k != "height")


# --------------------------------------------------------------------- CoACD cache


def _small_concave_mesh() -> trimesh.Trimesh:
    return union([box([0, 0, 0], [0.04, 0.01, 0.01]), box([0, 0, 0], [0.01, 0.04, 0.01])])  # an L


def test_coacd_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SIMASSEMBLY_CACHE", str(tmp_path))
    import coacd

    runs = []
    real_run = coacd.run_coacd
    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: runs.append(1) or real_run(*a, **k))
    mesh = _small_concave_mesh()
    first = convex_parts(mesh, threshold=0.05)
    assert first and all(pc.is_convex for pc in first)
    assert len(runs) == 1
    files = list((tmp_path / "coacd").glob("*.npz"))
    assert len(files) == 1 and not list((tmp_path / "coacd").glob("*.tmp"))
    second = convex_parts(mesh, threshold=0.05)
    assert len(runs) == 1  # a cache hit: CoACD did not run again
    assert len(second) == len(first)
    for u, w in zip(first, second, strict=False):
        assert np.array_equal(u.vertices, w.vertices) and np.array_equal(u.faces, w.faces)
    # a corrupt cache file is recomputed
    files[0].write_bytes(b"garbage")
    again = convex_parts(mesh, threshold=0.05)
    assert len(runs) == 2 and len(again) == len(first)
    # collision_parts: exact pieces when given, CoACD (cached) otherwise
    exact = Part("l", mesh, 0.1, collision=(mesh.convex_hull,))
    assert collision_parts(exact) == [exact.collision[0]]
    assert len(collision_parts(Part("l", mesh, 0.1))) == len(first)
    assert len(runs) == 2


# ------------------------------------------------------------------ rest physics


@pytest.mark.parametrize("task", TASKS)
def test_rest_pose_is_stable_in_mujoco(task):
    """A left in its rest pose (on the table or its stand) stays put for 0.5 s (< 2 mm, < 2 deg)."""
    import mujoco

    from simassembly.geometry import matrix_to_quat_wxyz, rotation_angle

    p = pair(task, 0)
    rp = p.rest_poses[0]
    spec = mujoco.MjSpec()
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    parts = [("a", p.a, rp.T_support_a, True)] + ([("stand", rp.stand, np.eye(4), False)] if rp.stand else [])
    for name, part, T, free in parts:
        body = spec.worldbody.add_body(name=name, pos=T[:3, 3].tolist(), quat=matrix_to_quat_wxyz(T[:3, :3]).tolist())
        if free:
            body.add_freejoint()
        density = part.mass / sum(pc.volume for pc in part.collision)
        for i, pc in enumerate(part.collision):
            mesh = spec.add_mesh(name=f"{name}{i}")
            mesh.uservert = np.asarray(pc.vertices).ravel().tolist()
            mesh.userface = np.asarray(pc.faces).ravel().tolist()
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{name}{i}", density=density, friction=[part.friction, 0.005, 0.0001]
            )
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    p0, R0 = data.body("a").xpos.copy(), data.body("a").xmat.reshape(3, 3).copy()
    for _ in range(int(0.5 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert np.linalg.norm(data.body("a").xpos - p0) < 0.002
    assert rotation_angle(R0.T @ data.body("a").xmat.reshape(3, 3)) < np.deg2rad(2.0)
