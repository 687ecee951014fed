"""Each derived annotation of a mesh pair on its own, on meshes built here from trimesh primitives and booleans:
units and size, repair, mass, collision pieces, symmetry, insertion axis, grasps, rest poses and stands, the frame."""

import math

import numpy as np
import pytest
import trimesh
from meshpairs_shapes import _box, _cyl, _diff, _union, jar_and_lid, moved, ring_and_post, tile_and_recess

from simassembly.errors import ConfigError
from simassembly.geometry import Symmetry, axis_angle_to_matrix, make_pose, rot_x, transform_points
from simassembly.meshpairs import gripper
from simassembly.meshpairs.config import parse_pair_config
from simassembly.meshpairs.decompose import collision_pieces, exact_pieces, intrusion, is_convex
from simassembly.meshpairs.frame import canonical_frame, check_placement, choose_mount, transform_mesh
from simassembly.meshpairs.grasps import GraspCandidate, Plane, antipodal_grasps, contact_quality, grasp_clear
from simassembly.meshpairs.insertion import find_insertion
from simassembly.meshpairs.massprops import mass_properties
from simassembly.meshpairs.repair import repair_mesh
from simassembly.meshpairs.rest import POSE_ALLOWANCE, build_stand, choose_start, stable_poses, tipping_angle
from simassembly.meshpairs.surface import SurfaceDistance, sample_surface, winding_number
from simassembly.meshpairs.symmetry import detect_symmetry, given_symmetry, same_symmetry, symmetry_about
from simassembly.meshpairs.units import check_pair_extent, unit_scale


# ----------------------------------------------------------------------------- units and size
def test_a_pair_metres_wide_is_refused_with_the_unit_and_2by2_hints():
    with pytest.raises(ConfigError) as e:  # a pair modelled in millimetres, read as metres
        check_pair_extent(np.array([[0, 0, 0], [120.0, 80.0, 60.0]]), 1.0, "pair folder x")
    msg = str(e.value)
    assert "120 m across" in msg and 'unit = "mm" (12 cm across)' in msg and "scale = " in msg
    with pytest.raises(ConfigError, match="1.5 m across.*too large"):
        check_pair_extent(np.array([[0, 0, 0], [1.5, 0.4, 0.3]]), 1.0, "pair folder x")
    with pytest.raises(ConfigError) as e:  # exactly 3.0 units across: the 2BY2 normalisation is named
        check_pair_extent(np.array([[0, 0, 0], [3.0, 1.0, 1.0]]), 1.0, "pair folder x")
    assert "2BY2" in str(e.value) and "scale = 1/3" in str(e.value)


def test_a_sub_millimetre_pair_is_refused_and_a_10_cm_one_passes():
    with pytest.raises(ConfigError, match="too small"):
        check_pair_extent(np.array([[0, 0, 0], [0.0008, 0.0005, 0.0005]]), 1.0, "p")
    check_pair_extent(np.array([[0, 0, 0], [0.1, 0.05, 0.08]]), 1.0, "p")


def test_unit_and_scale_keys():
    assert unit_scale("mm", None, "p") == 0.001 and unit_scale(None, 0.25, "p") == 0.25 and unit_scale(None, None, "p") == 1.0
    with pytest.raises(ConfigError, match="not both"):
        unit_scale("mm", 0.001, "p")
    with pytest.raises(ConfigError, match="valid: m, cm, mm, in"):
        unit_scale("furlong", None, "p")


# ----------------------------------------------------------------------------- repair
def test_stl_style_triangle_soup_and_inverted_normals_are_repaired():
    box = trimesh.creation.box((0.04, 0.03, 0.02))
    soup = trimesh.Trimesh(box.triangles.reshape(-1, 3), np.arange(36).reshape(-1, 3), process=False)  # unmerged corners
    soup.invert()
    r = repair_mesh(soup, "part A")
    assert r.mesh.is_watertight and r.mesh.volume == pytest.approx(0.04 * 0.03 * 0.02, rel=1e-9)
    assert any("merged" in n for n in r.notes) and any("outward" in n for n in r.notes)


