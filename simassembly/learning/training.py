"""Training the pose networks (2BY2 two-step, its ablations, the SE(3)-Assembly baseline): resumable, time-budgeted.

``python -m simassembly.train`` is its front end; :func:`train` is the whole run. Every shape of a
dataset (``python -m simassembly.dataset``; read by ``eval.datasets.load_training_data``) gives two
samples: its full surface clouds and its camera clouds. Each step draws a batch, subsamples each
cloud to the network's point count and applies a fresh uniformly random rotation to both clouds of
a pair. The last ``val_frac`` of the shapes is held out for validation (train split still: test
shapes are never read here).

Two-step strategy (paper): Branch B learns B's pose from B's cloud; Branch A learns A's pose from
A's cloud and B moved to canonical by B's *ground-truth* pose. The branches share no parameters, so
one optimiser over both is two separate trainings. A resume file (model, optimiser, step, RNG,
progress) is written every ``save_every`` steps to ``<out>/<name>.ckpt.pt``; training the same config
into the same folder again resumes it. The final weights go to ``<out>/<name>.pt``
(:mod:`.checkpoints` reads them) with a model card ``<out>/<name>.md``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from ..errors import CheckpointError, ConfigError
from ..geometry import Symmetry, make_pose, random_rotation
from ..outputs import check_output_dir, check_output_file, replace_atomically, write_text_atomic
from .checkpoints import FORMAT, load_network
from .models import arch_of, build_network, config_from_dict
from .rotations import SymmetryBatch
from .se3assembly import SE3AssemblyConfig
from .twostep import AxisInfo, TwoStepConfig, pose_loss, targets_from_matrix


class TrainingData(Protocol):
    """The datasets a run trains on (``eval.datasets.load_training_data`` reads them; this floor reads no files
    of tasks)."""

    @property
    def sets(self) -> Sequence[tuple[str, Path, Mapping[str, np.ndarray]]]:
        """(task, file, arrays) per dataset: tasks outer, folders inner (the order samples are numbered in)."""

    @property
    def folders(self) -> Sequence[Path]:
        """The dataset folders, in the order given."""

    @property
    def flag_folders(self) -> Sequence[Path]:
        """The folders the training command names with ``--data`` (none when they are the default folder)."""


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
    replace_atomically(path, lambda f: torch.save(payload, f), binary=True)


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


def split_held_out(cfg: TrainConfig, data: TrainingData) -> tuple[PairSamples, PairSamples]:
    """(train, validation) samples: the last ``cfg.val_frac`` of each task's shapes (in the order its datasets first
    give them) are held out, every sample of them in every folder (full and camera, every scan of the shape), so no
    held-out shape is trained on in any dataset."""
    held: dict[str, set[int]] = {}
    for t in cfg.tasks:
        shapes = list(dict.fromkeys(int(x) for dt, _, d in data.sets if dt == t for x in d["shape_seed"]))
        held[t] = set(shapes[len(shapes) - max(1, int(round(cfg.val_frac * len(shapes)))):])
    train_idx, val_idx, offset = [], [], 0
    full = PairSamples([d for _, _, d in data.sets])
    for t, _, d in data.sets:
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
    return train_set, val_set


@dataclasses.dataclass
class Progress:
    """Where a run stands: what a resume file stores besides the weights, optimiser and RNG."""

    step: int = 0
    elapsed: float = 0.0  # [s] training time so far, over every resume
    history: list[dict] = dataclasses.field(default_factory=list)  # running losses at each save
    prior_minutes: float = 0.0  # the ``--init`` checkpoint's own training time (and its priors') [min]
    prior_steps: int = 0


def _start_from_init(cfg: TrainConfig, net: torch.nn.Module, progress: Progress) -> None:
    """Fine-tuning: ``cfg.init``'s weights into ``net``, its budget into ``progress`` (refused if its network differs)."""
    src, payload = load_network(Path(cfg.init))
    arch = payload.get("arch", "twostep")
    if arch != cfg.arch or config_from_dict(arch, dict(payload["model_config"])) != cfg.model:
        raise ConfigError(f"--init {cfg.init}: its network config differs from this run's; fine-tuning needs the same one")
    net.load_state_dict(src.state_dict())
    progress.prior_minutes = float(payload["info"].get("train_minutes", 0.0)) + float(payload["info"].get("prior_minutes", 0.0))
    progress.prior_steps = int(payload["info"].get("steps", 0)) + int(payload["info"].get("prior_steps", 0))


