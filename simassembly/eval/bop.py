"""A task's pairs and scenes in the BOP format (https://bop.felk.cvut.cz, "Format of the BOP datasets"), the
layout 6D object pose estimators read: ``python -m simassembly.dataset --task bread --format bop --out DIR``.

One BOP dataset per task and split::

    DIR/<task>/camera.json                      # the cameras' common intrinsics and depth_scale
    DIR/<task>/models/obj_NNNNNN.ply            # one model per part per shape, millimetres, its canonical frame
    DIR/<task>/models/models_info.json          # diameter, bounding box and symmetries_discrete/_continuous
    DIR/<task>/<split>/SSSSSS/scene_camera.json # per image: cam_K, depth_scale, cam_R_w2c, cam_t_w2c
    DIR/<task>/<split>/SSSSSS/scene_gt.json     # per image: [{obj_id, cam_R_m2c, cam_t_m2c}, ...]
    DIR/<task>/<split>/SSSSSS/scene_gt_info.json# per image and object: bbox_obj, bbox_visib, px_count_*, visib_fract
    DIR/<task>/<split>/SSSSSS/rgb/IIIIII.png    # the scene camera's colour image
    DIR/<task>/<split>/SSSSSS/depth/IIIIII.png  # uint16; depth along the optical axis [mm] = value * depth_scale
    DIR/<task>/<split>/SSSSSS/mask/IIIIII_GGGGGG.png       # the object's whole silhouette (not occluded)
    DIR/<task>/<split>/SSSSSS/mask_visib/IIIIII_GGGGGG.png # its visible pixels

A scene is one shape of the split in a trial scene at a random pose (the pose draws of
:func:`simassembly.eval.datasets.camera_sample`), and its images are the scene's fixed depth cameras
(``sim/scene.py: CAMERAS``). Object ids: shape ``k`` of the split gives ``2k + 1`` (part A) and ``2k + 2``
(part B). Poses follow BOP's conventions: OpenCV cameras (x right, y down, looking along +z), ``cam_R_m2c``
row-major, translations in millimetres, and ``cam_K`` with the centre of the top-left pixel at (0, 0). The
depth image is what the chosen sensor measures (``sim/sensor.py``; its invalid pixels are 0); the poses and
the camera extrinsics are the truth.
"""

from __future__ import annotations

import io
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..geometry import Symmetry, invert_pose
from ..outputs import output_subdir, replace_atomically, write_json_atomic
from ..tasks import TaskSpec

DEPTH_SCALE = 0.1  # [mm] per unit of the uint16 depth PNG: 0.1 mm steps up to 6.55 m
MAX_DEPTH_MM = 65535 * DEPTH_SCALE


@dataclass(frozen=True)
class CameraView:
    """One camera's images of a scene and its calibration in BOP's terms."""

    K: np.ndarray  # (3,3) [px]
    T_cam_world: np.ndarray  # (4,4) world -> OpenCV camera [m]
    rgb: np.ndarray  # (H,W,3) uint8
    depth_mm: np.ndarray  # (H,W) float [mm], 0 where the sensor measured nothing
    masks_visib: list[np.ndarray]  # per object (A, B): (H,W) bool
    masks_full: list[np.ndarray]


def symmetries_info(sym: Symmetry) -> dict[str, list]:
    """BOP's ``symmetries_discrete`` (4x4 row-major, translation [mm]; the identity left out) and
    ``symmetries_continuous`` (``{axis, offset [mm]}``) of a symmetry in the model's canonical frame, whose
    rotations all pass through its origin."""
    discrete = []
    for R in sym.discrete:
        if np.allclose(R, np.eye(3), atol=1e-9):
            continue
        T = np.eye(4)
        T[:3, :3] = R
        discrete.append([float(v) for v in T.reshape(-1)])
    continuous = []
    if sym.continuous_axis is not None:
        continuous.append({"axis": [float(v) for v in sym.continuous_axis], "offset": [0.0, 0.0, 0.0]})
    return {"symmetries_discrete": discrete, "symmetries_continuous": continuous}


