"""Scene builder: robot + table (+ wall) + lights + depth cameras + the pair at a seeded initial pose.

Composed with ``mujoco.MjSpec`` on top of the robot model (the robot file is the
root: its options, defaults and contact settings hold for the whole scene).
World frame: the tabletop is z=0, the robot base stands at the origin, +x
points away from the robot into the workspace.

:func:`export_scene` writes a self-contained folder (``scene.xml`` + meshes) that
loads with ``mujoco.MjModel.from_xml_path`` and opens in MuJoCo's viewer
(``python -m simassembly.scene`` is its command line).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from ..errors import SimAssemblyError
from ..families.base import ObjectPair, Part
from ..families.collision import collision_parts
from ..geometry import make_pose, matrix_to_quat_wxyz
from ..outputs import copy_file_atomic, output_subdir, write_text_atomic
from ..tasks import TaskSpec
from ..tasks.initial_pose import TABLE_TOP_Z, InitialPose, sample_initial_pose
from . import robot

TABLE_X = (-0.35, 1.05)  # [m] table extent in x
TABLE_Y = (-0.75, 0.75)
WALL_THICKNESS = 0.04
WALL_HEIGHT = 0.7
CAMERAS = ("cam_left", "cam_right", "cam_front")


@dataclass
class Scene:
    """A compiled scene with names resolved to ids once."""

    task: TaskSpec
    pair: ObjectPair
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    initial: InitialPose
    robot_ids: robot.RobotIds
    body_a: int
    body_b: int
    a_qpos_adr: int
    a_dof_adr: int
    b_qpos_adr: int | None  # None when B is fixed (wall socket)
    a_geoms: np.ndarray
    b_geoms: np.ndarray
    gripper_geoms: np.ndarray
    center_a_local: np.ndarray  # A's mesh centre in its canonical frame [m]
    center_b_local: np.ndarray

    def body_pose(self, body: int) -> np.ndarray:
        """``T_world_body`` of a body from the current ``data`` (after mj_forward/mj_step)."""
        return make_pose(self.data.xmat[body].reshape(3, 3).copy(), self.data.xpos[body].copy())

    def pose_a(self) -> np.ndarray:
        return self.body_pose(self.body_a)

    def pose_b(self) -> np.ndarray:
        return self.body_pose(self.body_b)


# ----------------------------------------------------------------------------- building
def _add_mesh(spec: mujoco.MjSpec, name: str, mesh: trimesh.Trimesh) -> str:
    m = spec.add_mesh(name=name)
    m.uservert = np.asarray(mesh.vertices, dtype=np.float64).ravel().tolist()
    m.userface = np.asarray(mesh.faces, dtype=np.int32).ravel().tolist()
    return name


def _add_part_geoms(spec: mujoco.MjSpec, body: mujoco.MjsBody, part: Part, prefix: str, dynamic: bool) -> None:
    """Visual mesh (group 1, no collision) + convex collision pieces (group 3) carrying the mass."""
    spec.add_material(name=f"{prefix}_mat", rgba=list(part.rgba))
    _add_mesh(spec, f"{prefix}_visual", part.mesh)
    body.add_geom(name=f"{prefix}_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{prefix}_visual",
                  contype=0, conaffinity=0, group=1, density=0.0, material=f"{prefix}_mat")
    pieces = collision_parts(part)
    volumes = np.array([max(p.volume, 1e-12) for p in pieces])
    friction = part.piece_friction if part.piece_friction is not None else [part.friction] * len(pieces)
    for i, piece in enumerate(pieces):
        _add_mesh(spec, f"{prefix}_col{i}", piece)
        g = body.add_geom(name=f"{prefix}_col{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{prefix}_col{i}",
                          group=3, rgba=[*part.rgba[:3], 0.3], friction=[friction[i], 0.005, 0.0001])
        if part.piece_priority is not None:
            g.priority = int(part.piece_priority[i])
        if dynamic:
            g.mass = float(part.mass * volumes[i] / volumes.sum())
        else:
            g.density = 0.0


def add_arena(spec: mujoco.MjSpec, mount: str, wall_x: float) -> None:
    """Table, wall (``mount == "wall"``, plane x = ``wall_x`` [m]), lights, fixed depth cameras.

    Shared by scenes and the IK model, so it takes only what it uses.
    """
    wb = spec.worldbody
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.55, 0.5, 0.45], rgb2=[0.5, 0.45, 0.4], width=256, height=256)
    mat = spec.add_material(name="table_mat", texrepeat=[6, 6], rgba=[1, 1, 1, 1])
    textures = list(mat.textures)
    textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = "grid"
    mat.textures = textures
    hx, hy = 0.5 * (TABLE_X[1] - TABLE_X[0]), 0.5 * (TABLE_Y[1] - TABLE_Y[0])
    wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, 0.025],
                pos=[0.5 * (TABLE_X[0] + TABLE_X[1]), 0.0, TABLE_TOP_Z - 0.025], material="table_mat",
                friction=[0.8, 0.005, 0.0001])
    if mount == "wall":
        wx = wall_x
        wb.add_geom(name="wall", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5 * WALL_THICKNESS, hy, 0.5 * WALL_HEIGHT],
                    pos=[wx + 0.5 * WALL_THICKNESS, 0.0, 0.5 * WALL_HEIGHT], rgba=[0.85, 0.85, 0.8, 1])
    wb.add_light(name="key", pos=[0.4, -0.4, 1.6], dir=[0, 0.3, -1], diffuse=[0.7, 0.7, 0.7], castshadow=False)
    wb.add_light(name="fill", pos=[0.4, 0.6, 1.4], dir=[0, -0.4, -1], diffuse=[0.4, 0.4, 0.4], castshadow=False)
    # Fixed depth cameras around the workspace (x 0.35..0.65, y -0.3..0.3); they look at (0.5, 0, 0.08).
    target = np.array([0.5, 0.0, 0.08])
    for name, pos in zip(CAMERAS, ([0.35, -0.75, 0.75], [0.35, 0.75, 0.75], [1.25, 0.0, 0.7]), strict=True):
        if mount == "wall" and name == "cam_front":
            pos = [0.55, 0.0, 1.15]  # from above: the wall blocks the front view
        wb.add_camera(name=name, pos=pos, quat=matrix_to_quat_wxyz(_look_at(np.array(pos, float), target)).tolist(), fovy=55)


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera rotation (MuJoCo cameras look along -z, +y up) looking from ``eye`` at ``target``."""
    fwd = target - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return np.column_stack([right, up, -fwd])


