"""Train the two-step pose network on a task's dataset (or several tasks'): resumable, time-budgeted.

    python -m simassembly.train --task bread [--minutes 20] [--out policies/twobytwo]
    python -m simassembly.train --task cup,flower,bread,plug --name all   # multi-task

Reads ``data/<task>_train.npz`` (``python -m simassembly.dataset``). Every
shape gives two samples: its full surface clouds and its camera clouds. Each
step draws a batch, subsamples each cloud to the network's point count and
applies a fresh uniformly random rotation to both clouds of a pair. The last
``--val-frac`` of the shapes is held out for validation (train split still:
test shapes are never read here).

Two-step strategy (paper): Branch B learns B's pose from B's cloud; Branch A
learns A's pose from A's cloud and B moved to canonical by B's *ground-truth*
pose. The branches share no parameters, so one optimiser over both is two
separate trainings. A checkpoint (model, optimiser, step, RNG, config) is
written every ``--save-every`` steps to ``<out>/<name>.ckpt.pt``; rerunning
the same command resumes it. The final weights go to ``<out>/<name>.pt`` with
a model card ``<out>/<name>.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from .errors import CheckpointError, ConfigError, SimAssemblyError
from .eval.datasets import DEFAULT_DIR, check_digest, dataset_path, load_dataset
from .geometry import Symmetry, make_pose, random_rotation
from .learning.checkpoints import FORMAT
from .learning.models import arch_of, build_network
from .learning.rotations import SymmetryBatch
from .learning.se3assembly import SE3AssemblyConfig
from .learning.twostep import AxisInfo, TwoStepConfig, pose_loss, targets_from_matrix
from .outputs import check_output_dir, check_output_file
from .tasks import get_task, is_task_path

DEFAULT_OUT = Path("policies/twobytwo")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    tasks: tuple[str, ...]
    name: str
    minutes: float = 20.0
    max_steps: int = 100_000
    batch: int = 8
    lr: float = 1e-3
    weight_decay: float = 0.0
    val_frac: float = 0.1
    save_every: int = 100
    seed: int = 0
    threads: int = 2
    # a fixed step budget (the LR schedule runs over it; ``minutes`` is then only a cap): equal budgets
    # across architectures whatever else the machine is doing
    steps: int | None = None
    # fine-tune: start from this policy file's weights (a finished ``<name>.pt``) instead of random ones;
    # its own training time is recorded in the card (``prior_minutes``) so budgets add up honestly
    init: str | None = None
    # 256 points: the kNN graph is quadratic in N; 512 points cost 5x per step on these CPUs
    model: TwoStepConfig | SE3AssemblyConfig = dataclasses.field(default_factory=lambda: TwoStepConfig(n_points=256))

    def __post_init__(self) -> None:
        # every budget and size is checked here, so a bad flag fails before any data is read
        if not self.tasks or not all(isinstance(t, str) and t for t in self.tasks):
            raise ConfigError(f"--task {','.join(map(str, self.tasks))!r}: give one task or several separated by commas")
        if not isinstance(self.name, str) or not self.name or self.name in (".", "..") or "/" in self.name \
                or "\\" in self.name:
            raise ConfigError(f"--name {self.name!r}: must be a plain file name (no folder separators)")
        _positive("--minutes", self.minutes)
        _positive("--lr", self.lr)
        _positive_int("--max-steps", self.max_steps)
        _positive_int("--batch", self.batch)
        _positive_int("--threads", self.threads)
        _positive_int("--save-every", self.save_every)
        if self.steps is not None:
            _positive_int("--steps", self.steps)
        if _number(self.weight_decay) is None or self.weight_decay < 0:
            raise ConfigError(f"weight_decay {self.weight_decay!r}: must be a finite number >= 0")
        if _number(self.val_frac) is None or not 0.0 <= self.val_frac < 1.0:
            raise ConfigError(f"val_frac {self.val_frac!r}: must be a finite number in [0, 1)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer) or self.seed < 0:
            raise ConfigError(f"seed {self.seed!r}: must be an integer >= 0")

    @property
    def arch(self) -> str:
        return arch_of(self.model)


def _number(v: object) -> float | None:
    """``v`` as a finite float, or None (booleans are not numbers here)."""
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        return None
    return float(v) if math.isfinite(float(v)) else None


def _positive(flag: str, v: object) -> None:
    x = _number(v)
    if x is None or x <= 0:
        raise ConfigError(f"{flag} {v!r}: must be a finite number > 0")


def _positive_int(flag: str, v: object) -> None:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
        raise ConfigError(f"{flag} {v!r}: must be an integer >= 1")


class PairSamples:
    """Samples (full + camera clouds of every shape) of one or more tasks, as float64 arrays."""

    def __init__(self, datas: list[dict[str, np.ndarray]]):
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("cloud_a", "cloud_b", "m_a", "m_b")}
        syms: dict[str, list[np.ndarray]] = {k: [] for k in ("axis_a", "disc_a", "axis_b", "disc_b")}
        for d in datas:
            for kind in ("full", "cam"):
                for k in cols:
                    cols[k].append(d[f"{kind}_{k}"].astype(np.float64))
                for k in syms:
                    obj = k[-1]
                    syms[k].append(d[f"sym_{k[:-2]}_{obj}"])
        self.arrays = {k: np.concatenate(v) for k, v in {**cols, **syms}.items()}
        self.n = len(self.arrays["cloud_a"])
        # the rotation head's symmetry layout per sample (category-level annotation)
        for o in ("a", "b"):
            lay = [AxisInfo.from_symmetry(symmetry_from_arrays(ax, dc))
                   for ax, dc in zip(self.arrays[f"axis_{o}"], self.arrays[f"disc_{o}"], strict=True)]
            self.arrays[f"layout_{o}"] = np.array(lay, dtype=np.int64)

    def subset(self, idx: np.ndarray) -> PairSamples:
        out = object.__new__(PairSamples)
        out.arrays = {k: v[idx] for k, v in self.arrays.items()}
        out.n = len(idx)
        return out


def symmetry_from_arrays(axis: np.ndarray, disc: np.ndarray) -> Symmetry:
    """The dataset's padded symmetry arrays back to a Symmetry (padding repeats the identity)."""
    a = None if np.linalg.norm(axis) < 0.5 else np.asarray(axis, float)
    return Symmetry(continuous_axis=a, discrete=tuple(np.asarray(disc, float)))


