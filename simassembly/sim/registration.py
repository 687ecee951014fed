"""Extrinsic refinement: each camera's believed pose corrected against the workcell the robot knows.

A real cell's camera extrinsics are calibrated once and drift by millimetres; fused views of a small part
then disagree by more than the part's features (docs/guides/sensors.md, "Extrinsic refinement").
Before a scan's object pixels become points, each camera's believed pose is refined by registering what
that camera sees of the *known* workcell -- the robot at its known joint angles (its own meshes, from
its own model), the table and the wall -- to that workcell's surface, with trimmed point-to-plane ICP.
Nothing about the objects is used: the objects' pixels are excluded, and the reference surface is built
from the robot's and the cell's geometry alone, as a robot would from its URDF and its cell layout.

:class:`WorkcellSurface` is the reference (points and normals sampled on the workcell's drawn geoms, world
frame); :func:`refine_camera_pose` returns the corrected camera pose. :class:`RegistrationConfig` holds the
ICP's settings, validated when made.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..errors import ConfigError
from ..geometry import axis_angle_to_matrix

_DRAWN_GROUPS = (0, 1, 2)  # geom groups the scan's renderer draws (MuJoCo's default visual groups)


@dataclass(frozen=True)
class RegistrationConfig:
    """Trimmed point-to-plane ICP of one camera's workcell pixels to the workcell's surface.

    ``max_points``: pixels used per camera (a seeded random subset) · ``iterations``: ICP steps ·
    ``start_distance_m`` / ``end_distance_m`` [m]: a pair farther apart than the current threshold is
    dropped; the threshold shrinks geometrically from start to end over the iterations ·
    ``min_points``: fewer matched pixels than this, or a badly conditioned system (smallest to largest
    eigenvalue below ``min_condition``), keeps the believed pose · ``max_correction_m`` / ``max_correction_rad``:
    a larger total correction is refused (the believed pose is kept): calibration drifts by millimetres,
    and a larger jump means the ICP locked onto the wrong surface · ``sample_spacing_m`` [m]: mean spacing
    of the reference points on the workcell's surface."""

    max_points: int = 3000
    iterations: int = 15
    start_distance_m: float = 0.03
    end_distance_m: float = 0.004
    min_points: int = 300
    min_condition: float = 1e-4
    max_correction_m: float = 0.03
    max_correction_rad: float = math.radians(3.0)
    sample_spacing_m: float = 0.003

    def __post_init__(self) -> None:
        for key in ("max_points", "iterations", "min_points"):
            v = getattr(self, key)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ConfigError(f"RegistrationConfig.{key} = {v!r}: must be an integer >= 1")
        for key in ("start_distance_m", "end_distance_m", "min_condition", "max_correction_m", "max_correction_rad",
                    "sample_spacing_m"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise ConfigError(f"RegistrationConfig.{key} = {v!r}: must be a finite number > 0")
        if self.end_distance_m > self.start_distance_m:
            raise ConfigError(f"RegistrationConfig.end_distance_m = {self.end_distance_m!r}: must be <= "
                              f"start_distance_m ({self.start_distance_m!r})")


def workcell_geoms(model: mujoco.MjModel, exclude: np.ndarray) -> np.ndarray:
    """Ids of the drawn geoms the robot knows the pose of: those of the world body (table, wall) and of the
    robot's tree (the root body of the robot's base), minus ``exclude`` (the objects' geoms)."""
    base_root = int(model.body_rootid[model.body("base").id])
    roots = model.body_rootid[model.geom_bodyid]
    known = (model.geom_bodyid == 0) | (roots == base_root)
    drawn = np.isin(model.geom_group, _DRAWN_GROUPS)
    ids = np.nonzero(known & drawn)[0]
    return ids[~np.isin(ids, exclude)]


def _geom_mesh(model: mujoco.MjModel, g: int, xpos: np.ndarray, xmat: np.ndarray) -> trimesh.Trimesh | None:
    """Geom ``g`` as a triangle mesh at world position ``xpos`` [m] and rotation ``xmat`` (9,) (meshes and boxes;
    other primitives are not used)."""
    gtype = int(model.geom_type[g])
    if gtype == int(mujoco.mjtGeom.mjGEOM_MESH):
        mid = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        mesh = trimesh.Trimesh(model.mesh_vert[v0:v0 + nv].copy(), model.mesh_face[f0:f0 + nf].copy(), process=False)
    elif gtype == int(mujoco.mjtGeom.mjGEOM_BOX):
        mesh = trimesh.creation.box(extents=2.0 * model.geom_size[g])
    else:
        return None
    T = np.eye(4)
    T[:3, :3] = np.asarray(xmat).reshape(3, 3)
    T[:3, 3] = xpos
    return mesh.apply_transform(T)


class WorkcellSurface:
    """Points and unit normals (N,3) [m], world frame, sampled on the workcell geoms' surfaces, in a k-d tree."""

    def __init__(self, points: np.ndarray, normals: np.ndarray):
        if points.shape != normals.shape or points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
            raise ConfigError(f"WorkcellSurface: points {points.shape} and normals {normals.shape} must be equal (N,3), N > 0")
        self.points, self.normals = points, normals
        self.tree = cKDTree(points)

    @classmethod
    def from_geoms(cls, model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray, spacing_m: float,
                   poses: list[tuple[np.ndarray, np.ndarray]] | None = None) -> WorkcellSurface:
        """``poses``: each geom's (xpos, xmat) to place it with; default its pose in ``data``."""
        pts, nrm = [], []
        for i, g in enumerate(geoms):
            xpos, xmat = poses[i] if poses is not None else (data.geom_xpos[int(g)], data.geom_xmat[int(g)])
            mesh = _geom_mesh(model, int(g), xpos, xmat)
            if mesh is None or mesh.area <= 0:
                continue
            n = max(1, int(math.ceil(mesh.area / spacing_m**2)))
            p, faces = trimesh.sample.sample_surface(mesh, n, seed=i)
            pts.append(p)
            nrm.append(mesh.face_normals[faces])
        if not pts:
            raise ConfigError("WorkcellSurface: no mesh or box geom to register against")
        return cls(np.concatenate(pts), np.concatenate(nrm))


_SURFACES: OrderedDict[bytes, WorkcellSurface] = OrderedDict()
_MAX_SURFACES = 4  # cells kept (one per mount and arm pose a process scans)


def workcell_surface(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray, spacing_m: float) -> WorkcellSurface:
    """The :class:`WorkcellSurface` of ``geoms`` as placed in ``data``, kept for later scenes with the same cell.

    The key is the geoms' types, sizes, meshes and world poses: every trial of a task scans with the
    arm at the same pose, so the surface is sampled once per cell. The poses are rounded to 1e-9 for the key,
    and the surface is built from those rounded poses, so it is a function of its key alone: a scene gets the
    same surface (and the same clouds) whichever scenes the process scanned before (the arm's settled pose
    differs between scenes far below the rounding)."""
    h = hashlib.sha256(np.float64(spacing_m).tobytes())
    poses = []
    for g in geoms:
        g = int(g)
        xpos, xmat = np.round(data.geom_xpos[g], 9), np.round(data.geom_xmat[g], 9)
        poses.append((xpos, xmat))
        h.update(np.int64([g, model.geom_type[g], model.geom_dataid[g]]).tobytes())
        h.update(np.round(model.geom_size[g], 9).tobytes())
        h.update(xpos.tobytes())
        h.update(xmat.tobytes())
        mid = int(model.geom_dataid[g])
        if int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_MESH):
            v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
            h.update(model.mesh_vert[v0:v0 + nv].tobytes())
    key = h.digest()
    hit = _SURFACES.get(key)
    if hit is not None:
        _SURFACES.move_to_end(key)
        return hit
    surface = WorkcellSurface.from_geoms(model, data, geoms, spacing_m, poses)
    while len(_SURFACES) >= _MAX_SURFACES:
        _SURFACES.popitem(last=False)
    _SURFACES[key] = surface
    return surface


