"""Tests of the UR5e + 2F-85 model: kinematics, gripper stroke, grasp holding, speed."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
import pytest

from simassembly import geometry as geo
from simassembly import hardware
from simassembly.errors import SimAssemblyError
from simassembly.sim import robot

# UR5e published DH parameters (Universal Robots), standard convention.
DH_D = np.array([0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996])
DH_A = np.array([0.0, -0.425, -0.3922, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])

# TCP pointing down (approach = world -z), closing line along world y.
R_DOWN = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


def dh_flange_pose(q: np.ndarray) -> np.ndarray:
    """T_world_flange from the DH chain; the DH base is the URDF base_link turned pi about z."""
    T = geo.make_pose(geo.rot_z(np.pi))
    for qi, d, a, alpha in zip(q, DH_D, DH_A, DH_ALPHA, strict=True):
        T = T @ geo.make_pose(geo.rot_z(qi), [0, 0, d]) @ geo.make_pose(geo.rot_x(alpha), [a, 0, 0])
    return T


def site_pose(data: mujoco.MjData, site: int) -> np.ndarray:
    return geo.make_pose(data.site_xmat[site].reshape(3, 3), data.site_xpos[site])


def build_scene(box: bool) -> tuple[mujoco.MjModel, mujoco.MjData, robot.RobotIds]:
    """Robot + table (top at z=0) + light, optionally a 0.3 kg box of 40x40x80 mm."""
    spec = robot.robot_spec()
    wb = spec.worldbody
    wb.add_light(pos=[0.5, 0.0, 2.0], dir=[0, 0, -1])
    wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.8, 0.8, 0.02], pos=[0.3, 0.0, -0.02])
    if box:
        b = wb.add_body(name="box", pos=[0.5, -0.2, 0.04])
        b.add_freejoint()
        b.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.02, 0.04], mass=0.3, rgba=[0.8, 0.3, 0.2, 1])
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(robot.HOME_KEY).id)
    mujoco.mj_forward(model, data)
    return model, data, robot.RobotIds.from_model(model)


def solve_ik(model, ids, T_target, q0, iters=200) -> np.ndarray:
    """Damped least squares on the tcp site (position + orientation); test helper only."""
    data = mujoco.MjData(model)
    q = np.array(q0, dtype=float)
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for _ in range(iters):
        data.qpos[ids.arm_qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        R = data.site_xmat[ids.tcp_site].reshape(3, 3)
        err = np.concatenate([T_target[:3, 3] - data.site_xpos[ids.tcp_site], geo.matrix_to_rotvec(T_target[:3, :3] @ R.T)])
        if np.linalg.norm(err) < 1e-9:
            break
        mujoco.mj_jacSite(model, data, jp, jr, ids.tcp_site)
        J = np.vstack([jp, jr])[:, ids.arm_dof_adr]
        q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
    assert np.linalg.norm(err) < 1e-6, f"IK did not converge: {err}"
    return q


def min_jerk(q0, q1, duration, t):
    """Position [rad] and velocity [rad/s] of a min-jerk segment at time t."""
    s = np.clip(t / duration, 0.0, 1.0)
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    v = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    return q0 + (q1 - q0) * p, (q1 - q0) * v


def no_warnings(data) -> bool:
    return all(w.number == 0 for w in data.warning)


@dataclass
class HoldRun:
    slip: float = 0.0  # [m] max change of the box position in the TCP frame after grasp
    tcp_travel: float = 0.0  # [m] straight-line TCP displacement of the fast move
    mimic_err: float = 0.0  # [rad] max |q_follower - mult * finger_joint|
    range_violation: float = 0.0  # [rad] max excursion of a gripper joint beyond its range
    asym: float = 0.0  # [m] max |left - right| pad distance from the TCP plane
    grip_force: float = 0.0  # [N] mean normal force on one pad while holding
    finite: bool = True
    warnings: bool = False
    us_per_step: float = 0.0
    log: list = field(default_factory=list)


@pytest.fixture(scope="module")
def hold_run() -> HoldRun:
    """Grasp the box from above, lift 10 cm, then move it 0.4 m in 0.5 s and hold still."""
    model, data, ids = build_scene(box=True)
    box = model.body("box").id
    box_xy = data.xpos[box][:2].copy()
    grasp_z = 0.06  # TCP 20 mm below the box top: the pads cover its upper half
    poses = {
        "above": geo.make_pose(R_DOWN, [*box_xy, grasp_z + 0.12]),
        "grasp": geo.make_pose(R_DOWN, [*box_xy, grasp_z]),
        "lift": geo.make_pose(R_DOWN, [*box_xy, grasp_z + 0.10]),
        "far": geo.make_pose(R_DOWN, [box_xy[0], box_xy[1] + 0.4, grasp_z + 0.10]),
    }
    q = {}
    q_prev = robot.HOME_QPOS
    for k, T in poses.items():
        q[k] = q_prev = solve_ik(model, ids, T, q_prev)

    data.qpos[ids.arm_qpos_adr] = q["above"]
    data.ctrl[ids.arm_actuators] = q["above"]
    ids.set_gripper_qpos(data, 0.0)
    data.ctrl[ids.gripper_actuator] = robot.GRIPPER_OPEN
    mujoco.mj_forward(model, data)

    run = HoldRun()
    dt = model.opt.timestep
    gripper_jnts = [model.joint(robot.GRIPPER_JOINT).id] + [model.joint(n).id for n in robot.GRIPPER_MIMIC]
    rng_lo = model.jnt_range[gripper_jnts, 0]
    rng_hi = model.jnt_range[gripper_jnts, 1]

    def step_for(seconds, q_from=None, q_to=None, move_time=None, grip=None, measure=None):
        n = int(round(seconds / dt))
        spent = 0.0
        for i in range(n):
            if q_from is not None:
                qd, vd = min_jerk(q_from, q_to, move_time, (i + 1) * dt)
                data.ctrl[ids.arm_actuators] = ids.servo_ctrl(model, qd, vd)
            if grip is not None:
                data.ctrl[ids.gripper_actuator] = grip
            t0 = time.perf_counter()
            mujoco.mj_step(model, data)
            spent += time.perf_counter() - t0
            if measure is not None:
                measure()
        return spent / max(n, 1)

    def box_in_tcp():
        return geo.invert_pose(site_pose(data, ids.tcp_site))[:3, :3] @ (data.xpos[box] - data.site_xpos[ids.tcp_site])

    step_for(0.3)
    step_for(0.8, q["above"], q["grasp"], 0.8)
    step_for(1.0, grip=robot.GRIPPER_CLOSED)
    p_ref = box_in_tcp()
    force = []

    def measure():
        qf = data.qpos[ids.gripper_qpos_adr]
        run.mimic_err = max(run.mimic_err, np.max(np.abs(data.qpos[ids.mimic_qpos_adr] - ids.mimic_multipliers * qf)))
        qg = data.qpos[model.jnt_qposadr[gripper_jnts]]
        run.range_violation = max(run.range_violation, np.max(np.maximum(rng_lo - qg, qg - rng_hi)))
        R_tcp = data.site_xmat[ids.tcp_site].reshape(3, 3)
        yl, yr = (R_tcp.T @ (data.geom_xpos[g] - data.site_xpos[ids.tcp_site]) for g in ids.pad_geoms)
        run.asym = max(run.asym, abs(yl[1] + yr[1]))
        run.slip = max(run.slip, np.linalg.norm(box_in_tcp() - p_ref))
        run.finite &= bool(np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel)))

    step_for(0.6, q["grasp"], q["lift"], 0.6, measure=measure)
    p_start = data.site_xpos[ids.tcp_site].copy()
    run.us_per_step = 1e6 * step_for(0.5, q["lift"], q["far"], 0.5, measure=measure)
    run.tcp_travel = float(np.linalg.norm(data.site_xpos[ids.tcp_site] - p_start))

    def measure_force():
        measure()
        f6 = np.zeros(6)
        total = 0.0
        for c in range(data.ncon):
            con = data.contact[c]
            if ids.pad_geoms[0] in (con.geom1, con.geom2) and box in (model.geom_bodyid[con.geom1], model.geom_bodyid[con.geom2]):
                mujoco.mj_contactForce(model, data, c, f6)
                total += f6[0]
        force.append(total)

    step_for(0.6, measure=measure_force)
    run.grip_force = float(np.mean(force))
    run.warnings = not no_warnings(data)
    return run


# ---------------------------------------------------------------------------------------------


def test_model_compiles_with_names_and_home_key():
    model, data, ids = build_scene(box=False)
    assert model.nu == 7 and model.opt.timestep == pytest.approx(0.002)
    assert [model.actuator(i).name for i in ids.arm_actuators] == list(robot.ARM_ACTUATORS)
    np.testing.assert_allclose(data.qpos[ids.arm_qpos_adr], robot.HOME_QPOS)
    np.testing.assert_allclose(data.ctrl[ids.arm_actuators], robot.HOME_QPOS)
    assert data.ctrl[ids.gripper_actuator] == robot.GRIPPER_OPEN
    names = robot.gripper_geom_names(model)
    assert set(robot.PAD_GEOMS) <= set(names) and len(names) == 11  # base + 4 links a side + 2 pads
    assert all(model.geom(n).contype for n in names)
    bodies = robot.robot_body_names(model)
    assert bodies[0] == "base" and "wrist_3_link" in bodies and "right_inner_finger" in bodies
    assert "table" not in robot.gripper_geom_names(model)
    np.testing.assert_allclose(
        model.jnt_actfrcrange[[model.joint(j).id for j in robot.ARM_JOINTS]][:, 1], [150, 150, 150, 28, 28, 28]
    )


def test_home_pose_points_down_in_front():
    model, data, ids = build_scene(box=False)
    T = site_pose(data, ids.tcp_site)
    assert T[0, 3] > 0.3 and T[2, 3] > 0.2, T[:3, 3]
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-9)  # approach straight down
    # tcp y runs from the left pad to the right pad
    left, right = (data.geom_xpos[g] for g in ids.pad_geoms)
    assert np.dot(right - left, T[:3, 1]) > 0.08
    np.testing.assert_allclose(np.cross(T[:3, 1], T[:3, 2]), T[:3, 0], atol=1e-9)
    # tcp halfway between the pads and in line with them
    mid = geo.transform_points(geo.invert_pose(T), ((left + right) / 2)[None])[0]
    np.testing.assert_allclose(mid[:2], 0, atol=1e-6)


def test_no_robot_self_collision_but_world_contacts():
    model, _, _ = build_scene(box=False)
    robot_bodies = {model.body(n).id for n in robot.robot_body_names(model)}
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in robot_bodies]
    table = model.geom("table").id
    collidable = [g for g in geoms if model.geom_contype[g] or model.geom_conaffinity[g]]
    assert len(collidable) >= 20
    for g1 in collidable:
        assert (model.geom_contype[g1] & model.geom_conaffinity[table]) or (
            model.geom_contype[table] & model.geom_conaffinity[g1]
        )
        for g2 in collidable:
            assert not (model.geom_contype[g1] & model.geom_conaffinity[g2])


def test_flange_fk_matches_dh():
    model, data, ids = build_scene(box=False)
    rng = np.random.default_rng(0)
    qs = [robot.HOME_QPOS] + [rng.uniform(-np.pi, np.pi, 6) for _ in range(10)]
    worst_p, worst_r = 0.0, 0.0
    for q in qs:
        data.qpos[ids.arm_qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        T_mj, T_dh = site_pose(data, ids.flange_site), dh_flange_pose(q)
        worst_p = max(worst_p, np.linalg.norm(T_mj[:3, 3] - T_dh[:3, 3]))
        worst_r = max(worst_r, geo.rotation_angle(T_mj[:3, :3].T @ T_dh[:3, :3]))
    print(f"\nflange FK vs DH: {worst_p * 1e3:.2e} mm, {np.degrees(worst_r):.2e} deg")
    assert worst_p < 1e-3 and np.degrees(worst_r) < 0.1


def test_opening_table_matches_kinematics():
    model, data, ids = build_scene(box=False)
    for q, gap in zip(hardware.OPENING_TABLE_JOINT, hardware.OPENING_TABLE_GAP, strict=True):
        ids.set_gripper_qpos(data, q)
        mujoco.mj_kinematics(model, data)
        assert ids.pad_gap(model, data) == pytest.approx(gap, abs=2e-6)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = data.site_xmat[ids.tcp_site].reshape(3, 3), data.site_xpos[ids.tcp_site]
        pads_in_tcp = [T[:3, :3].T @ (data.geom_xpos[g] - T[:3, 3]) for g in ids.pad_geoms]
        assert robot.pad_depth_for_opening(gap) == pytest.approx(np.mean(pads_in_tcp, axis=0)[2], abs=2e-5)


def test_ctrl_for_opening_is_monotone_and_clamps():
    w = np.linspace(0.0, 0.1, 101)
    c = np.array([robot.ctrl_for_opening(x) for x in w])
    assert np.all(np.diff(c) <= 0) and c[0] == robot.GRIPPER_CLOSED and c[-1] == robot.GRIPPER_OPEN
    with pytest.raises(SimAssemblyError, match="-0.01"):
        robot.ctrl_for_opening(-0.01)


def test_gripper_stroke_and_opening_commands():
    model, data, ids = build_scene(box=False)
    gaps = {}
    speed = 0.0
    for name, ctrl in [("open", robot.GRIPPER_OPEN), ("closed", robot.GRIPPER_CLOSED)] + [
        (w, robot.ctrl_for_opening(w)) for w in (0.02, 0.04, 0.07)
    ]:
        data.ctrl[ids.gripper_actuator] = ctrl
        prev = ids.pad_gap(model, data)
        for _ in range(int(1.2 / model.opt.timestep)):
            mujoco.mj_step(model, data)
            g = ids.pad_gap(model, data)
            speed = max(speed, abs(g - prev) / model.opt.timestep)
            prev = g
        gaps[name] = prev
    print(
        "\npad gap [mm]: " + ", ".join(f"{k}: {v * 1e3:.2f}" for k, v in gaps.items()) + f"; max gap speed {speed * 1e3:.0f} mm/s"
    )
    assert gaps["open"] == pytest.approx(0.085, abs=2e-3)
    assert gaps["closed"] < 5e-3
    for w in (0.02, 0.04, 0.07):
        assert gaps[w] == pytest.approx(w, abs=2e-3)
    assert speed <= 0.16  # Robotiq 2F-85: at most 150 mm/s


def test_smooth_trajectory_is_tracked_at_the_tcp():
    """A 1 s min-jerk move of every joint: TCP within 2 mm of its commanded pose throughout."""
    model, data, ids = build_scene(box=False)
    q0 = robot.HOME_QPOS.copy()
    q1 = q0 + np.array([0.8, 0.4, -0.5, 0.6, 0.7, 1.0])
    ref = mujoco.MjData(model)
    errs = {}
    for lead in (True, False):
        mujoco.mj_resetDataKeyframe(model, data, 0)
        worst = 0.0
        for i in range(int(1.3 / model.opt.timestep)):
            qd, vd = min_jerk(q0, q1, 1.0, (i + 1) * model.opt.timestep)
            data.ctrl[ids.arm_actuators] = ids.servo_ctrl(model, qd, vd if lead else None)
            mujoco.mj_step(model, data)
            ref.qpos[:] = data.qpos
            ref.qpos[ids.arm_qpos_adr] = min_jerk(q0, q1, 1.0, data.time)[0]
            mujoco.mj_kinematics(model, ref)
            worst = max(worst, np.linalg.norm(ref.site_xpos[ids.tcp_site] - data.site_xpos[ids.tcp_site]))
        errs[lead] = worst
    print(f"\nTCP tracking error: {errs[True] * 1e3:.2f} mm with velocity lead, {errs[False] * 1e3:.1f} mm with ctrl = q_des")
    assert errs[True] < 2e-3


def test_hold_box_through_fast_move(hold_run: HoldRun):
    r = hold_run
    print(
        f"\nhold: slip {r.slip * 1e3:.2f} mm over a {r.tcp_travel:.3f} m / 0.5 s move; grip force {r.grip_force:.0f} N; "
        f"mimic err {r.mimic_err:.4f} rad; asym {r.asym * 1e3:.2f} mm; {r.us_per_step:.1f} us/step"
    )
    assert r.tcp_travel >= 0.4
    assert r.slip < 5e-3, f"box slipped {r.slip * 1e3:.2f} mm relative to the TCP"


def test_linkage_does_not_fold_while_holding(hold_run: HoldRun):
    assert hold_run.mimic_err < 0.05, f"mimic joints off by {hold_run.mimic_err:.3f} rad"
    assert hold_run.range_violation < 0.02, f"gripper joint {hold_run.range_violation:.3f} rad past its range"
    assert hold_run.asym < 2e-3, f"fingers asymmetric by {hold_run.asym * 1e3:.2f} mm"


def test_hold_run_is_finite_and_warning_free(hold_run: HoldRun):
    assert hold_run.finite and not hold_run.warnings


def test_random_motion_no_nan_no_warnings():
    """A few seconds of servoing to random targets while the gripper opens and closes."""
    model, data, ids = build_scene(box=True)
    rng = np.random.default_rng(1)
    for k in range(6):
        data.ctrl[ids.arm_actuators] = robot.HOME_QPOS + rng.uniform(-0.5, 0.5, 6)
        data.ctrl[ids.gripper_actuator] = robot.GRIPPER_CLOSED * (k % 2)
        for _ in range(250):
            mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qacc))
    assert no_warnings(data), [(i, w.number) for i, w in enumerate(data.warning) if w.number]


def test_missing_airo_models_gives_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "airo_models", None)  # makes `import airo_models` fail
    with pytest.raises(SimAssemblyError, match="airo-models"):
        robot.robot_spec()