def layout_info(layouts: np.ndarray) -> AxisInfo:
    return AxisInfo.batch([(int(p), bool(c), bool(d)) for p, c, d in layouts])


def make_batch(s: PairSamples, idx: np.ndarray, n_points: int, rng: np.random.Generator, rotate: bool = True):
    """Tensors for one batch: subsampled clouds, randomly rotated, with targets and symmetries."""
    pts_a, pts_b, ma, mb = [], [], [], []
    for i in idx:
        ca, cb = s.arrays["cloud_a"][i], s.arrays["cloud_b"][i]
        ca = ca[rng.choice(len(ca), n_points, replace=False)]
        cb = cb[rng.choice(len(cb), n_points, replace=False)]
        T = make_pose(random_rotation(rng)) if rotate else np.eye(4)
        R = T[:3, :3]
        pts_a.append(ca @ R.T)
        pts_b.append(cb @ R.T)
        Tinv = T.T.copy()  # a pure rotation
        ma.append(s.arrays["m_a"][i] @ Tinv)
        mb.append(s.arrays["m_b"][i] @ Tinv)
    pts_a, pts_b, ma, mb = (np.stack(x) for x in (pts_a, pts_b, ma, mb))
    Ra, oa = targets_from_matrix(ma, pts_a.mean(1))
    Rb, ob = targets_from_matrix(mb, pts_b.mean(1))
    # B in its ground-truth canonical pose, Branch A's input during training
    canon_b = np.einsum("bij,bnj->bni", mb[:, :3, :3], pts_b) + mb[:, None, :3, 3]
    sym = lambda o: SymmetryBatch(  # noqa: E731
        axis=torch.as_tensor(s.arrays[f"axis_{o}"][idx], dtype=torch.float32),
        has_axis=torch.as_tensor(np.linalg.norm(s.arrays[f"axis_{o}"][idx], axis=1) > 0.5),
        discrete=torch.as_tensor(s.arrays[f"disc_{o}"][idx], dtype=torch.float32))
    f = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731
    return dict(pts_a=f(pts_a), pts_b=f(pts_b), canon_b=f(canon_b), Ra=f(Ra), oa=f(oa), Rb=f(Rb), ob=f(ob),
                sym_a=sym("a"), sym_b=sym("b"), info_a=layout_info(s.arrays["layout_a"][idx]),
                info_b=layout_info(s.arrays["layout_b"][idx]))


