"""Pose-learning data: pairs from a task's shape seeds, as full surface clouds and as the cameras see them.

    python -m simassembly.dataset --task bread --split train --shapes 200 [--out data/]

For each shape seed (train split by default; never test shapes for training):

* *full* clouds: ``n_points`` sampled evenly over each part's surface in the
  canonical assembled frame, then moved by a uniformly random rotation and a
  random offset — the paper's 1024 x 3 inputs;
* *camera* clouds: the pair placed in a trial scene at a random initial pose
  (drawn like a trial's) and scanned with the scene's depth cameras
  (:mod:`simassembly.sim.perception`), the arm at home — what a policy sees at test.
  The cameras are a sensor preset (:mod:`simassembly.sim.sensor`, default ``ideal``, the exact
  render), optionally with its noise magnitudes randomised per sample, so a network can be
  trained on the clouds a real camera would give.

Each sample stores the world-frame clouds and the ground truth ``M_X =
T_canonical_observed`` (4x4) per object, plus its symmetry (continuous axis or
zeros, and up to 8 discrete rotations), and the file the sensor (``sensor``, text). Written to ``<out>/<task>_<split>.npz``;
training reads these files. Rotations are applied here once; training adds
fresh random rotations on top (free for the equivariant net, needed by the
non-equivariant ablations).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SimAssemblyError, UnknownNameError
from ..families.base import ObjectPair
from ..geometry import Symmetry, invert_pose, make_pose, random_rotation
from ..sim.sensor import IDEAL, SensorModel, get_sensor, noisy_sensor_names, perception_tag
from ..tasks import TaskSpec, get_task

MAX_DISCRETE = 8
DEFAULT_DIR = Path("data")


_DIGESTS: dict[str, str] = {}  # repr(task) -> digest: generating the shapes again per check is 0.03-0.5 s


def shape_digest(task: TaskSpec) -> str:
    """sha256 of what decides a dataset's clouds: the task's shape ranges, mount and initial-pose ranges,
    and the meshes of the first train and test shapes (so a generator change is noticed, a comment edit
    or a physics-only change is not). A dataset stores it; data from since-changed shapes is refused.
    Computed once per process for a given task spec."""
    key = repr(task)
    if key not in _DIGESTS:
        _DIGESTS[key] = _compute_shape_digest(task)
    return _DIGESTS[key]


def _compute_shape_digest(task: TaskSpec) -> str:
    import hashlib
    import json

    h = hashlib.sha256()
    h.update(json.dumps({"shape": {k: list(v) for k, v in sorted(task.shape_ranges.items())}, "mount": task.mount,
                         "initial_pose": repr(task.initial_pose)}, sort_keys=True).encode())
    for seed in (*task.train_seeds[:1], *task.test_seeds[:1]):  # a mesh task may have no train pairs
        pair = task.make_pair(seed)
        for part in (pair.a, pair.b):
            h.update(np.round(np.asarray(part.mesh.vertices, float), 9).tobytes())
            h.update(np.asarray(part.mesh.faces, np.int64).tobytes())
    return h.hexdigest()


def check_digest(data: dict[str, np.ndarray], task: TaskSpec, path: Path) -> bool:
    """True when ``data`` was built from the task's current shapes (False if it predates digests)."""
    if "shape_digest" not in data:
        return False
    if str(data["shape_digest"]) != shape_digest(task):
        raise SimAssemblyError(f"dataset {path} was built from other {task.name} shapes (task file or generator changed "
                               f"since); rebuild it with: python -m simassembly.dataset --task {task.name} --split "
                               f"{'test' if 'test' in path.name else 'train'}")
    return True


def symmetry_arrays(sym: Symmetry) -> tuple[np.ndarray, np.ndarray, int]:
    """(axis (3,) or zeros, discrete (MAX_DISCRETE,3,3) padded with identity, number of discrete elements)."""
    axis = np.zeros(3) if sym.continuous_axis is None else np.asarray(sym.continuous_axis, float)
    disc = np.tile(np.eye(3), (MAX_DISCRETE, 1, 1))
    n = min(len(sym.discrete), MAX_DISCRETE)
    disc[:n] = np.asarray(sym.discrete[:n])
    return axis, disc, n