def _set_body_pose(body: mujoco.MjsBody, T: np.ndarray) -> None:
    body.pos = T[:3, 3].tolist()
    body.quat = matrix_to_quat_wxyz(T[:3, :3]).tolist()


def build_scene(task: TaskSpec, pair: ObjectPair, rng: np.random.Generator, settle_s: float = 0.3) -> Scene:
    """Compile the scene for ``pair`` at a pose drawn from ``rng``; objects are settled for ``settle_s`` [s]."""
    initial = sample_initial_pose(task, pair, rng)
    spec = robot.robot_spec()
    for key in list(spec.keys):  # the robot's keyframe does not cover the objects' joints
        spec.delete(key)
    add_arena(spec, task.mount, task.initial_pose.wall_x)
    if task.physics.noslip_iterations:
        spec.option.noslip_iterations = task.physics.noslip_iterations
    # Resting objects sleep until something touches them: the pair spends most of a trial at rest,
    # and its many convex pieces dominate collision cost (cup: 21x -> 44x real time, same outcomes).
    spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    wb = spec.worldbody
    body_b = wb.add_body(name="obj_b")
    _set_body_pose(body_b, initial.T_world_b)
    if task.mount != "wall":
        body_b.add_freejoint(name="obj_b_free")
    _add_part_geoms(spec, body_b, pair.b, "b", dynamic=task.mount != "wall")
    rest = pair.rest_poses[initial.rest_index]
    if rest.stand is not None:
        stand = wb.add_body(name="stand")
        _set_body_pose(stand, initial.T_world_support)
        _add_part_geoms(spec, stand, rest.stand, "stand", dynamic=False)
    body_a = wb.add_body(name="obj_a")
    _set_body_pose(body_a, initial.T_world_a)
    body_a.add_freejoint(name="obj_a_free")
    _add_part_geoms(spec, body_a, pair.a, "a", dynamic=True)

    try:
        model = spec.compile()
    except ValueError as exc:
        raise SimAssemblyError(f"scene for task {task.name!r} shape {pair.shape_seed} does not compile: {exc}") from exc
    data = mujoco.MjData(model)
    ids = robot.RobotIds.from_model(model)
    data.qpos[ids.arm_qpos_adr] = robot.HOME_QPOS
    data.ctrl[ids.arm_actuators] = robot.HOME_QPOS
    data.ctrl[ids.gripper_actuator] = robot.GRIPPER_OPEN
    mujoco.mj_forward(model, data)

    ja = model.joint("obj_a_free")
    jb_adr = int(model.joint("obj_b_free").qposadr[0]) if task.mount != "wall" else None
    geoms = np.arange(model.ngeom)
    scene = Scene(
        task=task, pair=pair, spec=spec, model=model, data=data, initial=initial, robot_ids=ids,
        body_a=model.body("obj_a").id, body_b=model.body("obj_b").id,
        a_qpos_adr=int(ja.qposadr[0]), a_dof_adr=int(ja.dofadr[0]), b_qpos_adr=jb_adr,
        a_geoms=geoms[model.geom_bodyid == model.body("obj_a").id],
        b_geoms=geoms[model.geom_bodyid == model.body("obj_b").id],
        gripper_geoms=np.array([model.geom(n).id for n in robot.gripper_geom_names(model)], dtype=int),
        center_a_local=np.asarray(pair.a.mesh.bounds.mean(0)), center_b_local=np.asarray(pair.b.mesh.bounds.mean(0)),
    )
    n = int(round(settle_s / model.opt.timestep))
    if n:
        mujoco.mj_step(model, data, nstep=n)
    return scene