def losses(net, batch: dict, cfg: TwoStepConfig | SE3AssemblyConfig):
    pa, pb = net.training_poses(batch)
    lb = pose_loss(pb, batch["Rb"], batch["ob"], batch["sym_b"], cfg.lambda_rot, cfg.lambda_trans)
    la = pose_loss(pa, batch["Ra"], batch["oa"], batch["sym_a"], cfg.lambda_rot, cfg.lambda_trans)
    return la, lb


def evaluate(net, val: PairSamples, cfg: TwoStepConfig, rng: np.random.Generator, batch: int = 16) -> dict:
    """Mean errors on held-out shapes, Branch A fed B's *ground-truth* canonical cloud (its training condition)."""
    net.eval()
    sums = {"rot_a_deg": 0.0, "trans_a_mm": 0.0, "rot_b_deg": 0.0, "trans_b_mm": 0.0}
    with torch.no_grad():
        for start in range(0, val.n, batch):
            idx = np.arange(start, min(start + batch, val.n))
            la, lb = losses(net, make_batch(val, idx, cfg.n_points, rng), cfg)
            w = len(idx)
            sums["rot_a_deg"] += math.degrees(float(la.rot)) * w
            sums["trans_a_mm"] += 1000 * float(la.trans) * w
            sums["rot_b_deg"] += math.degrees(float(lb.rot)) * w
            sums["trans_b_mm"] += 1000 * float(lb.trans) * w
    net.train()
    return {k: v / max(val.n, 1) for k, v in sums.items()}