def model_info(vertices_mm: np.ndarray, sym: Symmetry) -> dict:
    """One ``models_info.json`` entry: ``diameter`` (the largest distance between two vertices), the bounding box
    (``min_*``, ``size_*``), all [mm], and the symmetries."""
    from scipy.spatial import ConvexHull, distance

    hull = vertices_mm[ConvexHull(vertices_mm).vertices] if len(vertices_mm) > 4 else vertices_mm
    lo, hi = vertices_mm.min(axis=0), vertices_mm.max(axis=0)
    return {"diameter": float(distance.pdist(hull).max()),
            "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
            "size_x": float(hi[0] - lo[0]), "size_y": float(hi[1] - lo[1]), "size_z": float(hi[2] - lo[2]),
            **symmetries_info(sym)}


def render_views(scene, sensor, rng: np.random.Generator, width: int, height: int, cameras: Sequence[str]) -> list[CameraView]:
    """Every camera of ``cameras``: colour, the sensor's depth, visible and whole masks of A and B."""
    import mujoco

    from ..sim.perception import camera_intrinsics, camera_matrix_cv, camera_pose_cv, shared_renderer
    from ..sim.sensor import sense

    depth_renderer = shared_renderer(scene.model, height, width)
    colour = mujoco.Renderer(scene.model, height=height, width=width)
    views = []
    try:
        for name in cameras:
            cam = scene.model.camera(name).id
            depth, seg = depth_renderer.render(scene.data, cam)
            is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
            visib = [is_geom & np.isin(seg[..., 0], geoms) for geoms in (scene.a_geoms, scene.b_geoms)]
            full = []
            for geoms in (scene.a_geoms, scene.b_geoms):  # the object alone: nothing in front of it is drawn
                _, alone = depth_renderer.render(scene.data, cam, targets=geoms)
                full.append((alone[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(alone[..., 0], geoms))
            f, _, _ = camera_intrinsics(scene.model, cam, width, height)
            pos, mat = scene.data.cam_xpos[cam].copy(), scene.data.cam_xmat[cam].reshape(3, 3).copy()
            measured, _, _, _ = sense(sensor, depth.astype(np.float64), visib, f, pos, mat, rng)
            colour.update_scene(scene.data, camera=cam)
            rgb = colour.render().copy()
            depth_mm = np.where(np.isfinite(measured) & (measured > 0), measured * 1000.0, 0.0)
            views.append(CameraView(camera_matrix_cv(scene.model, cam, width, height), invert_pose(camera_pose_cv(scene.data, cam)),
                                    rgb, depth_mm, visib, full))
    finally:
        colour.close()
    return views


def _bbox(mask: np.ndarray) -> list[int]:
    """``[x, y, width, height]`` [px] of a mask, ``[-1, -1, -1, -1]`` for an empty one (BOP's convention)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]


def _png(path: Path, image: np.ndarray) -> None:
    import imageio.v3 as iio

    buf = io.BytesIO()
    iio.imwrite(buf, image, extension=".png")
    replace_atomically(path, lambda f: f.write(buf.getvalue()), binary=True)


def _ply(path: Path, mesh) -> None:
    """The mesh in millimetres as a binary PLY (what BOP's models are)."""
    import trimesh

    mm = trimesh.Trimesh(np.asarray(mesh.vertices) * 1000.0, np.asarray(mesh.faces), process=False)
    replace_atomically(path, lambda f: mm.export(file_obj=f, file_type="ply"), binary=True)


def write_bop(task: TaskSpec, split: str, n_shapes: int, out: Path, sensor_name: str = "ideal",
              sensor_noise_scale: float = 1.0, seed: int = 0, width: int = 640, height: int = 480,
              progress: bool = True) -> Path:
    """Write the BOP dataset of ``task``'s first ``n_shapes`` shapes of ``split`` under ``out/<task>/``; returns
    that folder. ``width`` x ``height`` [px]: the images' size. ``seed``: the scenes' pose draws."""
    from ..sim.offscreen import ensure_buffer
    from ..sim.scene import CAMERAS, build_scene
    from ..sim.sensor import get_sensor

    if split not in ("train", "test"):
        raise ConfigError(f"split {split!r}; valid choices: test, train")
    sensor = get_sensor(sensor_name, sensor_noise_scale)
    seeds = list(task.train_seeds if split == "train" else task.test_seeds)[:n_shapes]
    if isinstance(n_shapes, bool) or not isinstance(n_shapes, int) or n_shapes < 1 or not seeds:
        raise ConfigError(f"shapes {n_shapes!r}: must be an integer >= 1 (the {split} split has {len(seeds)} to give)")
    root = output_subdir(Path(out), task.name)
    models = output_subdir(root, "models")
    info: dict[str, dict] = {}
    it = enumerate(seeds)
    if progress:
        from tqdm import tqdm

        it = tqdm(list(it), desc=f"bop {task.name}/{split}", unit="shape", file=sys.stderr)
    for k, shape_seed in it:
        pair = task.make_pair(shape_seed)
        rng = np.random.default_rng([seed, shape_seed, 0xB0B])
        scene = build_scene(task, pair, rng)
        ensure_buffer(scene.model, width, height)
        ids = (2 * k + 1, 2 * k + 2)
        for obj_id, part, sym in ((ids[0], pair.a, pair.symmetry_a), (ids[1], pair.b, pair.symmetry_b)):
            _ply(models / f"obj_{obj_id:06d}.ply", part.mesh)
            info[str(obj_id)] = model_info(np.asarray(part.mesh.vertices) * 1000.0, sym)
        folder = output_subdir(root, split, f"{k + 1:06d}")
        for sub in ("rgb", "depth", "mask", "mask_visib"):
            output_subdir(folder, sub)
        cams, gts, gt_infos = {}, {}, {}
        T_world_model = (scene.pose_a(), scene.pose_b())
        for im, view in enumerate(render_views(scene, sensor, rng, width, height, CAMERAS)):
            _png(folder / "rgb" / f"{im:06d}.png", view.rgb)
            _png(folder / "depth" / f"{im:06d}.png", np.round(np.clip(view.depth_mm, 0, MAX_DEPTH_MM) / DEPTH_SCALE).astype(np.uint16))
            cams[str(im)] = {"cam_K": view.K.reshape(-1).tolist(), "depth_scale": DEPTH_SCALE,
                             "cam_R_w2c": view.T_cam_world[:3, :3].reshape(-1).tolist(),
                             "cam_t_w2c": (view.T_cam_world[:3, 3] * 1000.0).tolist()}
            gts[str(im)], gt_infos[str(im)] = [], []
            for g, (obj_id, T_wm) in enumerate(zip(ids, T_world_model, strict=True)):
                T_cm = view.T_cam_world @ T_wm
                gts[str(im)].append({"obj_id": obj_id, "cam_R_m2c": T_cm[:3, :3].reshape(-1).tolist(),
                                     "cam_t_m2c": (T_cm[:3, 3] * 1000.0).tolist()})
                full, visib = view.masks_full[g], view.masks_visib[g]
                _png(folder / "mask" / f"{im:06d}_{g:06d}.png", full.astype(np.uint8) * 255)
                _png(folder / "mask_visib" / f"{im:06d}_{g:06d}.png", visib.astype(np.uint8) * 255)
                n_all, n_visib = int(full.sum()), int(visib.sum())
                gt_infos[str(im)].append({"bbox_obj": _bbox(full), "bbox_visib": _bbox(visib), "px_count_all": n_all,
                                          "px_count_valid": int((full & (view.depth_mm > 0)).sum()),
                                          "px_count_visib": n_visib,
                                          "visib_fract": float(n_visib / n_all) if n_all else 0.0})
        write_json_atomic(folder / "scene_camera.json", cams)
        write_json_atomic(folder / "scene_gt.json", gts)
        write_json_atomic(folder / "scene_gt_info.json", gt_infos)
    K = next(iter(cams.values()))["cam_K"]  # the scene cameras share one fovy and size
    write_json_atomic(root / "camera.json", {"cx": K[2], "cy": K[5], "fx": K[0], "fy": K[4], "width": width, "height": height,
                                             "depth_scale": DEPTH_SCALE})
    write_json_atomic(models / "models_info.json", dict(sorted(info.items(), key=lambda kv: int(kv[0]))))
    return root


def read_pose(entry: dict) -> np.ndarray:
    """A ``scene_gt`` entry as a 4x4 model -> camera transform [mm]."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(entry["cam_R_m2c"], float).reshape(3, 3)
    T[:3, 3] = np.asarray(entry["cam_t_m2c"], float)
    return T


def backproject_cv(depth_mm: np.ndarray, mask: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (M,3) [mm] of the masked pixels of a BOP depth image (OpenCV pinhole model)."""
    v, u = np.nonzero(mask & (depth_mm > 0))
    z = depth_mm[v, u]
    return np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
