"""Property tests of the rotation/pose/symmetry module."""

import math

import numpy as np
import pytest

from simassembly.errors import ConfigError
from simassembly.geometry import (
    Symmetry,
    axis_angle_to_matrix,
    invert_pose,
    make_pose,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    random_rotation,
    relative_pose_error,
    rot_x,
    rot_z,
    rotation_angle,
    transform_points,
)


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def test_random_rotations_are_proper_and_uniform(rng):
    Rs = np.array([random_rotation(rng) for _ in range(4000)])
    assert np.allclose(np.einsum("nij,nkj->nik", Rs, Rs), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(Rs), 1.0)
    # uniform on SO(3): the mean of R is 0 and the angle density is (1 - cos)/pi, mean angle pi/2 + 2/pi
    assert np.abs(Rs.mean(0)).max() < 0.05
    angles = np.array([rotation_angle(R) for R in Rs])
    assert abs(angles.mean() - (math.pi / 2 + 2 / math.pi)) < 0.03


def test_quaternion_round_trip_and_sign(rng):
    for _ in range(100):
        R = random_rotation(rng)
        q = matrix_to_quat_wxyz(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        assert np.allclose(quat_wxyz_to_matrix(q), R, atol=1e-12)
        assert np.allclose(quat_wxyz_to_matrix(-q), R, atol=1e-12)


def test_quaternion_is_wxyz():
    q = matrix_to_quat_wxyz(rot_z(math.pi / 2))
    assert np.allclose(q, [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])


def test_pose_group_axioms(rng):
    for _ in range(50):
        A = make_pose(random_rotation(rng), rng.normal(size=3))
        B = make_pose(random_rotation(rng), rng.normal(size=3))
        assert np.allclose(A @ invert_pose(A), np.eye(4), atol=1e-12)
        assert np.allclose(invert_pose(A @ B), invert_pose(B) @ invert_pose(A), atol=1e-12)
        p = rng.normal(size=(5, 3))
        assert np.allclose(transform_points(invert_pose(A), transform_points(A, p)), p, atol=1e-12)


def test_rotation_angle_stable_at_corners():
    assert rotation_angle(np.eye(3)) == 0.0
    assert abs(rotation_angle(rot_x(1e-9)) - 1e-9) < 1e-15  # atan2 form keeps tiny angles
    assert abs(rotation_angle(rot_x(math.pi)) - math.pi) < 1e-12
    assert abs(rotation_angle(axis_angle_to_matrix([1, 1, 0], 2.0)) - 2.0) < 1e-12


def test_symmetry_from_annotation():
    cont = Symmetry.from_annotation({"rotation": {"z": 0}})
    assert np.allclose(cont.continuous_axis, [0, 0, 1]) and len(cont.discrete) == 1
    bread = Symmetry.from_annotation({"mirror": ["x", "y"]})
    assert len(bread.discrete) == 2  # identity and 180 deg about z
    assert any(np.allclose(S, rot_z(math.pi), atol=1e-12) for S in bread.discrete)
    four = Symmetry.from_annotation({"rotation": {"y": 4}})
    assert len(four.discrete) == 4
    for bad in ({"rotation": {"w": 2}}, {"mirror": ["q"]}, {"spin": []}, {"rotation": {"x": 0, "z": 0}}):
        with pytest.raises(ConfigError):
            Symmetry.from_annotation(bad)


def test_symmetric_rotation_error(rng):
    cont = Symmetry.from_annotation({"rotation": {"z": 0}})
    R = random_rotation(rng)
    # any turn about the symmetry axis costs nothing; a tilt costs its angle
    assert cont.rotation_error(R @ rot_z(1.234), R) < 1e-7
    assert abs(cont.rotation_error(R @ rot_x(0.3), R) - 0.3) < 1e-9
    bread = Symmetry.from_annotation({"mirror": ["x", "y"]})
    assert bread.rotation_error(R @ rot_z(math.pi), R) < 1e-7
    assert abs(bread.rotation_error(R @ rot_z(math.pi / 2), R) - math.pi / 2) < 1e-9
    none = Symmetry()
    assert abs(none.rotation_error(R @ rot_z(math.pi), R) - math.pi) < 1e-9


def test_symmetry_align_matches_error(rng):
    for annotation in ({"rotation": {"z": 0}}, {"mirror": ["x", "y"]}, {}):
        sym = Symmetry.from_annotation(annotation)
        for _ in range(20):
            R_true, R_est = random_rotation(rng), random_rotation(rng)
            aligned = sym.align(R_est, R_true)
            assert abs(rotation_angle(aligned.T @ R_est) - sym.rotation_error(R_est, R_true)) < 1e-6


def test_relative_pose_error():
    sym = Symmetry.from_annotation({"rotation": {"z": 0}})
    Tb = make_pose(rot_z(0.7), [0.5, -0.2, 0.0])
    t0, r0 = relative_pose_error(Tb, Tb, sym)
    assert abs(t0) < 1e-12 and abs(r0) < 1e-7  # zero up to rounding (arccos near 1)
    Ta = Tb @ make_pose(rot_x(math.radians(15)), [0.02, 0, 0])
    t, r = relative_pose_error(Ta, Tb, sym)
    assert abs(t - 0.02) < 1e-12 and abs(math.degrees(r) - 15) < 1e-9