def save_policy(path: Path, net, cfg: TrainConfig, info: dict) -> None:
    payload = {"format": FORMAT, "arch": cfg.arch, "model_config": dataclasses.asdict(cfg.model),
               "train_config": {k: v for k, v in dataclasses.asdict(cfg).items() if k != "model"},
               "state_dict": {k: v.half() if v.is_floating_point() else v for k, v in net.state_dict().items()},
               "info": info}
    tmp = path.with_suffix(".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def output_paths(out_dir: Path, name: str) -> dict[str, Path]:
    """The files a training run writes, each checked (``simassembly.outputs``) and resolved through symlinks:
    ``policy`` (``<name>.pt``), ``card`` (``<name>.md``), ``resume`` (``<name>.ckpt.pt``). ``out_dir`` may hold
    other checkpoints (it is the policies' folder)."""
    out_dir = check_output_dir(out_dir, "--out", force=True)
    return {k: check_output_file(out_dir / f"{name}{ext}", "--out")
            for k, ext in (("policy", ".pt"), ("card", ".md"), ("resume", ".ckpt.pt"))}


def check_points(data: dict[str, np.ndarray], path: Path, n_points: int) -> None:
    """Every cloud of a dataset must have at least the network's ``n_points`` (they are subsampled, not repeated)."""
    for key in ("full_cloud_a", "full_cloud_b", "cam_cloud_a", "cam_cloud_b"):
        arr = data.get(key)
        if arr is None or arr.ndim != 3 or arr.shape[2] != 3:
            raise ConfigError(f"dataset {path}: no {key} array of shape (samples, points, 3); rebuild it with "
                              "python -m simassembly.dataset")
        if arr.shape[1] < n_points:
            raise ConfigError(f"dataset {path}: its clouds have {arr.shape[1]} points ({key}), fewer than the "
                              f"{n_points} the network samples; rebuild it with python -m simassembly.dataset "
                              f"--points {n_points} (or more)")


def train(cfg: TrainConfig, data_dir: Path | Sequence[Path], out_dir: Path) -> dict:
    """Train ``cfg`` on every task's ``<task>_train.npz`` in each folder of ``data_dir`` (one folder, or several:
    e.g. the exact render's clouds and a noisy sensor's, mixed) and write the checkpoint and card to ``out_dir``."""
    data_dirs = [Path(data_dir)] if isinstance(data_dir, str | Path) else [Path(d) for d in data_dir]
    if not data_dirs:
        raise ConfigError("--data: no dataset folder given")
    if len(set(data_dirs)) < len(data_dirs):
        raise ConfigError(f"--data {' '.join(map(str, data_dirs))}: a folder is named twice; its samples would count double")
    paths = output_paths(out_dir, cfg.name)  # before any data is read: a bad --out fails fast
    datas, data_tasks = [], []
    for t in cfg.tasks:  # every file found before any is read
        get_task(t)
        for folder in data_dirs:
            p = dataset_path(folder, t, "train")
            if not p.exists():
                raise SimAssemblyError(f"no dataset {p}; build it with: python -m simassembly.dataset --task {t} --out {folder}")
    for t in cfg.tasks:
        for folder in data_dirs:
            p = dataset_path(folder, t, "train")
            d = load_dataset(p)
            if not check_digest(d, get_task(t), p):
                print(f"warning: {p} predates shape digests; it cannot be checked against the current shapes", file=sys.stderr)
            check_points(d, p, cfg.model.n_points)
            datas.append(d)
            data_tasks.append(t)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    # hold out the last shapes of each task (in the order its datasets first give them): every sample of them in
    # every folder (full and camera, every scan of the shape), so no held-out shape is trained on in any dataset
    held: dict[str, set[int]] = {}
    for t in cfg.tasks:
        shapes = list(dict.fromkeys(int(x) for d, dt in zip(datas, data_tasks, strict=True) if dt == t for x in d["shape_seed"]))
        held[t] = set(shapes[len(shapes) - max(1, int(round(cfg.val_frac * len(shapes)))):])
    train_idx, val_idx, offset = [], [], 0
    full = PairSamples(datas)
    for d, t in zip(datas, data_tasks, strict=True):
        n = len(d["shape_seed"])
        is_val = np.array([int(x) in held[t] for x in d["shape_seed"]])
        for kind_off in (0, n):  # full block then camera block of this dataset
            base = offset + kind_off
            train_idx.extend((base + np.flatnonzero(~is_val)).tolist())
            val_idx.extend((base + np.flatnonzero(is_val)).tolist())
        offset += 2 * n
    train_set, val_set = full.subset(np.array(train_idx)), full.subset(np.array(val_idx))
    if train_set.n < cfg.batch:
        raise ConfigError(f"--batch {cfg.batch}: the datasets give only {train_set.n} training samples "
                          f"({', '.join(cfg.tasks)}); use a smaller batch or build more shapes")

    net = build_network(cfg.arch, cfg.model)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    paths["policy"].parent.mkdir(parents=True, exist_ok=True)
    ckpt = paths["resume"]
    step, elapsed, history = 0, 0.0, []
    rng = np.random.default_rng(cfg.seed)
    prior_minutes, prior_steps = 0.0, 0
    if cfg.init and not ckpt.exists():
        from .learning.checkpoints import load_network

        src, payload = load_network(Path(cfg.init))
        from .learning.models import config_from_dict

        arch = payload.get("arch", "twostep")
        if arch != cfg.arch or config_from_dict(arch, dict(payload["model_config"])) != cfg.model:
            raise ConfigError(f"--init {cfg.init}: its network config differs from this run's; fine-tuning needs the same one")
        net.load_state_dict(src.state_dict())
        prior_minutes = float(payload["info"].get("train_minutes", 0.0)) + float(payload["info"].get("prior_minutes", 0.0))
        prior_steps = int(payload["info"].get("steps", 0)) + int(payload["info"].get("prior_steps", 0))
    if ckpt.exists():
        try:  # tensors and plain data only: no code runs from the file
            state = torch.load(ckpt, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise CheckpointError(f"resume file {ckpt} is unsafe or corrupt ({type(exc).__name__}: "
                                  f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''}); "
                                  "delete it to train from the start") from exc
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["optim"])
        step, elapsed, history = state["step"], state["elapsed"], state["history"]
        rng.bit_generator.state = state["rng"]
        prior_minutes, prior_steps = state.get("prior", (prior_minutes, prior_steps))
        print(f"resumed {ckpt} at step {step} ({elapsed / 60:.1f} min)", file=sys.stderr)
    sched_total = cfg.steps or cfg.max_steps

    from tqdm import tqdm

    by_steps = cfg.steps is not None  # the bar counts what the budget counts
    bar = tqdm(total=cfg.steps if by_steps else int(cfg.minutes * 60), initial=step if by_steps else int(elapsed),
               unit="step" if by_steps else "s", desc=f"train {cfg.name}", file=sys.stderr)
    t_last = time.perf_counter()
    run_a = run_b = None
    while step < sched_total and elapsed < cfg.minutes * 60:
        idx = rng.choice(train_set.n, cfg.batch, replace=False)
        batch = make_batch(train_set, idx, cfg.model.n_points, rng)
        # cosine decay over the budget that is fixed: the step count if given, else the time
        progress = step / cfg.steps if cfg.steps else elapsed / (cfg.minutes * 60)
        for g in opt.param_groups:
            g["lr"] = cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(progress, 1.0))))
        la, lb = losses(net, batch, cfg.model)
        opt.zero_grad()
        (la.total + lb.total).backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        step += 1
        fa, fb = float(la.total.detach()), float(lb.total.detach())
        run_a = fa if run_a is None else 0.98 * run_a + 0.02 * fa
        run_b = fb if run_b is None else 0.98 * run_b + 0.02 * fb
        now = time.perf_counter()
        elapsed += now - t_last
        bar.update((step if by_steps else int(elapsed)) - bar.n)
        t_last = now
        if step % 20 == 0:
            bar.set_postfix_str(f"step {step} loss A {run_a:.3f} B {run_b:.3f} "
                                f"(rot A {math.degrees(float(la.rot)):.0f} deg, B {math.degrees(float(lb.rot)):.0f} deg)")
        if step % cfg.save_every == 0:
            history.append({"step": step, "minutes": elapsed / 60, "loss_a": run_a, "loss_b": run_b})
            tmp = ckpt.with_suffix(".tmp")
            torch.save({"model": net.state_dict(), "optim": opt.state_dict(), "step": step, "elapsed": elapsed,
                        "history": history, "rng": rng.bit_generator.state, "prior": (prior_minutes, prior_steps)}, tmp)
            tmp.replace(ckpt)
    bar.close()
    val = evaluate(net, val_set, cfg.model, np.random.default_rng(123))
    layouts = {}
    for t, d in zip(data_tasks, datas, strict=True):  # a task's first dataset (its folders share the shapes' symmetries)
        layouts.setdefault(t, {o: [int(x) for x in AxisInfo.from_symmetry(symmetry_from_arrays(d[f"sym_axis_{o}"][0], d[f"sym_disc_{o}"][0]))]
                               for o in ("a", "b")})
    of_task = lambda t: [d for d, dt in zip(datas, data_tasks, strict=True) if dt == t]  # noqa: E731
    info = {"steps": step, "train_minutes": elapsed / 60, "prior_minutes": prior_minutes, "prior_steps": int(prior_steps),
            "init": cfg.init, "n_train_samples": train_set.n, "n_val_samples": val_set.n,
            "val": val, "history": history[-20:], "tasks": list(cfg.tasks), "layouts": layouts,
            # how each task's camera clouds were scanned (a dataset from before sensor models was ideal), " + " between
            # the folders of a mix; the scans per shape summed over them
            "camera_sensor": {t: " + ".join(str(d["sensor"]) if "sensor" in d else "ideal" for d in of_task(t)) for t in cfg.tasks},
            "scans_per_shape": {t: sum(int(d["scans_per_shape"]) if "scans_per_shape" in d else 1 for d in of_task(t))
                                for t in cfg.tasks},
            "data_dir": str(data_dirs[0]) if len(data_dirs) == 1 else [str(d) for d in data_dirs]}
    save_policy(paths["policy"], net, cfg, info)
    write_model_card(paths["card"], cfg, info, sum(p.numel() for p in net.parameters()), out_dir=Path(out_dir))
    return info


