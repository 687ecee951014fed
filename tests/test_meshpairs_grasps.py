"""The 2F-85's grasp rules on parts built here from trimesh primitives: the pads' face and the fingertips' reach at a
grasp's opening (the fingers swing on an arc), the per-sample contact-normal test, and the lever arm of the loads A
meets in the hand (docs/guides/own_objects.md, "Grasps")."""

import math

import numpy as np
import pytest
import trimesh
from meshpairs_shapes import _box, _cyl, _union

from simassembly.geometry import make_pose, rot_z, transform_points
from simassembly.hardware import PAD_LENGTH
from simassembly.meshpairs import gripper
from simassembly.meshpairs.grasps import ARM_SLACK, CONE_SAFETY, antipodal_grasps, contact_quality, torque_arms
from simassembly.meshpairs.surface import sample_surface

DOWN = np.array([0.0, 0.0, -1.0])
CONE_MAX = CONE_SAFETY * math.atan(0.8)


def _knob_lid(knob_height: float = 0.020) -> trimesh.Trimesh:
    """A 5 mm disc 80 mm across with a knob 22 mm across and ``knob_height`` tall on top: the disc's top at z = 0."""
    return _union([_cyl(0.040, -0.005, 0.0), _cyl(0.011, -0.0005, knob_height, 48)])


def _top_down(yaw: float, z: float) -> np.ndarray:
    """T_a_tcp approaching straight down (TCP z = -z), closing along (cos yaw, sin yaw, 0), the TCP on the z axis at z."""
    y = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    return make_pose(np.column_stack([np.cross(y, DOWN), y, DOWN]), [0.0, 0.0, z])


def test_the_pads_slide_back_and_the_fingertips_reach_less_as_the_gripper_opens():
    assert gripper.finger_reach(0.080) < gripper.finger_reach(0.050) < gripper.finger_reach(0.020)
    assert gripper.finger_reach(0.020) == pytest.approx(0.0205, abs=0.0005)  # measured on the model: 20.6 mm at 18.6 mm
    assert gripper.finger_reach(0.085) == pytest.approx(0.0066, abs=0.0005)  # and 6.6 mm fully open
    z0, z1 = gripper.contact_band(0.024)
    assert z1 - z0 == pytest.approx(PAD_LENGTH - 2 * gripper.PAD_EDGE)
    assert z1 == pytest.approx(gripper.finger_reach(0.024) - gripper.PAD_EDGE)  # the pad is the farthest part ahead
    bands = gripper.opening_bands()
    assert bands[0][0] == gripper.MIN_GRASP_WIDTH and bands[-1][1] == pytest.approx(gripper.MAX_GRASP_WIDTH)
    assert all(a[1] == b[0] for a, b in zip(bands[:-1], bands[1:], strict=True))  # contiguous
    for w0, w1 in bands:  # within a band the contact band loses at most 3 mm to the pads' slide
        z0, z1 = gripper.contact_band(w0, w1)
        assert z1 - z0 >= PAD_LENGTH - 2 * gripper.PAD_EDGE - 0.0031


def test_a_knob_gets_a_grasp_from_straight_above_with_the_fingertips_clear_of_the_disc():
    """A 20 mm knob: a vertical grasp must reach down far enough to hold the knob, yet not so far that the fingertips
    meet the disc. A model that gives the pads the band they sweep at every opening (+-6 mm) and the fingertips their
    reach when closed has no such grasp."""
    lid = _knob_lid(0.020)
    s = sample_surface(lid, 12000)
    gs = antipodal_grasps(lid, lid.center_mass, 0.8, 12, approach_within=(DOWN, math.cos(math.radians(10.0))), sample=s)
    assert gs
    for g in gs:
        assert float(g.T_a_tcp[:3, 2] @ DOWN) > math.cos(math.radians(10.0))
        assert g.width == pytest.approx(0.022, abs=0.0015)  # across the knob
        assert np.linalg.norm(g.T_a_tcp[:2, 3]) < 0.003  # on its axis
        tips = transform_points(g.T_a_tcp, gripper.envelope_corners(g.width))[:, 2].min()
        assert tips > 0.0  # the fingertips above the disc's top
        cone, patch = contact_quality(s, g.T_a_tcp, g.width)
        assert cone < CONE_MAX and patch > 0.012  # the pads hold the knob's side over most of its height


