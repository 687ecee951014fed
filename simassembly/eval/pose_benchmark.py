"""Pose benchmark on held-out test shapes: RMSE(T), MAE(T), RMSE(R), median geodesic, Chamfer — markdown.

    python -m simassembly.bench_pose --task bread --policy twobytwo [--shapes 20] [--data data/]

Uses ``<data>/<task>_test.npz`` (built here from the task's *test* shape seeds
when missing: full surface clouds at random poses and camera clouds from a
trial scene); with a sensor model other than the ideal one the camera clouds
are that sensor's, cached as ``<data>/<task>_test_<sensor>.npz``. Prints one table per cloud kind (full, camera) with a row per
object (A, B) and their mean, plus the policy's median inference time per pair.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from ..errors import SimAssemblyError
from ..geometry import Symmetry
from ..outputs import replace_atomically
from ..policies import PolicyOptions, make_policy
from ..sim.sensor import get_sensor, perception_tag
from ..tasks import get_task
from .datasets import build_dataset, check_digest, dataset_path, load_dataset, sensor_label
from .metrics import pose_errors


def _symmetries(data: dict[str, np.ndarray], obj: str) -> list[Symmetry]:
    out = []
    for axis, disc, n in zip(data[f"sym_axis_{obj}"], data[f"sym_disc_{obj}"], data[f"sym_n_{obj}"], strict=True):
        a = None if np.linalg.norm(axis) < 0.5 else np.asarray(axis, float)
        out.append(Symmetry(continuous_axis=a, discrete=tuple(np.asarray(disc[: int(n)], float))))
    return out


METRICS = ("rmse_t", "mae_t", "rmse_r_deg", "median_geodesic_deg", "chamfer")
KINDS = {"full": "full surface clouds", "cam": "camera clouds"}


def held_out_path(data_dir: Path, task_name: str, sensor: str = "ideal", sensor_noise_scale: float = 1.0) -> Path:
    """Where the test clouds of ``sensor`` (times ``sensor_noise_scale``) are cached: the ideal sensor's in
    the plain ``<task>_test.npz``, any other's in a file of its own named by its label."""
    label = sensor_label(sensor, sensor_noise_scale)
    if label == "ideal":
        return dataset_path(data_dir, task_name, "test")
    slug = "".join(c if c.isalnum() else "_" for c in label)
    return Path(data_dir) / f"{task_name}_test_{slug}.npz"


def held_out_data(task_name: str, n_shapes: int, data_dir: Path, sensor: str = "ideal",
              sensor_noise_scale: float = 1.0) -> dict[str, np.ndarray]:
    """The first ``n_shapes`` test-split shapes, camera clouds scanned by ``sensor`` (times
    ``sensor_noise_scale``), from the cache of :func:`held_out_path` (built when missing, short, from other
    shapes or from another sensor)."""
    task = get_task(task_name)
    get_sensor(sensor, sensor_noise_scale)  # a bad name or scale fails before any shape is built
    path = held_out_path(data_dir, task.name, sensor, sensor_noise_scale)
    label = sensor_label(sensor, sensor_noise_scale)
    data = load_dataset(path) if path.exists() else None
    if data is not None:
        try:
            check_digest(data, task, path)
        except SimAssemblyError:
            data = None  # test data is a cache: rebuild it from the current shapes
    if data is not None and str(data.get("sensor", "ideal")) != label:
        data = None  # clouds of another sensor (or from before sensor models, when they were all ideal)
    model = get_sensor(sensor, sensor_noise_scale)
    if data is not None and str(data.get("perception", perception_tag(model, version=1))) != perception_tag(model):
        data = None  # clouds of an older perception pipeline (sim/sensor.py, PERCEPTION_VERSION)
    if data is None or len(data["shape_seed"]) < n_shapes:
        data = build_dataset(task, "test", n_shapes, sensor=sensor, sensor_noise_scale=sensor_noise_scale)
        replace_atomically(path, lambda f: np.savez_compressed(f, **data), binary=True)
    return {k: v[:n_shapes] if v.ndim else v for k, v in data.items()}