def train_command(cfg: TrainConfig, out_dir: Path | None = None, data_dir: Path | Sequence[Path] | None = None) -> str:
    """The ``python -m simassembly.train`` command line that trains ``cfg`` (``data_dir``: its ``--data``, one
    folder or several)."""
    m = cfg.model
    parts = ["python -m simassembly.train", f"--task {','.join(cfg.tasks)}", f"--name {cfg.name}"]
    if cfg.arch != "twostep":
        parts.append(f"--arch {cfg.arch}")
    else:
        if m.encoder != "vn_dgcnn":
            parts.append(f"--encoder {m.encoder}")
        if tuple(m.k) == (16,):
            parts.append("--single-scale")
        if m.joint:
            parts.append("--joint")
        if m.a_translation != "equivariant":
            parts.append(f"--a-translation {m.a_translation}")
    if cfg.steps:
        parts.append(f"--steps {cfg.steps}")
    if cfg.init:
        parts.append(f"--init {cfg.init}")
    if cfg.lr != 1e-3:
        parts.append(f"--lr {cfg.lr:g}")
    parts += [f"--minutes {cfg.minutes:g}", f"--threads {cfg.threads}"]
    folders = [] if data_dir is None else [Path(data_dir)] if isinstance(data_dir, str | Path) else [Path(d) for d in data_dir]
    if folders != [DEFAULT_DIR]:
        parts += [f"--data {d}" for d in folders]
    if out_dir is not None:
        parts.append(f"--out {out_dir}")
    return " ".join(parts)