def test_a_knob_too_short_for_the_fingertips_has_no_grasp_from_above():
    """The pads need MIN_PATCH (8 mm) of the knob with their tips above the disc: a 4 mm knob cannot give that."""
    lid = _knob_lid(0.004)
    gs = antipodal_grasps(lid, lid.center_mass, 0.8, 12, approach_within=(DOWN, math.cos(math.radians(10.0))),
                          sample=sample_surface(lid, 12000))
    assert gs == []


def test_a_hex_prism_is_held_across_its_flats_never_across_its_corners():
    """Across the corners the mean contact normal lies along the closing line (the two faces at an edge lean +-30
    degrees), so only the per-sample test refuses it."""
    hexagon = _cyl(0.017, 0.0, 0.016, sections=6)  # a corner on +x: flats face 30 + 60k degrees
    s = sample_surface(hexagon, 12000)
    across_flats = 2 * 0.017 * math.cos(math.radians(30.0))
    cone, patch = contact_quality(s, _top_down(math.radians(30.0), 0.012), across_flats)
    assert cone < math.radians(2.0) and patch > 0.006
    cone, _ = contact_quality(s, _top_down(0.0, 0.012), 2 * 0.017)
    assert cone > CONE_MAX  # refused
    gs = antipodal_grasps(hexagon, hexagon.center_mass, 0.8, 12, approach_within=(DOWN, math.cos(math.radians(10.0))), sample=s)
    assert gs
    for g in gs:  # each closing line within a few degrees of a flat's normal, and as wide as the flats
        yaw = math.degrees(math.atan2(g.T_a_tcp[1, 1], g.T_a_tcp[0, 1]))
        assert abs((yaw - 30.0 + 30.0) % 60.0 - 30.0) < 8.0, yaw
        assert g.width == pytest.approx(across_flats, abs=0.0015)


def test_the_torque_arm_is_the_loads_lever_about_the_closing_line():
    com = np.array([0.0, 0.0, 0.05])
    above = _top_down(0.0, 0.10)  # closing along x, 50 mm above the centre of mass
    aside = make_pose(above[:3, :3], [0.02, 0.0, 0.10])  # 20 mm to the side along the closing line: no lever
    ahead = make_pose(above[:3, :3] @ rot_z(math.pi / 2), [0.02, 0.0, 0.10])  # closing along y, 20 mm off: 20 mm lever
    arms = torque_arms(np.stack([above, aside, ahead]), com, [DOWN])
    assert arms == pytest.approx([0.0, 0.0, 0.02], abs=1e-9)
    side_load = torque_arms(above, com, [np.array([0.0, 1.0, 0.0])])  # a push along y, 50 mm below the closing line
    assert side_load == pytest.approx([0.05], abs=1e-9)
    assert torque_arms(np.stack([above, ahead]), com, []) == pytest.approx([0.0, 0.0])


def test_a_slice_inserted_downwards_is_held_near_the_line_of_its_push():
    """A slice 100 mm wide: with the insertion's push (down) as a load, no grasp is kept whose closing line passes
    more than the slack further from the push's line through the centre of mass than the best one's; without loads,
    grasps 30 mm and more off that line are among them."""
    slab = _box([-0.05, -0.008, 0.0], [0.05, 0.008, 0.10])
    s = sample_surface(slab, 12000)
    com = slab.center_mass
    within = (DOWN, math.cos(math.radians(61.0)))  # from above (as a pick on a stand would be), to keep it fast
    free = antipodal_grasps(slab, com, 0.8, 12, approach_within=within, sample=s)
    loaded = antipodal_grasps(slab, com, 0.8, 12, approach_within=within, sample=s, loads=[DOWN])
    assert free and loaded
    assert torque_arms(np.stack([g.T_a_tcp for g in free]), com, [DOWN]).max() > 0.03
    arms = torque_arms(np.stack([g.T_a_tcp for g in loaded]), com, [DOWN])
    assert arms == pytest.approx([g.arm for g in loaded], abs=1e-9)
    assert arms.max() <= arms.min() + ARM_SLACK + 1e-9