@dataclass(frozen=True)
class Refinement:
    """One camera's refinement: the pose used, whether the ICP's correction was accepted, its size and the
    RMS point-to-plane residual [m] of the matched pixels before and after."""

    cam_pos: np.ndarray
    cam_mat: np.ndarray
    accepted: bool
    correction_m: float
    correction_rad: float
    matched: int
    rms_before_m: float
    rms_after_m: float


def refine_camera_pose(points_cam: np.ndarray, cam_pos: np.ndarray, cam_mat: np.ndarray, surface: WorkcellSurface,
                       config: RegistrationConfig, rng: np.random.Generator) -> Refinement:
    """The camera pose (position (3,) [m], rotation (3,3), world frame) that best lays ``points_cam`` (M,3)
    [m], the camera's workcell pixels in its own frame, onto ``surface``, starting from the believed pose.

    Each iteration matches every point to its nearest reference point within the current distance
    threshold and solves the linearised point-to-plane problem for a small world-frame turn ω and shift t
    (residual ``(p - q)·n + (p × n)·ω + n·t``); the correction is composed onto the pose. The believed
    pose is returned, unaccepted, when too few points match, the system is degenerate (a view of a
    single plane fixes only three of the six degrees of freedom), or the total correction is
    implausibly large (:class:`RegistrationConfig`)."""
    cfg = config
    cam_pos, cam_mat = np.asarray(cam_pos, float), np.asarray(cam_mat, float)
    keep = lambda matched: Refinement(cam_pos, cam_mat, False, 0.0, 0.0, matched, math.nan, math.nan)  # noqa: E731
    if len(points_cam) > cfg.max_points:
        points_cam = points_cam[rng.choice(len(points_cam), cfg.max_points, replace=False)]
    if len(points_cam) < cfg.min_points:
        return keep(len(points_cam))
    R, t = cam_mat.copy(), cam_pos.copy()
    ratio = (cfg.end_distance_m / cfg.start_distance_m) ** (1.0 / max(cfg.iterations - 1, 1))
    rms_before = math.nan
    n_matched = 0
    for it in range(cfg.iterations):
        threshold = cfg.start_distance_m * ratio**it
        p = points_cam @ R.T + t
        dist, idx = surface.tree.query(p, distance_upper_bound=threshold)
        ok = np.isfinite(dist)
        n_matched = int(ok.sum())
        if n_matched < cfg.min_points:
            return keep(n_matched)
        p, q, n = p[ok], surface.points[idx[ok]], surface.normals[idx[ok]]
        r = np.einsum("ij,ij->i", p - q, n)
        if it == 0:
            rms_before = float(np.sqrt(np.mean(r * r)))
        J = np.concatenate([np.cross(p, n), n], axis=1)
        H = J.T @ J
        w = np.linalg.eigvalsh(H)
        if w[0] <= cfg.min_condition * w[-1]:
            return keep(n_matched)
        x = -np.linalg.solve(H, J.T @ r)
        angle = float(np.linalg.norm(x[:3]))
        dR = axis_angle_to_matrix(x[:3] / angle, angle) if angle > 0 else np.eye(3)
        R, t = dR @ R, dR @ t + x[3:]
    p = points_cam @ R.T + t
    dist, idx = surface.tree.query(p, distance_upper_bound=cfg.end_distance_m)
    ok = np.isfinite(dist)
    r = np.einsum("ij,ij->i", p[ok] - surface.points[idx[ok]], surface.normals[idx[ok]])
    rms_after = float(np.sqrt(np.mean(r * r))) if ok.any() else math.nan
    # the correction, measured where it matters: at the workcell points seen
    centre = points_cam.mean(axis=0)
    shift = float(np.linalg.norm((R - cam_mat) @ centre + t - cam_pos))
    turn = float(np.arccos(np.clip((np.trace(R @ cam_mat.T) - 1.0) / 2.0, -1.0, 1.0)))
    if shift > cfg.max_correction_m or turn > cfg.max_correction_rad:
        return keep(n_matched)
    return Refinement(t, R, True, shift, turn, n_matched, rms_before, rms_after)