def surface_cloud(pair_part_mesh, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points evenly spread over a mesh surface (area-weighted samples, then farthest-point thinning)."""
    import trimesh

    from ..pointclouds import farthest_point_sample

    pts, _ = trimesh.sample.sample_surface(pair_part_mesh, 6 * n, seed=int(rng.integers(2**31)))
    return farthest_point_sample(np.asarray(pts), n, rng)


def full_sample(pair: ObjectPair, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Both parts' surface clouds, each moved to a random pose; ``m_*`` take them back to canonical."""
    out: dict[str, np.ndarray] = {}
    for key, part in (("a", pair.a), ("b", pair.b)):
        T_obs_canon = make_pose(random_rotation(rng), rng.uniform(-0.3, 0.3, size=3))
        canon = surface_cloud(part.mesh, n, rng)
        out[f"cloud_{key}"] = canon @ T_obs_canon[:3, :3].T + T_obs_canon[:3, 3]
        out[f"m_{key}"] = invert_pose(T_obs_canon)
    return out


def camera_sample(task: TaskSpec, pair: ObjectPair, rng: np.random.Generator, n: int,
                  sensor: SensorModel = IDEAL) -> dict[str, np.ndarray]:
    """The pair in a trial scene at a random pose, scanned by the depth cameras as ``sensor`` reports them."""
    from ..sim.perception import CameraConfig, scan_clouds
    from ..sim.scene import build_scene

    scene = build_scene(task, pair, rng)
    cloud_a, cloud_b = scan_clouds(scene, CameraConfig(n_points=n, sensor=sensor), rng)
    return {"cloud_a": cloud_a, "cloud_b": cloud_b, "m_a": invert_pose(scene.pose_a()), "m_b": invert_pose(scene.pose_b())}


def build_dataset(task: TaskSpec, split: str, n_shapes: int, n_points: int = 1024, seed: int = 0,
                  progress: bool = True, sensor: str = "ideal", sensor_noise_scale: float = 1.0,
                  sensor_randomise: tuple[float, float] | None = None, scans_per_shape: int = 1) -> dict[str, np.ndarray]:
    """Arrays over samples: ``{full,cam}_{cloud,m}_{a,b}``, symmetries, shape seeds; ``sensor`` (text) says how
    the camera clouds were scanned: the preset ``sensor`` with its noise times ``sensor_noise_scale``, and with
    ``sensor_randomise = (lo, hi)`` each sample's noise magnitudes scaled again by factors drawn from [lo, hi]
    (:meth:`~simassembly.sim.sensor.SensorModel.randomised`). The ideal sensor's clouds are the plain render's.

    ``scans_per_shape`` K: each shape gives K samples in a row, sample k drawn (poses, scene, sensor noise) as
    the one sample of a build with ``seed + k``; a network sees each shape under K noise draws instead of
    learning one draw's pattern."""
    if split not in ("train", "test"):
        raise UnknownNameError("split", split, ("train", "test"))
    if isinstance(scans_per_shape, bool) or not isinstance(scans_per_shape, int | np.integer) or scans_per_shape < 1:
        raise ConfigError(f"scans per shape {scans_per_shape!r}: must be an integer >= 1")
    model = get_sensor(sensor, sensor_noise_scale)
    if sensor_randomise is not None:
        model.randomised(np.random.default_rng(0), *sensor_randomise)  # a bad range fails before the first shape
        if model.is_ideal:  # every draw would be the exact render, under a label that says it was randomised
            raise ConfigError(f"sensor randomisation {sensor_randomise!r}: sensor {sensor!r} at noise scale "
                              f"{sensor_noise_scale!r} has no noise to randomise; use a sensor with noise "
                              f"({', '.join(noisy_sensor_names())}) at a scale > 0")
    seeds = list(task.train_seeds if split == "train" else task.test_seeds)[:n_shapes]
    rows: dict[str, list[np.ndarray]] = {}
    it = seeds
    if progress:
        from tqdm import tqdm

        it = tqdm(seeds, desc=f"{task.name}/{split}", unit="shape", file=sys.stderr)
    for shape_seed in it:
        pair = task.make_pair(shape_seed)
        for scan in range(scans_per_shape):
            rng = np.random.default_rng([seed + scan, shape_seed, 0xDA7A])
            sample = {f"full_{k}": v for k, v in full_sample(pair, n_points, rng).items()}
            sample_sensor = model.randomised(rng, *sensor_randomise) if sensor_randomise is not None else model
            sample.update({f"cam_{k}": v for k, v in camera_sample(task, pair, rng, n_points, sample_sensor).items()})
            for key, sym in (("a", pair.symmetry_a), ("b", pair.symmetry_b)):
                axis, disc, nd = symmetry_arrays(sym)
                sample[f"sym_axis_{key}"], sample[f"sym_disc_{key}"], sample[f"sym_n_{key}"] = axis, disc, np.array(nd)
            sample["shape_seed"] = np.array(shape_seed)
            for k, v in sample.items():
                rows.setdefault(k, []).append(np.asarray(v))
    data = {k: np.stack(v) for k, v in rows.items()}
    data["shape_digest"] = np.array(shape_digest(task))
    data["sensor"] = np.array(sensor_label(sensor, sensor_noise_scale, sensor_randomise))
    data["perception"] = np.array(perception_tag(model))
    data["scans_per_shape"] = np.array(scans_per_shape)
    for k in list(data):
        if k.startswith(("full_cloud", "cam_cloud")):
            data[k] = data[k].astype(np.float32)
    return data


def sensor_label(sensor: str, noise_scale: float = 1.0, randomise: tuple[float, float] | None = None) -> str:
    """How a dataset's camera clouds were scanned, as its ``sensor`` entry says: ``"realistic x1.5, randomised 0.5..2"``."""
    text = sensor if noise_scale == 1 else f"{sensor} x{noise_scale:g}"
    return text if randomise is None else f"{text}, randomised {randomise[0]:g}..{randomise[1]:g}"


def dataset_path(out_dir: Path, task: str, split: str) -> Path:
    return Path(out_dir) / f"{task}_{split}.npz"


def load_dataset(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise SimAssemblyError(f"cannot read dataset {path}: {exc}; build it with python -m simassembly.dataset") from exc


@dataclass(frozen=True)
class TrainingSets:
    """The train-split datasets a training run reads (``learning.training.TrainingData``)."""

    sets: tuple[tuple[str, Path, dict[str, np.ndarray]], ...]  # (task, file, arrays): tasks outer, folders inner
    folders: tuple[Path, ...]  # in the order given

    @property
    def flag_folders(self) -> tuple[Path, ...]:
        """The folders a training command names with ``--data``: none when they are :data:`DEFAULT_DIR` alone."""
        return () if list(self.folders) == [DEFAULT_DIR] else self.folders


def load_training_data(tasks: Sequence[str], data_dir: Path | Sequence[Path]) -> TrainingSets:
    """Every task's ``<task>_train.npz`` in each folder of ``data_dir`` (one folder, or several: e.g. the exact
    render's clouds and a noisy sensor's, mixed), each checked against the task's current shapes. Every file is
    found before any is read, so a missing one fails fast."""
    folders = [Path(data_dir)] if isinstance(data_dir, str | Path) else [Path(d) for d in data_dir]
    if not folders:
        raise ConfigError("--data: no dataset folder given")
    if len(set(folders)) < len(folders):
        raise ConfigError(f"--data {' '.join(map(str, folders))}: a folder is named twice; its samples would count double")
    for t in tasks:
        get_task(t)
        for folder in folders:
            p = dataset_path(folder, t, "train")
            if not p.exists():
                raise SimAssemblyError(f"no dataset {p}; build it with: python -m simassembly.dataset --task {t} --out {folder}")
    sets = []
    for t in tasks:
        for folder in folders:
            p = dataset_path(folder, t, "train")
            d = load_dataset(p)
            if not check_digest(d, get_task(t), p):
                print(f"warning: {p} predates shape digests; it cannot be checked against the current shapes", file=sys.stderr)
            sets.append((t, p, d))
    return TrainingSets(tuple(sets), tuple(folders))