def measure(task_name: str, policy_name: str, n_shapes: int, data_dir: Path, checkpoint: str | None = None,
            options: PolicyOptions | None = None, sensor: str = "ideal", sensor_noise_scale: float = 1.0) -> dict:
    """Pose errors of a learned policy on test shapes: ``{"full"|"cam": {"a"|"b"|"mean": {metric: value}}}``
    (metrics :data:`METRICS`, [m], [deg], [m^2]) plus ``latency_ms`` (median, max), ``shapes`` and ``sensor``
    (the camera clouds' sensor label)."""
    task = get_task(task_name)
    opts = dict(options or ())
    if checkpoint:
        opts["checkpoint"] = checkpoint
    # every input checked (the policy built, the sensor named) before the test data is built and written
    policy = make_policy(policy_name, task=task.name, options=opts)
    if policy.uses_ground_truth:
        raise SimAssemblyError(f"policy {policy_name!r} reads ground truth; the pose benchmark is for learned policies")
    get_sensor(sensor, sensor_noise_scale)
    data = held_out_data(task.name, n_shapes, data_dir, sensor, sensor_noise_scale)
    syms = {o: _symmetries(data, o) for o in ("a", "b")}
    out: dict = {"shapes": int(len(data["shape_seed"])), "sensor": sensor_label(sensor, sensor_noise_scale)}
    latencies = []
    for kind in KINDS:
        preds = {"a": [], "b": []}
        for i in range(len(data["shape_seed"])):
            t0 = time.perf_counter()
            p = policy.predict(data[f"{kind}_cloud_a"][i].astype(np.float64), data[f"{kind}_cloud_b"][i].astype(np.float64))
            latencies.append(time.perf_counter() - t0)
            preds["a"].append(p.m_a)
            preds["b"].append(p.m_b)
        rows = {}
        for o in ("a", "b"):
            e = pose_errors(np.array(preds[o]), data[f"{kind}_m_{o}"], data[f"{kind}_cloud_{o}"].astype(np.float64), syms[o])
            rows[o] = dict(zip(METRICS, (float(e.rmse_t.mean()), float(e.mae_t.mean()), float(e.rmse_r_deg.mean()),
                                         float(np.median(e.geodesic_deg)), float(e.chamfer.mean())), strict=True))
        rows["mean"] = {m: (rows["a"][m] + rows["b"][m]) / 2 for m in METRICS}
        out[kind] = rows
    out["latency_ms"] = {"median": 1000 * statistics.median(latencies), "max": 1000 * max(latencies), "n": len(latencies)}
    return out


def format_benchmark(task_name: str, policy_name: str, res: dict) -> str:
    sensor = res.get("sensor", "ideal")
    lines = [f"## Pose benchmark: task {task_name}, policy {policy_name}, {res['shapes']} test shapes"
             + ("" if sensor == "ideal" else f", camera sensor {sensor}"), ""]
    for kind, title in KINDS.items():
        lines += [f"### {title}", "",
                  "| object | RMSE(T) [m] | MAE(T) [m] | RMSE(R) [deg] | median geodesic [deg] | Chamfer [m^2] |",
                  "|---|---|---|---|---|---|"]
        for o, label in (("a", "A"), ("b", "B"), ("mean", "mean")):
            r = res[kind][o]
            lines.append(f"| {label} | {r['rmse_t']:.4f} | {r['mae_t']:.4f} | {r['rmse_r_deg']:.2f} | "
                         f"{r['median_geodesic_deg']:.2f} | {r['chamfer']:.2e} |")
        lines.append("")
    lat = res["latency_ms"]
    lines.append(f"inference: median {lat['median']:.0f} ms per pair (max {lat['max']:.0f} ms), {lat['n']} pairs")
    return "\n".join(lines)


def benchmark(task_name: str, policy_name: str, n_shapes: int, data_dir: Path, checkpoint: str | None = None,
              sensor: str = "ideal", sensor_noise_scale: float = 1.0) -> str:
    """The markdown tables of :func:`measure`."""
    return format_benchmark(get_task(task_name).name, policy_name,
                            measure(task_name, policy_name, n_shapes, data_dir, checkpoint, sensor=sensor,
                                    sensor_noise_scale=sensor_noise_scale))