def _network_description(cfg: TrainConfig, n_params: int) -> str:
    m = dataclasses.asdict(cfg.model)
    if cfg.arch == "se3assembly":
        return f"""SE(3)-Assembly baseline (Wu et al. 2023; `simassembly/learning/se3assembly.py`): one shared
single-scale VN-DGCNN encoder (kNN {m['k']}, {m['channels']} vector channels x {m['n_layers']} layers, {m['feat_channels']}
output channels) for both objects, cross-object correlation of their invariant channel Gram matrices
mixing each object's equivariant feature, a VN regressor per role giving two rotation vectors
(Gram-Schmidt, the first on the category symmetry axis) and a translation offset; both poses in
one pass (no canonical-B step). {m['n_points']} points per cloud; {n_params:,} parameters; float16 weights."""
    design = "joint (w/o two-step: shared encoder, Branch A sees B as observed)" if m["joint"] else \
        "two-step (Branch B: B's pose; Branch A: A's pose from A and B moved to canonical by B's pose)"
    return f"""2BY2 network, {design}. Encoder `{m['encoder']}`
({'equivariant, Vector Neurons' if m['encoder'] == 'vn_dgcnn' else 'not equivariant: trained with SO(3) augmentation'}),
kNN {tuple(m['k'])}, dynamic graph {m['dynamic_graph']}, {m['channels']} channels x {m['n_layers']} layers,
{m['feat_channels']} output channels; Branch A translation head `{m['a_translation']}`; {m['n_points']} points per
cloud; {n_params:,} parameters; weights stored as float16. Rotation head: one vector on the object's symmetry
axis, the second axis from the top eigenvector of a per-point second moment (discrete symmetry) or
Gram-Schmidt (continuous/none); the symmetry layout is category-level and stored in the checkpoint;
Branch A scales each of A's vector channels by one invariant scalar of B."""


def _data_text(info: dict) -> str:
    folders = info.get("data_dir") or str(DEFAULT_DIR)
    folders = [folders] if isinstance(folders, str) else list(folders)
    return " + ".join(f"`{Path(f).name}/<task>_train.npz`" for f in folders)


def _scans_text(info: dict) -> str:
    counts = sorted(set((info.get("scans_per_shape") or {}).values()) or {1})
    return "once" if counts == [1] else f"{'/'.join(map(str, counts))} times (a fresh pose, scene and noise draw each)"


def _sensor_text(info: dict) -> str:
    sensors = info.get("camera_sensor") or {}
    if len(set(sensors.values())) <= 1:
        return f"`{next(iter(sensors.values()), 'ideal')}`"
    return ", ".join(f"{t}: `{s}`" for t, s in sensors.items())


def _prior_text(info: dict) -> str:
    if not info.get("init"):
        return ""
    total = info["train_minutes"] + info["prior_minutes"]
    return (f", fine-tuned from `{info['init']}` which had {info['prior_steps']} steps in {info['prior_minutes']:.1f} min: "
            f"**{total:.1f} min in all**")