def test_a_missing_triangle_is_filled_but_an_open_surface_and_a_non_manifold_one_are_refused():
    box = trimesh.creation.box((0.04, 0.03, 0.02))
    holed = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    assert repair_mesh(holed, "A").mesh.is_watertight
    tube = trimesh.creation.cylinder(0.02, 0.05, sections=48)
    open_tube = trimesh.Trimesh(tube.vertices, tube.faces[np.abs(tube.face_normals[:, 2]) < 0.5], process=False)  # no caps
    with pytest.raises(ConfigError, match="open"):
        repair_mesh(open_tube, "part B (b.stl)")
    a, c = trimesh.creation.box((0.02, 0.02, 0.02)), trimesh.creation.box((0.02, 0.02, 0.02))
    c.apply_translation([0.02, 0.02, 0.0])  # two cubes sharing one edge
    two = trimesh.util.concatenate([a, c])
    two.merge_vertices()
    with pytest.raises(ConfigError, match="non-manifold"):
        repair_mesh(two, "part A")
    with pytest.raises(ConfigError, match="empty"):
        repair_mesh(trimesh.Trimesh(), "part A")


# ----------------------------------------------------------------------------- mass
def test_mass_and_inertia_from_density_or_given_mass():
    box = trimesh.creation.box((0.04, 0.03, 0.02))
    p = mass_properties(box, density=1000.0)
    assert p.mass == pytest.approx(1000.0 * 0.04 * 0.03 * 0.02)
    expected = p.mass / 12.0 * np.array([0.03**2 + 0.02**2, 0.04**2 + 0.02**2, 0.04**2 + 0.03**2])
    assert np.allclose(np.diag(p.inertia), expected, rtol=1e-9)
    q = mass_properties(box, mass=0.5)
    assert q.mass == pytest.approx(0.5) and q.density == pytest.approx(0.5 / box.volume)
    with pytest.raises(ConfigError, match="not both"):
        mass_properties(box, density=1000.0, mass=0.5)


# ----------------------------------------------------------------------------- surface queries
def test_winding_number_and_exact_distance():
    box = trimesh.creation.box((0.02, 0.02, 0.02))
    w = winding_number(np.array([[0, 0, 0], [0.05, 0, 0], [0.009, 0.009, 0.009]]), box)
    assert np.allclose(w, [1, 0, 1], atol=1e-6)
    d = SurfaceDistance(box)(np.array([[0.03, 0.0, 0.0], [0.0, 0.0, 0.0], [0.02, 0.02, 0.0]]))
    assert np.allclose(d, [0.02, 0.01, math.hypot(0.01, 0.01)], atol=1e-9)


# ----------------------------------------------------------------------------- collision pieces
def test_a_pocketed_block_is_cut_into_exact_convex_pieces():
    block = _diff(_box([-0.05, -0.04, 0.0], [0.05, 0.04, 0.03]), [_box([-0.02, -0.01, 0.01], [0.02, 0.01, 0.05])])
    pieces = exact_pieces(block)
    assert pieces is not None and len(pieces) == 5
    assert all(p.is_convex and p.is_watertight for p in pieces)
    assert sum(p.volume for p in pieces) == pytest.approx(block.volume, rel=1e-4)
    tile, base = tile_and_recess()
    res = collision_pieces(base, tile)
    assert res.method == "exact" and intrusion(res.pieces, tile) == 0.0
    assert collision_pieces(tile, base).method == "convex" and is_convex(tile)


# ----------------------------------------------------------------------------- symmetry
@pytest.mark.parametrize(("mesh", "continuous", "n_discrete"), [
    (lambda: trimesh.creation.cylinder(0.02, 0.05, sections=48), True, 2),  # turns about z + a flip
    (lambda: trimesh.creation.cone(0.02, 0.05, sections=48), True, 1),
    (lambda: trimesh.creation.box((0.03, 0.02, 0.01)), False, 4),  # three half turns
    (lambda: trimesh.creation.cylinder(0.02, 0.01, sections=6), False, 12),  # hexagonal prism: 6-fold + 6 flips
])
@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_symmetry_of_primitives(mesh, continuous, n_discrete):
    d = detect_symmetry(mesh())
    assert (d.continuous is continuous) and len(d.rotations) == n_discrete, d.describe()


