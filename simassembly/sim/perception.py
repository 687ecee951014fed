"""Perception: depth + segmentation renders from the scene's fixed cameras -> one world-frame cloud per object.

Per camera: render depth [m] and segmentation (geom ids) offscreen, back-project
every pixel that shows A's or B's visual geom into the world frame (MuJoCo
cameras look along -z with +y up) as the depth sensor reports it
(:mod:`simassembly.sim.sensor`: noise, invalid pixels, calibration error and the
matching depth clean-up; the default ideal sensor is the exact render); fuse the
cameras, drop statistical outliers (mean distance to the k nearest neighbours
more than ``outlier_std`` standard deviations above the average) and resample
to ``n_points`` (farthest-point sampling seeded by ``rng``, repeating points if
too few were seen). The learned policies get these arrays and nothing else.
An object hidden from every camera (the arm in front of it) has no cloud:
:meth:`Scanner.scan` raises, :meth:`Scanner.scan_visible` returns ``None`` for
it, for callers that must go on (the gymnasium environments). A renderer that
cannot start or fails mid-render raises
:class:`~simassembly.errors.InfrastructureError`: a fault of the machine, never a
trial's result.

Rendering needs an OpenGL backend; ``simassembly/__init__.py`` selects EGL when
the user has not set ``MUJOCO_GL`` and there is no display. Every model is drawn
in the process's one offscreen context, one pass per camera (:mod:`.offscreen`).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from ..errors import ConfigError, InfrastructureError, SimAssemblyError
from ..pointclouds import farthest_point_sample
from .offscreen import DepthSegmentationRenderer, release_context
from .registration import RegistrationConfig, refine_camera_pose, workcell_geoms, workcell_surface
from .scene import CAMERAS, Scene
from .sensor import IDEAL, SensorModel, sense


@dataclass(frozen=True)
class CameraConfig:
    """Render size [px] (times the sensor's ``resolution_scale``: :func:`render_size`), points per object, the
    depth sensor's model (``sensor.py``), outlier filter, and the extrinsic refinement of every camera that is
    not the ideal sensor's (``registration.py``; ``None``: off)."""

    width: int = 320
    height: int = 240
    n_points: int = 1024
    sensor: SensorModel = IDEAL
    outlier_k: int = 8
    outlier_std: float = 2.5
    cameras: tuple[str, ...] = CAMERAS
    registration: RegistrationConfig | None = RegistrationConfig()


def render_size(config: CameraConfig, model: mujoco.MjModel) -> tuple[int, int]:
    """The (width, height) [px] a scan renders at: the config's size times the sensor's ``resolution_scale``
    (the modelled camera's pixels, ``sensor.py``). Raises :class:`ConfigError` when that does not fit the
    model's offscreen buffer, naming both sizes."""
    k = config.sensor.resolution_scale
    w, h = config.width * k, config.height * k
    bw, bh = model.vis.global_.offwidth, model.vis.global_.offheight
    if w > bw or h > bh:
        raise ConfigError(f"camera render size {w}x{h} px (CameraConfig {config.width}x{config.height} x the sensor's "
                          f"resolution_scale {k}) exceeds the scene's offscreen buffer {bw}x{bh} px; use a smaller "
                          "CameraConfig size or resolution_scale")
    return w, h


def camera_intrinsics(model: mujoco.MjModel, cam_id: int, width: int, height: int) -> tuple[float, float, float]:
    """Focal length [px] and principal point (cx, cy) [px] of a MuJoCo perspective camera."""
    fovy = math.radians(float(model.cam_fovy[cam_id]))
    f = 0.5 * height / math.tan(0.5 * fovy)
    return f, 0.5 * width, 0.5 * height


#: OpenCV's camera frame (x right, y down, looking along +z) in MuJoCo's (x right, y up, looking along -z)
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


def camera_matrix_cv(model: mujoco.MjModel, cam_id: int, width: int, height: int) -> np.ndarray:
    """The (3,3) intrinsics ``K`` [px] of a MuJoCo camera in OpenCV's convention, which puts the centre of pixel
    (0, 0) at (0, 0) (:func:`backproject` puts it at (0.5, 0.5))."""
    f, cx, cy = camera_intrinsics(model, cam_id, width, height)
    return np.array([[f, 0.0, cx - 0.5], [0.0, f, cy - 0.5], [0.0, 0.0, 1.0]])


def camera_pose_cv(data: mujoco.MjData, cam_id: int) -> np.ndarray:
    """``T_world_cam`` (4,4) [m] of a camera, its frame in OpenCV's convention (:data:`MJ_TO_CV`)."""
    T = np.eye(4)
    T[:3, :3] = data.cam_xmat[cam_id].reshape(3, 3) @ MJ_TO_CV
    T[:3, 3] = data.cam_xpos[cam_id]
    return T


def backproject(depth: np.ndarray, mask: np.ndarray, f: float, cx: float, cy: float,
                cam_pos: np.ndarray, cam_mat: np.ndarray) -> np.ndarray:
    """World points (M,3) of the masked pixels of a depth image [m] (depth along the camera's -z)."""
    v, u = np.nonzero(mask)
    d = depth[v, u]
    # pixel centres; image rows grow downwards while camera +y points up
    x = (u + 0.5 - cx) / f * d
    y = -(v + 0.5 - cy) / f * d
    p_cam = np.stack([x, y, -d], axis=1)
    return p_cam @ cam_mat.T + cam_pos


def remove_outliers(points: np.ndarray, k: int, n_std: float) -> np.ndarray:
    if len(points) <= k + 1:
        return points
    dist, _ = cKDTree(points).query(points, k=k + 1)
    mean = dist[:, 1:].mean(axis=1)
    keep = mean <= mean.mean() + n_std * mean.std()
    return points[keep]


_RENDERERS: OrderedDict[tuple[int, int, int], tuple[mujoco.MjModel, DepthSegmentationRenderer]] = OrderedDict()
_MAX_RENDERERS = 2  # models kept ready (a trial's scene, and the one before); the GL resources are shared


def shared_renderer(model: mujoco.MjModel, height: int, width: int) -> DepthSegmentationRenderer:
    """The renderer of ``model`` at ``width`` x ``height`` [px], made on first use and kept for later scans.

    Every model is drawn in the process's one offscreen context (:mod:`.offscreen`, docs/guides/sensors.md,
    "Rendering the scan"), which re-uploads only the meshes a new model does not share with the last one. The last
    :data:`_MAX_RENDERERS` renderers are kept; :func:`release_renderers` drops them and frees the context.
    Raises :class:`~simassembly.errors.InfrastructureError` when the context cannot start."""
    key = (id(model), height, width)
    hit = _RENDERERS.get(key)
    if hit is not None and hit[0] is model:
        _RENDERERS.move_to_end(key)
        return hit[1]
    if hit is not None:  # a freed model's id reused
        del _RENDERERS[key]
    while len(_RENDERERS) >= _MAX_RENDERERS:
        _RENDERERS.popitem(last=False)
    try:
        renderer = DepthSegmentationRenderer(model, height, width)
    except Exception as exc:  # no OpenGL context: the machine's fault (see .renderer.check_renderer)
        raise InfrastructureError(f"perception: the offscreen renderer cannot start ({type(exc).__name__}: {exc}); "
                                  "check MUJOCO_GL (egl, osmesa or glfw)") from exc
    _RENDERERS[key] = (model, renderer)
    return renderer


def release_renderers() -> None:
    """Drop every kept renderer and free the offscreen context (the next scan makes a new one)."""
    _RENDERERS.clear()
    release_context()


class Scanner:
    """Renders one scene's cameras; reuse it for several scans of the same model.

    The renderer is the kept one of the scene's model (:func:`shared_renderer`): one pass per camera gives
    depth and segmentation."""

    def __init__(self, scene: Scene, config: CameraConfig | None = None):
        self.scene = scene
        self.cfg = config or CameraConfig()
        self.cam_ids = [scene.model.camera(name).id for name in self.cfg.cameras]
        self.width, self.height = render_size(self.cfg, scene.model)
        self.renderer = shared_renderer(scene.model, self.height, self.width)

    def close(self) -> None:
        """Nothing to free: the renderer stays for the next scan (:func:`release_renderers` frees it)."""

    def raw_clouds(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Fused world-frame points of A and B from every camera, before filtering and resampling."""
        s, r, cfg = self.scene, self.renderer, self.cfg
        # the ideal sensor reads only the objects' pixels, so geoms that cannot cover them need not be drawn;
        # any other sensor reads neighbouring pixels too and gets the whole image (docs/guides/sensors.md, "Rendering the scan")
        targets = np.concatenate([s.a_geoms, s.b_geoms]) if cfg.sensor.is_ideal else None
        refine = cfg.registration is not None and not cfg.sensor.is_ideal
        if refine:
            known = workcell_geoms(s.model, np.concatenate([s.a_geoms, s.b_geoms]))
            surface = workcell_surface(s.model, s.data, known, cfg.registration.sample_spacing_m)
        self.refinements: list = []
        pts_a, pts_b = [], []
        for cam in self.cam_ids:
            try:
                depth, seg = r.render(s.data, cam, targets)
                depth = depth.astype(np.float64)
            except Exception as exc:  # a GL fault mid-scan says nothing about the policy
                raise InfrastructureError(f"perception: rendering camera {cam} failed: {type(exc).__name__}: {exc}") from exc
            ids, types = seg[..., 0], seg[..., 1]
            is_geom = types == int(mujoco.mjtObj.mjOBJ_GEOM)
            f, cx, cy = camera_intrinsics(s.model, cam, self.width, self.height)
            pos, mat = s.data.cam_xpos[cam].copy(), s.data.cam_xmat[cam].reshape(3, 3).copy()
            masks = [is_geom & np.isin(ids, geoms) for geoms in (s.a_geoms, s.b_geoms)]
            # the depth camera's errors and perception's clean-up (sensor.py); the ideal sensor returns its inputs
            depth, masks, pos, mat = sense(cfg.sensor, depth, masks, f, pos, mat, rng)
            if refine:
                # the believed extrinsics corrected on what this camera sees of the known cell (registration.py)
                seen = is_geom & np.isin(ids, known) & (depth > 0)
                points_cam = backproject(depth, seen, f, cx, cy, np.zeros(3), np.eye(3))
                # its pixel subset is drawn from its own generator: the scan's draws stay what they were
                fix = refine_camera_pose(points_cam, pos, mat, surface, cfg.registration, np.random.default_rng(cam))
                self.refinements.append(fix)
                pos, mat = fix.cam_pos, fix.cam_mat
            for mask, out in zip(masks, (pts_a, pts_b), strict=True):
                if mask.any():
                    out.append(backproject(depth, mask, f, cx, cy, pos, mat))
        cat = lambda xs: np.concatenate(xs) if xs else np.zeros((0, 3))  # noqa: E731
        return cat(pts_a), cat(pts_b)

    def scan_visible(self, rng: np.random.Generator) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(n_points,3) world-frame clouds of A and B [m]; ``None`` for an object no camera sees.

        Draws from ``rng`` exactly as :meth:`scan` does when both objects are seen."""
        raw_a, raw_b = self.raw_clouds(rng)
        out: list[np.ndarray | None] = []
        for raw in (raw_a, raw_b):
            clean = remove_outliers(raw, self.cfg.outlier_k, self.cfg.outlier_std)
            out.append(farthest_point_sample(clean, self.cfg.n_points, rng) if len(clean) else None)
        return out[0], out[1]

    def scan(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(n_points,3) world-frame clouds of A and B [m]; raises when an object is hidden from every camera."""
        ca, cb = self.scan_visible(rng)
        hidden = [name for name, c in (("A", ca), ("B", cb)) if c is None]
        if hidden:
            raise SimAssemblyError(f"perception: object {' and '.join(hidden)} is not visible in any camera "
                                   f"({', '.join(self.cfg.cameras)})")
        return ca, cb


def scan_clouds(scene: Scene, config: CameraConfig | None = None,
                rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One scan of the scene as it is now: world-frame clouds (n_points,3) of A and B [m]."""
    return Scanner(scene, config).scan(rng if rng is not None else np.random.default_rng(0))