def _resume(ckpt: Path, net: torch.nn.Module, opt: torch.optim.Optimizer, rng: np.random.Generator,
            progress: Progress) -> None:
    """The state of the resume file ``ckpt`` into the network, optimiser, RNG and ``progress``."""
    try:  # tensors and plain data only: no code runs from the file
        state = torch.load(ckpt, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"resume file {ckpt} is unsafe or corrupt ({type(exc).__name__}: "
                              f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''}); "
                              "delete it to train from the start") from exc
    net.load_state_dict(state["model"])
    opt.load_state_dict(state["optim"])
    progress.step, progress.elapsed, progress.history = state["step"], state["elapsed"], state["history"]
    rng.bit_generator.state = state["rng"]
    progress.prior_minutes, progress.prior_steps = state.get("prior", (progress.prior_minutes, progress.prior_steps))
    print(f"resumed {ckpt} at step {progress.step} ({progress.elapsed / 60:.1f} min)", file=sys.stderr)


def _save_resume(ckpt: Path, net: torch.nn.Module, opt: torch.optim.Optimizer, rng: np.random.Generator,
                 progress: Progress) -> None:
    """Write the resume file atomically (a temporary file, then a rename: a killed run leaves the last good one)."""
    state = {"model": net.state_dict(), "optim": opt.state_dict(), "step": progress.step, "elapsed": progress.elapsed,
             "history": progress.history, "rng": rng.bit_generator.state, "prior": (progress.prior_minutes, progress.prior_steps)}
    replace_atomically(ckpt, lambda f: torch.save(state, f), binary=True)


def _set_learning_rate(opt: torch.optim.Optimizer, cfg: TrainConfig, progress: Progress) -> None:
    """Cosine decay from ``cfg.lr`` to 5 % of it over the budget that is fixed: the step count if given, else the time."""
    done = progress.step / cfg.steps if cfg.steps else progress.elapsed / (cfg.minutes * 60)
    for g in opt.param_groups:
        g["lr"] = cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(done, 1.0))))


def _run_steps(cfg: TrainConfig, net: torch.nn.Module, opt: torch.optim.Optimizer, rng: np.random.Generator,
               train_set: PairSamples, ckpt: Path, progress: Progress) -> None:
    """Optimisation steps until the step budget (``cfg.steps``, else ``cfg.max_steps``) or the time budget
    (``cfg.minutes``) is spent, saving the resume file every ``cfg.save_every`` steps; a progress bar on stderr."""
    from tqdm import tqdm

    by_steps = cfg.steps is not None  # the bar counts what the budget counts
    bar = tqdm(total=cfg.steps if by_steps else int(cfg.minutes * 60),
               initial=progress.step if by_steps else int(progress.elapsed),
               unit="step" if by_steps else "s", desc=f"train {cfg.name}", file=sys.stderr)
    t_last = time.perf_counter()
    run_a = run_b = None
    while progress.step < (cfg.steps or cfg.max_steps) and progress.elapsed < cfg.minutes * 60:
        batch = make_batch(train_set, rng.choice(train_set.n, cfg.batch, replace=False), cfg.model.n_points, rng)
        _set_learning_rate(opt, cfg, progress)
        la, lb = losses(net, batch, cfg.model)
        opt.zero_grad()
        (la.total + lb.total).backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        progress.step += 1
        fa, fb = float(la.total.detach()), float(lb.total.detach())
        run_a = fa if run_a is None else 0.98 * run_a + 0.02 * fa
        run_b = fb if run_b is None else 0.98 * run_b + 0.02 * fb
        now = time.perf_counter()
        progress.elapsed += now - t_last
        bar.update((progress.step if by_steps else int(progress.elapsed)) - bar.n)
        t_last = now
        if progress.step % 20 == 0:
            bar.set_postfix_str(f"step {progress.step} loss A {run_a:.3f} B {run_b:.3f} "
                                f"(rot A {math.degrees(float(la.rot)):.0f} deg, B {math.degrees(float(lb.rot)):.0f} deg)")
        if progress.step % cfg.save_every == 0:
            progress.history.append({"step": progress.step, "minutes": progress.elapsed / 60, "loss_a": run_a, "loss_b": run_b})
            _save_resume(ckpt, net, opt, rng, progress)
    bar.close()