def write_model_card(path: Path, cfg: TrainConfig, info: dict, n_params: int, out_dir: Path | None = None) -> None:
    """The card: what was trained on what, for how long, and how it scores on held-out train-split shapes.
    ``out_dir``: the ``--out`` the command was given [the card's folder]."""
    v = info["val"]
    m = dataclasses.asdict(cfg.model)
    budget = f"{cfg.steps} steps (fixed)" if cfg.steps else f"{cfg.minutes:g} min (time budget)"
    text = f"""# pose-network checkpoint `{cfg.name}` ({cfg.arch})

Trained by `{train_command(cfg, out_dir or path.parent, info.get("data_dir"))}`.

- Network: {_network_description(cfg, n_params)}
- Tasks: {', '.join(cfg.tasks)}; data {_data_text(info)} from `python -m simassembly.dataset`
  (train shape seeds only; each shape {_scans_text(info)} as full surface clouds at a random pose and as camera
  clouds from a trial scene). {info['n_train_samples']} training samples, {info['n_val_samples']} held out
  (the last {cfg.val_frac:.0%} of the train shapes).
- Camera clouds scanned with the depth-sensor model {_sensor_text(info)} (`python -m simassembly.dataset
  --sensor ...`; docs/guides/sensors.md, "Depth sensor model").
- Loss: {m['lambda_trans']:g} x L1(offset [m]) + {m['lambda_rot']:g} x geodesic [rad], minimised over symmetry.
  Adam lr {cfg.lr:g} with cosine decay over the budget ({budget}), batch {cfg.batch}, fresh random rotation
  and point subset per sample per step.
- Training: {info['steps']} steps in {info['train_minutes']:.1f} min on {cfg.threads} CPU thread(s){_prior_text(info)}.

## Held-out (train-split) shapes, Branch A fed ground-truth canonical B (two-step) / as trained (joint)

| | rotation [deg] | offset L1 [mm] |
|---|---|---|
| A | {v['rot_a_deg']:.1f} | {v['trans_a_mm']:.1f} |
| B | {v['rot_b_deg']:.1f} | {v['trans_b_mm']:.1f} |

Test-shape pose benchmark and robot trials: see below (appended by
`python -m simassembly.bench_pose --task <task> --card {path.name}`) and README.md, "Results".
"""
    path.write_text(text)


def model_config(arch: str = "twostep", encoder: str = "vn_dgcnn", single_scale: bool = False, joint: bool = False,
                 a_translation: str = "equivariant") -> TwoStepConfig | SE3AssemblyConfig:
    """The CPU-sized network config for an architecture and its ablation switches (256 points)."""
    if arch == "se3assembly":
        if encoder != "vn_dgcnn" or single_scale or joint or a_translation != "equivariant":
            raise ConfigError("--arch se3assembly takes none of --encoder/--single-scale/--joint/--a-translation")
        return SE3AssemblyConfig(n_points=256)
    model = TrainConfig.__dataclass_fields__["model"].default_factory()
    if single_scale:
        model = model.single_scale(16)
    return dataclasses.replace(model, encoder=encoder, joint=joint, a_translation=a_translation)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.train",
                                description="Train a pose network (2BY2 two-step, its ablations, or the SE(3)-Assembly baseline).")
    p.add_argument("--task", required=True, help="a task, or several separated by commas (multi-task)")
    p.add_argument("--name", default=None, help="checkpoint name [the task name]")
    p.add_argument("--minutes", type=float, default=20.0, help="training time budget [20]")
    p.add_argument("--max-steps", type=int, default=100_000)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--data", type=Path, action="append", default=None,
                   help=f"a folder of datasets; repeat it to train on a mix (e.g. exact and noisy clouds) [{DEFAULT_DIR}]")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--arch", default="twostep", choices=("twostep", "se3assembly"),
                   help="network: the 2BY2 two-step network or the SE(3)-Assembly baseline [twostep]")
    p.add_argument("--encoder", default="vn_dgcnn", choices=("vn_dgcnn", "pointnet", "dgcnn"),
                   help="twostep encoder (ablation: pointnet, dgcnn) [vn_dgcnn]")
    p.add_argument("--single-scale", action="store_true", help="ablation: one kNN scale (k=16)")
    p.add_argument("--joint", action="store_true", help="ablation: joint prediction, no canonical-B step")
    p.add_argument("--init", default=None, help="fine-tune: start from this finished checkpoint's weights")
    p.add_argument("--steps", type=int, default=None,
                   help="fixed step budget (LR schedule over steps; --minutes is then a cap)")
    p.add_argument("--a-translation", default="equivariant", choices=("equivariant", "canonical"),
                   help="Branch A's translation head [equivariant]")
    a = p.parse_args(argv)
    try:  # a task file by path is known by its name from here on (datasets and checkpoints are named by it)
        tasks = tuple(get_task(t).name if is_task_path(t) else t for t in (x.strip() for x in a.task.split(",")) if t)
        model = model_config(a.arch, encoder=a.encoder, single_scale=a.single_scale, joint=a.joint,
                             a_translation=a.a_translation)
        cfg = TrainConfig(tasks=tasks, name=a.name or "_".join(tasks), minutes=a.minutes, max_steps=a.max_steps,
                          batch=a.batch, lr=a.lr, threads=a.threads, steps=a.steps, init=a.init,
                          model=model)
        info = train(cfg, a.data or [DEFAULT_DIR], a.out)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in info.items() if k != "history"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
