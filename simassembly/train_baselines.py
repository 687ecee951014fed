"""Train the comparison set: the SE(3)-Assembly baseline and the 2BY2 ablations, equal step budgets.

    python -m simassembly.train_baselines [--task cup,flower,bread,plug] [--policies all] [--steps 600]
                                          [--workers 2] [--fresh]

Every policy in :data:`simassembly.policies.learned.LEARNED` except the
shipped ``twobytwo`` gets one checkpoint per task in its folder under
``policies/``, trained (:func:`simassembly.learning.training.train`) with that policy's
network, the same data, batch and a *fixed step budget* (so the budget is equal
whatever else the machine runs). ``twobytwo-matched`` is the shipped network's
exact design trained on the same step budget, the fair reference for the
others. Branch A's translation head follows the shipped checkpoint of each
task (bread: canonical), so an ablation changes one thing only. Existing
checkpoints are kept unless ``--fresh``. Jobs run in ``--workers`` processes,
one torch thread each.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
import sys
import time
from pathlib import Path

from .cli import add_fresh_argument, add_task_argument, tasks_of
from .errors import ConfigError, SimAssemblyError
from .tasks import get_task

DEFAULT_STEPS = 600
DEFAULT_TASKS = ("cup", "flower", "bread", "plug")
# relative cost per step on these CPUs (1 thread, 256 points), to start the slowest jobs first
_COST = {"twobytwo-matched": 56, "twobytwo-joint": 52, "twobytwo-single-scale": 44, "se3assembly": 33,
         "twobytwo-dgcnn": 29, "twobytwo-pointnet": 4}


#: Branch A's translation head per task, as in the shipped ``policies/twobytwo/<task>.pt`` (their model cards
#: say why: where A goes is a fact of B's canonical geometry, which the canonical head reads directly)
A_TRANSLATION = {"cup": "equivariant", "flower": "equivariant", "bread": "canonical", "plug": "canonical"}


def shipped_a_translation(task: str) -> str:
    """Branch A's translation head of the shipped network for ``task`` (:data:`A_TRANSLATION`)."""
    return A_TRANSLATION.get(task, "equivariant")


def job_config(policy: str, task: str, steps: int, minutes: float):
    """The :class:`~simassembly.learning.training.TrainConfig` of one (policy, task): the policy's network
    (its ``LEARNED`` spec), the task's Branch A head for a two-step network, ``steps`` steps capped at ``minutes``."""
    from .learning.training import TrainConfig, model_config
    from .policies.learned import expected_network

    kind = expected_network(policy)
    if kind.arch != "twostep":
        model = model_config(kind.arch)
    else:
        model = model_config("twostep", encoder=kind.encoder, single_scale=kind.single_scale, joint=kind.joint,
                             a_translation=shipped_a_translation(task))
    return TrainConfig(tasks=(task,), name=task, steps=steps, minutes=minutes, threads=1, model=model)


def _run(cfg, out: Path) -> tuple[int, float]:
    """Train one job in a worker: (exit status, wall time [s]); an error is printed, not raised."""
    from .eval.datasets import DEFAULT_DIR, load_training_data
    from .learning.training import output_paths, train

    t0 = time.perf_counter()
    try:
        output_paths(out, cfg.name)
        train(cfg, load_training_data(cfg.tasks, [DEFAULT_DIR]), out)
        rc = 0
    except SimAssemblyError as exc:
        print(f"error: {out / cfg.name}: {exc}", file=sys.stderr)
        rc = 2
    return rc, time.perf_counter() - t0


def _parser(choices: list[str]) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m simassembly.train_baselines", description=__doc__.split("\n")[0])
    add_task_argument(p, "tasks to train", default=DEFAULT_TASKS)
    p.add_argument("--policies", default="all", help=f"all, or some of: {', '.join(choices)}")
    p.add_argument("--steps", type=int, default=DEFAULT_STEPS, help=f"steps per checkpoint [{DEFAULT_STEPS}]")
    p.add_argument("--minutes", type=float, default=60.0, help="time cap per checkpoint [60]")
    p.add_argument("--workers", type=int, default=2, help="trainings at once, one process each [2]")
    add_fresh_argument(p, "retrain existing checkpoints", old=("--force",))
    return p


def _policies(spec: str, choices: list[str]) -> list[str]:
    pols = choices if spec == "all" else [x.strip() for x in spec.split(",") if x.strip()]
    bad = [x for x in pols if x not in choices]
    if bad or not pols:
        raise ConfigError(f"--policies {','.join(bad) or repr(spec)}: not a comparison policy; valid: all, {', '.join(choices)}")
    return pols


def main(argv: list[str] | None = None) -> int:
    from .policies import LEARNED_NAMES
    from .policies.learned import checkpoint_dir

    choices = [n for n in LEARNED_NAMES if n != "twobytwo"]
    a = _parser(choices).parse_args(argv)
    try:
        tasks = [get_task(t).name for t in tasks_of(a)]
        pols = _policies(a.policies, choices)
        if a.steps < 1 or a.workers < 1:
            raise ConfigError(f"--steps {a.steps}, --workers {a.workers}: must be >= 1")
        jobs = [(pol, t, job_config(pol, t, a.steps, a.minutes)) for pol in pols for t in tasks
                if a.fresh or not (checkpoint_dir(pol) / f"{t}.pt").exists()]
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    jobs.sort(key=lambda j: -_COST.get(j[0], 50))
    print(f"{len(jobs)} checkpoints to train ({a.steps} steps each), {a.workers} workers", file=sys.stderr)
    failed = 0
    with cf.ProcessPoolExecutor(a.workers, mp_context=mp.get_context("spawn")) as pool:
        futs = {pool.submit(_run, cfg, checkpoint_dir(pol)): (pol, t) for pol, t, cfg in jobs}
        for f in cf.as_completed(futs):
            pol, t = futs[f]
            rc, wall = f.result()
            failed += rc != 0
            print(f"{pol} {t}: rc {rc}, {wall / 60:.1f} min", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