def test_a_small_bump_breaks_a_symmetry_and_an_off_axis_part_keeps_none_about_the_origin():
    box = _union([_box([-0.015, -0.01, -0.005], [0.015, 0.01, 0.005]), _box([0.01, 0.005, 0.004], [0.014, 0.009, 0.008])])
    assert detect_symmetry(box).axis is None
    post = _cyl(0.01, 0.0, 0.05)
    d = detect_symmetry(post)
    sym, notes = symmetry_about(d, np.array([0.03, 0.0, 0.0]))  # the origin 30 mm off the post's axis
    assert sym.continuous_axis is None and notes
    sym0, notes0 = symmetry_about(d, np.array([0.0, 0.0, 0.0]))
    assert sym0.continuous_axis is not None and same_symmetry(sym0, Symmetry(continuous_axis=np.array([0.0, 0.0, 1.0])))


def test_a_given_symmetry_is_checked_against_the_mesh():
    box = trimesh.creation.box((0.03, 0.02, 0.01))
    d = given_symmetry(box, [(np.array([0.0, 0.0, 1.0]), 2)], "part A")
    assert len(d.rotations) == 2
    with pytest.raises(ConfigError, match="does not hold"):
        given_symmetry(box, [(np.array([0.0, 0.0, 1.0]), 4)], "part A")


# ----------------------------------------------------------------------------- insertion axis
@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
@pytest.mark.parametrize("build", [jar_and_lid, ring_and_post, tile_and_recess])
def test_insertion_axis_of_each_fixture_is_straight_down(build):
    a, b = build()
    pa, pb = collision_pieces(a, b).pieces, collision_pieces(b, a).pieces
    ins = find_insertion(pa, pb, a, b)
    assert float(ins.insertion @ [0, 0, -1]) > math.cos(math.radians(1.0)), ins
    assert 0.0 < ins.clearance < 0.005 and ins.travel > 0.005


def test_insertion_axis_follows_the_pair_when_it_is_turned_and_a_blocked_axis_is_refused():
    a, b = tile_and_recess()
    R = axis_angle_to_matrix([1.0, 1.0, 0.0], 1.1)
    T = make_pose(R, [0.1, -0.2, 0.05])
    a2, b2 = moved(a, T), moved(b, T)
    pa, pb = collision_pieces(a2, b2).pieces, collision_pieces(b2, a2).pieces
    ins = find_insertion(pa, pb, a2, b2)
    assert float(ins.insertion @ (R @ [0, 0, -1.0])) > math.cos(math.radians(1.0))
    with pytest.raises(ConfigError, match="cannot come out"):
        find_insertion(pa, pb, a2, b2, given=R @ [1.0, 0.0, 0.0])  # sideways: the recess walls block it


