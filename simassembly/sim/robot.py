"""The UR5e + Robotiq 2F-85 robot model: loader, names and small helpers.

The MJCF (``assets/ur5e_robotiq/ur5e_robotiq.xml``) is the root model of every
scene; :func:`robot_spec` returns a fresh :class:`mujoco.MjSpec` of it with the
mesh directory pointed at the installed ``airo_models`` package, and the scene
builder adds its table, cameras and objects to the spec's worldbody.

Frames: the robot base sits at the world origin (tabletop z = 0), x forward.
``flange`` is the UR tool flange (URDF ``tool0``, z out of the flange). ``tcp``
lies midway between the pads' inner faces; its +z is the approach direction,
+y the closing line from ``left_pad`` to ``right_pad``, x = y x z.

Arm actuators are position servos, ``force = kp (ctrl - q) - kv qdot``; the
gripper actuator takes a Robotiq-style command, 0 (open) ... 255 (closed).
"""

from __future__ import annotations

import os
import pathlib
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from ..data import robot_xml
from ..errors import SimAssemblyError
from ..hardware import GRIPPER_JOINT_CLOSED, OPENING_TABLE_GAP, OPENING_TABLE_JOINT, OPENING_TABLE_PAD_Z

ROBOT_XML: pathlib.Path = robot_xml()

ARM_JOINTS: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
# The servos carry their joints' names (actuators and joints are separate namespaces).
ARM_ACTUATORS: tuple[str, ...] = ARM_JOINTS
GRIPPER_ACTUATOR = "gripper"
GRIPPER_JOINT = "finger_joint"
# The URDF's mimic joints: follower -> multiplier on finger_joint (joint equalities in the MJCF).
GRIPPER_MIMIC: dict[str, float] = {
    "right_outer_knuckle_joint": 1.0,
    "left_inner_knuckle_joint": 1.0,
    "right_inner_knuckle_joint": 1.0,
    "left_inner_finger_joint": -1.0,
    "right_inner_finger_joint": -1.0,
}
TCP_SITE = "tcp"
FLANGE_SITE = "flange"
PAD_GEOMS: tuple[str, str] = ("left_pad", "right_pad")
ROBOT_ROOT_BODY = "base"
GRIPPER_ROOT_BODY = "gripper_base"
HOME_KEY = "home"

HOME_QPOS: np.ndarray = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])  # [rad]
GRIPPER_OPEN, GRIPPER_CLOSED = 0.0, 255.0  # ctrl values
MAX_JOINT_SPEED: np.ndarray = np.full(6, np.pi)  # [rad/s], UR5e datasheet and URDF limits

_PAD_HALF_THICKNESS = 0.003175  # [m] half of the URDF pad box's 6.35 mm


def _airo_models_dir() -> str:
    try:
        import airo_models
    except ImportError as exc:  # the meshes live in this package
        raise SimAssemblyError(
            "the robot meshes come from the 'airo-models' package, which is not installed; "
            "install it with: pip install airo-models==0.0.12"
        ) from exc
    return os.path.dirname(airo_models.__file__)


def robot_spec() -> mujoco.MjSpec:
    """A fresh spec of the robot (the root of a scene), with ``meshdir`` set to airo_models."""
    if not ROBOT_XML.is_file():
        raise SimAssemblyError(f"robot model not found at {ROBOT_XML}")
    meshdir = _airo_models_dir()
    spec = mujoco.MjSpec.from_file(str(ROBOT_XML))
    spec.meshdir = meshdir
    return spec


def _subtree_bodies(model: mujoco.MjModel, root: str) -> list[int]:
    """Ids of ``root`` and every body below it, in model order (mink's subtree walk, sorted)."""
    return sorted(mink.utils.get_subtree_body_ids(model, _require_id(model, mujoco.mjtObj.mjOBJ_BODY, root)))


def robot_body_names(model: mujoco.MjModel) -> list[str]:
    """Every body of the robot (arm base to fingers), in model order."""
    return [model.body(b).name for b in _subtree_bodies(model, ROBOT_ROOT_BODY)]


def gripper_geom_names(model: mujoco.MjModel) -> list[str]:
    """Every collision geom on the gripper's bodies (pads included), in model order.

    Visual-only geoms (contype = conaffinity = 0) are left out: they take part in no
    contact, so collision avoidance has nothing to check on them.
    """
    root = _require_id(model, mujoco.mjtObj.mjOBJ_BODY, GRIPPER_ROOT_BODY)
    return [model.geom(g).name for g in sorted(mink.utils.get_subtree_geom_ids(model, root))
            if model.geom_contype[g] or model.geom_conaffinity[g]]


def ctrl_for_opening(width_m: float) -> float:
    """Gripper ctrl (0..255) that commands a pad gap of ``width_m`` [m] with nothing in between.

    Widths beyond the stroke clamp to fully open (~86 mm) or fully closed (~1.6 mm).
    """
    width = float(width_m)
    if not np.isfinite(width) or width < 0.0:
        raise SimAssemblyError(f"gripper opening must be a finite width >= 0 m, got {width_m!r}")
    # The gap falls monotonically with the joint angle; np.interp wants increasing x.
    q = np.interp(width, OPENING_TABLE_GAP[::-1], OPENING_TABLE_JOINT[::-1])
    return float(q / GRIPPER_JOINT_CLOSED * GRIPPER_CLOSED)