def build_trial_scene(task: TaskSpec, shape_seed: int, rng: np.random.Generator) -> Scene:
    pair = task.make_pair(shape_seed)
    return build_scene(task, pair, rng)


# ----------------------------------------------------------------------------- export
#: The exported scene's keyframe: the state ``scene.data`` held at export (a built trial: its start).
START_KEY = "trial_start"


def export_scene(scene: Scene, out_dir: Path) -> Path:
    """Write ``out_dir/scene.xml`` with every mesh beside it (robot meshes copied, object meshes as OBJ) and the
    keyframe :data:`START_KEY` of the scene's state (arm, gripper and objects as placed; ``mj_resetDataKeyframe``
    or the viewer's key list load it)."""
    out_dir = Path(out_dir)
    mesh_dir = output_subdir(out_dir, "meshes")  # refuses a link planted there
    spec = scene.spec.copy()
    for key in list(spec.keys):
        spec.delete(key)
    spec.add_key(name=START_KEY, time=0.0, qpos=scene.data.qpos.tolist(), qvel=scene.data.qvel.tolist(),
                 act=scene.data.act.tolist(), ctrl=scene.data.ctrl.tolist())
    from ..meshpairs.export import write_mesh  # the one mesh writer (atomic; here only on export)

    src_root = Path(spec.meshdir)
    for mesh in spec.meshes:
        if mesh.file:
            src = src_root / mesh.file
            copy_file_atomic(src, mesh_dir / mesh.file)
        else:  # an object mesh given by vertices: write it as OBJ so the XML stays small
            verts = np.asarray(mesh.uservert).reshape(-1, 3)
            faces = np.asarray(mesh.userface).reshape(-1, 3)
            fname = f"{mesh.name}.obj"
            write_mesh(trimesh.Trimesh(verts, faces, process=False), mesh_dir / fname)
            mesh.uservert = []
            mesh.userface = []
            mesh.file = fname
    # to_xml() reopens the mesh files: point it at the copies, then make the path relative
    spec.meshdir = str(mesh_dir.resolve())
    xml = spec.to_xml().replace(f'meshdir="{mesh_dir.resolve()}', 'meshdir="meshes')
    path = out_dir / "scene.xml"
    write_text_atomic(path, xml)
    return path