def _run_info(cfg: TrainConfig, data: TrainingData, progress: Progress, val: dict, n_train: int, n_val: int) -> dict:
    """The checkpoint's ``info``: budgets, sample counts, validation errors, the tasks' symmetry layouts and what
    scanned their camera clouds."""
    layouts: dict[str, dict[str, list[int]]] = {}
    for t, _, d in data.sets:  # a task's first dataset (its folders share the shapes' symmetries)
        layouts.setdefault(t, {o: [int(x) for x in AxisInfo.from_symmetry(symmetry_from_arrays(d[f"sym_axis_{o}"][0], d[f"sym_disc_{o}"][0]))]
                               for o in ("a", "b")})
    of_task = lambda t: [d for dt, _, d in data.sets if dt == t]  # noqa: E731
    folders = list(data.folders)
    return {"steps": progress.step, "train_minutes": progress.elapsed / 60, "prior_minutes": progress.prior_minutes,
            "prior_steps": int(progress.prior_steps), "init": cfg.init, "n_train_samples": n_train, "n_val_samples": n_val,
            "val": val, "history": progress.history[-20:], "tasks": list(cfg.tasks), "layouts": layouts,
            # how each task's camera clouds were scanned (a dataset from before sensor models was ideal), " + " between
            # the folders of a mix; the scans per shape summed over them
            "camera_sensor": {t: " + ".join(str(d["sensor"]) if "sensor" in d else "ideal" for d in of_task(t)) for t in cfg.tasks},
            "scans_per_shape": {t: sum(int(d["scans_per_shape"]) if "scans_per_shape" in d else 1 for d in of_task(t))
                                for t in cfg.tasks},
            "data_dir": str(folders[0]) if len(folders) == 1 else [str(d) for d in folders]}


def train(cfg: TrainConfig, data: TrainingData, out_dir: Path) -> dict:
    """Train ``cfg`` on ``data`` (``eval.datasets.load_training_data``: every task's ``<task>_train.npz`` in each
    of its folders) and write the policy file, its model card and the resume file to ``out_dir``; return the
    checkpoint's ``info``. A resume file of the same name there is continued."""
    paths = output_paths(out_dir, cfg.name)
    for _, path, d in data.sets:
        check_points(d, path, cfg.model.n_points)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    train_set, val_set = split_held_out(cfg, data)
    net = build_network(cfg.arch, cfg.model)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    paths["policy"].parent.mkdir(parents=True, exist_ok=True)
    ckpt = paths["resume"]
    rng = np.random.default_rng(cfg.seed)
    progress = Progress()
    if cfg.init and not ckpt.exists():
        _start_from_init(cfg, net, progress)
    if ckpt.exists():
        _resume(ckpt, net, opt, rng, progress)
    _run_steps(cfg, net, opt, rng, train_set, ckpt, progress)
    val = evaluate(net, val_set, cfg.model, np.random.default_rng(123))
    info = _run_info(cfg, data, progress, val, train_set.n, val_set.n)
    save_policy(paths["policy"], net, cfg, info)
    write_model_card(paths["card"], cfg, info, sum(p.numel() for p in net.parameters()), out_dir=Path(out_dir),
                     data_flags=data.flag_folders)
    return info


def train_command(cfg: TrainConfig, out_dir: Path | None = None, data_flags: Sequence[Path] = ()) -> str:
    """The ``python -m simassembly.train`` command line that trains ``cfg`` (``data_flags``: the folders its
    ``--data`` names; none for the default folder)."""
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
    parts += [f"--data {d}" for d in data_flags]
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
    folders = info["data_dir"]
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


def write_model_card(path: Path, cfg: TrainConfig, info: dict, n_params: int, out_dir: Path | None = None,
                     data_flags: Sequence[Path] = ()) -> None:
    """The card: what was trained on what, for how long, and how it scores on held-out train-split shapes.
    ``out_dir``: the ``--out`` the command was given [the card's folder]; ``data_flags``: its ``--data`` folders."""
    v = info["val"]
    m = dataclasses.asdict(cfg.model)
    budget = f"{cfg.steps} steps (fixed)" if cfg.steps else f"{cfg.minutes:g} min (time budget)"
    text = f"""# pose-network checkpoint `{cfg.name}` ({cfg.arch})

Trained by `{train_command(cfg, out_dir or path.parent, data_flags)}`.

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
    write_text_atomic(path, text)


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