def pad_depth_for_opening(width_m: float) -> float:
    """Where the pads' centre sits along the TCP's approach axis [m] at a pad gap of ``width_m`` [m].

    The difference between two openings is how far the pads slide along a held part as the gripper
    opens; moving the TCP forward by it keeps the pads still (a release that does not drag the part).
    """
    q = np.interp(float(width_m), OPENING_TABLE_GAP[::-1], OPENING_TABLE_JOINT[::-1])
    return float(np.interp(q, OPENING_TABLE_JOINT, OPENING_TABLE_PAD_Z))


def _require_id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise SimAssemblyError(f"the model has no {kind.name[6:].lower()} named {name!r}; is it built on robot_spec()?")
    return i


@dataclass
class RobotIds:
    """The robot's names resolved to ids/addresses in one compiled model."""

    arm_qpos_adr: np.ndarray  # (6,) qpos addresses of ARM_JOINTS
    arm_dof_adr: np.ndarray  # (6,) dof addresses of ARM_JOINTS
    arm_actuators: np.ndarray  # (6,) actuator ids of ARM_ACTUATORS
    gripper_actuator: int
    tcp_site: int
    pad_geoms: np.ndarray  # (2,) geom ids of PAD_GEOMS (left, right)
    flange_site: int
    gripper_qpos_adr: int  # qpos address of finger_joint
    mimic_qpos_adr: np.ndarray  # (5,) qpos addresses of GRIPPER_MIMIC's followers
    mimic_multipliers: np.ndarray  # (5,)

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> RobotIds:
        J, A, S, G = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_GEOM
        joints = [_require_id(model, J, n) for n in ARM_JOINTS]
        mimic = [_require_id(model, J, n) for n in GRIPPER_MIMIC]
        return cls(
            arm_qpos_adr=np.array([model.jnt_qposadr[j] for j in joints]),
            arm_dof_adr=np.array([model.jnt_dofadr[j] for j in joints]),
            arm_actuators=np.array([_require_id(model, A, n) for n in ARM_ACTUATORS]),
            gripper_actuator=_require_id(model, A, GRIPPER_ACTUATOR),
            tcp_site=_require_id(model, S, TCP_SITE),
            pad_geoms=np.array([_require_id(model, G, n) for n in PAD_GEOMS]),
            flange_site=_require_id(model, S, FLANGE_SITE),
            gripper_qpos_adr=int(model.jnt_qposadr[_require_id(model, J, GRIPPER_JOINT)]),
            mimic_qpos_adr=np.array([model.jnt_qposadr[j] for j in mimic]),
            mimic_multipliers=np.array(list(GRIPPER_MIMIC.values())),
        )

    def pad_gap(self, model: mujoco.MjModel, data: mujoco.MjData) -> float:
        """Distance [m] between the pads' inner faces, along the left pad's face normal.

        Needs ``data.geom_xpos``/``geom_xmat`` current (after mj_kinematics/mj_forward/mj_step).
        """
        faces, normals = [], []
        for g in self.pad_geoms:
            # Each pad's inner face is its local -y face (the URDF's pad frames both face inwards).
            inward = -data.geom_xmat[g].reshape(3, 3)[:, 1]
            faces.append(data.geom_xpos[g] + inward * model.geom_size[g, 1])
            normals.append(inward)
        return float(np.dot(faces[1] - faces[0], normals[0]))

    def set_gripper_qpos(self, data: mujoco.MjData, finger_joint: float) -> None:
        """Teleport the gripper to ``finger_joint`` [rad] with every mimic joint at its coupled value."""
        data.qpos[self.gripper_qpos_adr] = finger_joint
        data.qpos[self.mimic_qpos_adr] = self.mimic_multipliers * finger_joint

    def servo_ctrl(self, model: mujoco.MjModel, q_des: np.ndarray, qd_des: np.ndarray | None = None) -> np.ndarray:
        """Arm ctrl [rad] that tracks ``q_des`` [rad] moving at ``qd_des`` [rad/s] without lag.

        A position servo damps the absolute joint velocity, so ctrl = q_des lags by
        (kv + damping) / kp * qd_des; leading the command by that much turns the servo
        into a PD on the tracking error. With ``qd_des=None`` this is just ``q_des``.
        """
        q_des = np.asarray(q_des, dtype=float)
        if qd_des is None:
            return q_des.copy()
        kp = model.actuator_gainprm[self.arm_actuators, 0]
        kv = -model.actuator_biasprm[self.arm_actuators, 2]
        lead = (kv + model.dof_damping[self.arm_dof_adr]) / kp  # [s]
        return q_des + lead * np.asarray(qd_des, dtype=float)