# ----------------------------------------------------------------------------- grasps
@pytest.mark.slow  # derives whole pairs: seconds each
def test_grasps_on_a_block_fit_the_stroke_and_clear_what_they_must():
    block = _box([-0.025, -0.015, 0.0], [0.025, 0.015, 0.04])
    gs = antipodal_grasps(block, block.center_mass, 0.8, max_grasps=20)
    assert gs and all(gripper.MIN_GRASP_WIDTH <= g.width <= gripper.MAX_GRASP_WIDTH for g in gs)
    assert all(min(abs(g.width - 0.03), abs(g.width - 0.04), abs(g.width - 0.05)) < 0.003 for g in gs)
    s = sample_surface(block, 20000)
    for g in gs[:5]:  # the TCP frame is rigid and the pads' contacts are faces along the closing line
        R = g.T_a_tcp[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
        cone, patch = contact_quality(s, g.T_a_tcp, g.width)
        assert cone < math.radians(5) and patch > 0.004
    wall = np.array([[x, 0.05, z] for x in np.linspace(-0.1, 0.1, 21) for z in np.linspace(-0.05, 0.15, 21)])
    clear = antipodal_grasps(block, block.center_mass, 0.8, 20, obstacles=wall, planes=[Plane(np.array([0, 0, 1.0]), 0.0)])
    assert clear and all(grasp_clear(wall, g.T_a_tcp, g.width) for g in clear)
    for g in clear:  # the whole gripper above z = 0
        assert transform_points(g.T_a_tcp, gripper.envelope_corners(g.width))[:, 2].min() >= 0.0


@pytest.mark.slow  # derives whole pairs: seconds each
def test_a_ball_has_no_grasp_it_could_turn_in_and_a_wide_box_none_within_the_stroke():
    ball = trimesh.creation.icosphere(4, 0.02)
    assert antipodal_grasps(ball, np.zeros(3), 0.8, sample=sample_surface(ball, 8000)) == []
    cube = trimesh.creation.box((0.1, 0.1, 0.1))
    assert antipodal_grasps(cube, np.zeros(3), 0.8, sample=sample_surface(cube, 8000)) == []


# ----------------------------------------------------------------------------- rest poses and stands
def test_stable_poses_merge_symmetric_equivalents_and_measure_tipping():
    cyl = _cyl(0.015, 0.0, 0.06)
    poses = stable_poses(cyl, cyl.center_mass, Symmetry.from_annotation({"rotation": {"z": 0}, "mirror": ["x", "y"]}))
    ups = [p.T_support_a[:3, :3].T @ [0, 0, 1.0] for p in poses]
    assert any(abs(u[2]) > 0.99 for u in ups)  # standing (either end: one class)
    assert any(abs(u[2]) < 0.01 for u in ups)  # lying (every roll: one class)
    standing = next(p for p, u in zip(poses, ups, strict=True) if abs(u[2]) > 0.99)
    assert math.degrees(standing.tip) == pytest.approx(math.degrees(math.atan2(0.015, 0.03)), abs=1.0)
    slab = _box([-0.05, -0.05, 0.0], [0.05, 0.05, 0.01])
    assert tipping_angle(slab, np.eye(4), slab.center_mass) > math.radians(80)


@pytest.mark.slow  # derives whole pairs: seconds each
def test_a_part_that_stands_steady_starts_on_the_table():
    a, b = tile_and_recess()
    pts = sample_surface(b, 3000, 1).points
    obstacles = np.vstack([pts - s * np.array([0, 0, 1.0]) for s in (0.0, 0.02, 0.07)])
    start = choose_start(a, a.center_mass, Symmetry(), 0.8, obstacles, [Plane(np.array([0, 0, 1.0]), 0.0)])
    assert start.rest_poses and all(r.stand is None for r in start.rest_poses) and start.grasps


@pytest.mark.slow  # derives whole pairs: seconds each
def test_a_slice_too_thin_to_stand_gets_a_stand_that_holds_it():
    slab = _box([-0.045, -0.006, 0.0], [0.045, 0.006, 0.09])  # 12 mm thick: tips at 4 deg standing
    start = choose_start(slab, slab.center_mass, Symmetry(), 0.8, np.zeros((0, 3)), [Plane(np.array([0, 0, 1.0]), 0.0)])
    (rest,) = start.rest_poses
    assert rest.stand is not None and start.grasps
    stand = rest.stand
    assert stand.mesh.is_watertight and all(p.is_convex for p in stand.collision)
    placed = transform_points(rest.T_support_a, slab.vertices)
    assert placed[:, 2].min() > 0.0  # lifted off the table
    top = max(p.bounds[1][2] for p in stand.collision)
    assert top > placed[:, 2].min() + 0.005  # the cradle's walls rise beside A's lower part
    inside = winding_number(sample_surface(stand.mesh, 3000).points, transform_mesh(slab, rest.T_support_a))
    assert (inside < 0.5).all()  # the stand does not cut into A


# ----------------------------------------------------------------------------- mount and frame
def test_a_stand_leaves_room_for_a_pose_estimate_that_is_off():
    """A rod lying on a stand, picked from above at its middle: with the allowance, the gripper moved 15 mm along the
    rod, across it or deeper meets neither the stand's cradle nor the table; a stand made without it is in the way."""
    rod = _cyl(0.006, -0.06, 0.06)
    rod.apply_transform(make_pose(axis_angle_to_matrix([0, 1.0, 0], math.pi / 2), [0, 0, 0.006]))  # along x, on z = 0
    down, across = np.array([0, 0, -1.0]), np.array([0, 1.0, 0])
    grasp = GraspCandidate(make_pose(np.column_stack([np.cross(across, down), across, down]), [0, 0, 0.006]), 0.012, 1.0, 0.0)
    a = POSE_ALLOWANCE

    def clear(stand) -> bool:
        surface = sample_surface(stand.part.mesh, 20000).points
        T_support_tcp = stand.T_support_a @ grasp.T_a_tcp
        for offset in [(dx, dy, dz) for dx in (-a, 0, a) for dy in (-a, 0, a) for dz in (0, a)]:
            T = T_support_tcp @ make_pose(translation=offset)
            if gripper.points_in_envelope(transform_points(np.linalg.inv(T), surface), grasp.width).any():
                return False
            if transform_points(T, gripper.envelope_corners(grasp.width))[:, 2].min() < 0.0:
                return False
        return True

    roomy = build_stand(rod, rod.center_mass, [grasp], Symmetry(), np.eye(4), allowance=a)
    tight = build_stand(rod, rod.center_mass, [grasp], Symmetry(), np.eye(4), allowance=0.0)
    assert roomy is not None and tight is not None
    assert clear(roomy) and not clear(tight)
    assert roomy.T_support_a[2, 3] == pytest.approx(tight.T_support_a[2, 3] + a, abs=0.001)  # lifted by the allowance


def test_a_pair_modelled_upside_down_or_sideways_is_reframed():
    a, b = jar_and_lid()
    flip = make_pose(rot_x(math.pi), [0.0, 0.0, 0.3])  # the file has the jar upside down, the lid below it
    a2, b2 = moved(a, flip), moved(b, flip)
    assert choose_mount(np.array([0.0, 0.0, -1.0])) == "table"
    f = canonical_frame(a2, b2, np.array([0.0, 0.0, -1.0]), "table")
    ca, cb = transform_mesh(a2, f.T_canon_file), transform_mesh(b2, f.T_canon_file)
    assert cb.bounds[0][2] == pytest.approx(0.0, abs=1e-9) and ca.bounds[0][2] > cb.bounds[0][2]
    check_placement(ca, cb, cb.center_mass, "table", "p")
    side = make_pose(axis_angle_to_matrix([0, 1, 0], math.pi / 2))  # the lid comes off along +x: a wall mount
    assert choose_mount(side[:3, :3] @ [0, 0, 1.0]) == "wall"
    f = canonical_frame(moved(a, side), moved(b, side), side[:3, :3] @ [0, 0, 1.0], "wall")
    cb = transform_mesh(moved(b, side), f.T_canon_file)
    assert cb.bounds[0][1] == pytest.approx(0.0, abs=1e-9)  # B's back on the wall plane y = 0


def test_a_part_that_reaches_the_table_when_assembled_is_refused():
    post = _cyl(0.008, 0.0, 0.06)
    sleeve = _diff(_cyl(0.015, 0.0, 0.02), [_cyl(0.01, -0.01, 0.03)])  # down to the table, not resting on the post
    with pytest.raises(ConfigError, match="resting on B"):
        check_placement(sleeve, post, post.center_mass, "table", "p")


# ----------------------------------------------------------------------------- pair.toml
def test_pair_toml_is_validated_completely():
    cfg = parse_pair_config('unit = "mm"\nmount = "wall"\ninsertion_axis = [0, -2, 0]\n[a]\nmass = 0.05\n'
                            'symmetry = {axis = [0, 1, 0], order = 2}\n[tolerances]\nseat_mm = 2\n', "pair.toml")
    assert cfg.unit == "mm" and cfg.mount == "wall" and cfg.insertion_axis == (0.0, -1.0, 0.0) and cfg.a.mass == 0.05
    assert cfg.a.symmetry.generators == (((0.0, 1.0, 0.0), 2),) and cfg.seat_tolerance == pytest.approx(0.002)
    with pytest.raises(ConfigError) as e:
        parse_pair_config('units = "mm"\nmount = "ceiling"\n[a]\nmass = -1\ncolour = [1, 0, 0]\n'
                          'symmetry = {axis = [0, 0, 0], order = 3}\n', "pair.toml")
    msg = str(e.value)
    for fragment in ("units", "valid: unit", "mount = 'ceiling'", "a.mass = -1", "colour", "a.symmetry.axis"):
        assert fragment in msg, fragment
    assert "5 problems" in msg


# ----------------------------------------------------------------------------- layering
def test_meshpairs_sits_beside_families():
    """meshpairs imports the floors below it (errors, outputs, hardware, geometry) and families only: never sim, control,
    eval, tasks or a front end."""
    import pathlib

    from test_layout import FRONT_ENDS, ROOT, _imports, _module_name

    modules = {_module_name(p) for p in ROOT.rglob("*.py")}
    allowed = ("simassembly.errors", "simassembly.outputs", "simassembly.hardware", "simassembly.geometry", "simassembly.families",
               "simassembly.meshpairs")
    for path in sorted(pathlib.Path(ROOT, "meshpairs").glob("*.py")):
        deps = _imports(path, modules)
        bad = {d for d in deps if not d.startswith(allowed) or d in {f"simassembly.{n}" for n in FRONT_ENDS}}
        assert not bad, (path.name, bad)
    assert "simassembly.meshpairs" not in " ".join(_imports(pathlib.Path(ROOT, "families", "mesh.py"), modules))


def test_the_gripper_boxes_hold_the_2f85_at_every_opening_wider_than_the_grasp():
    """Every collision geom of the gripper, at every opening from a part's width to fully open, lies in the boxes
    that grasp checks use (meshpairs/gripper.py), and the pads' inner faces are at +-gap/2. At every opening the
    pads span gripper.pad_centre_z +- half their length along the approach, and nothing reaches further ahead."""
    import mujoco

    from simassembly.sim import robot

    m = robot.robot_spec().compile()
    d = mujoco.MjData(m)
    ids = robot.RobotIds.from_model(m)
    tcp = m.site(robot.TCP_SITE).id

    def geom_points(g):
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            k = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[k] : m.mesh_vertadr[k] + m.mesh_vertnum[k]]
        else:  # a box
            sx, sy, sz = m.geom_size[g]
            v = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
        return v @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]

    from simassembly.hardware import PAD_HALF_LENGTH

    for q in np.linspace(0.0, 0.8, 23):
        d.qpos[ids.gripper_qpos_adr] = q
        d.qpos[ids.mimic_qpos_adr] = ids.mimic_multipliers * q
        mujoco.mj_forward(m, d)
        gap = ids.pad_gap(m, d)
        R, t = d.site_xmat[tcp].reshape(3, 3), d.site_xpos[tcp]
        for name in ("left_pad", "right_pad"):
            z = ((geom_points(m.geom(name).id) - t) @ R)[:, 2]
            assert z.min() == pytest.approx(gripper.pad_centre_z(gap) - PAD_HALF_LENGTH, abs=3e-4), (gap, name)
            assert z.max() == pytest.approx(gripper.pad_centre_z(gap) + PAD_HALF_LENGTH, abs=3e-4), (gap, name)
        ahead = max(((geom_points(m.geom(n).id) - t) @ R)[:, 2].max() for n in robot.gripper_geom_names(m))
        assert ahead <= gripper.finger_reach(gap) + 1e-4, gap
    for width in (0.01, 0.03, 0.06):
        for q in np.linspace(0.0, 0.8, 17):
            d.qpos[ids.gripper_qpos_adr] = q
            d.qpos[ids.mimic_qpos_adr] = ids.mimic_multipliers * q
            mujoco.mj_forward(m, d)
            if ids.pad_gap(m, d) < width:
                continue
            R, t = d.site_xmat[tcp].reshape(3, 3), d.site_xpos[tcp]
            for name in robot.gripper_geom_names(m):
                p = (geom_points(m.geom(name).id) - t) @ R
                assert gripper.points_in_envelope(p, width, margin=0.001).all(), (width, q, name)
