"""Train the comparison set: the SE(3)-Assembly baseline and the 2BY2 ablations, equal step budgets.

    python -m simassembly.train_baselines [--tasks cup,flower,bread,plug] [--policies all] [--steps 600]
                                          [--workers 2] [--force]

Every policy in :data:`simassembly.policies.learned.LEARNED` except the
shipped ``twobytwo`` gets one checkpoint per task in its folder under
``policies/``, trained by ``python -m simassembly.train`` with that policy's
flags, the same data, batch and a *fixed step budget* (so the budget is equal
whatever else the machine runs). ``twobytwo-matched`` is the shipped network's
exact design trained on the same step budget, the fair reference for the
others. Branch A's translation head follows the shipped checkpoint of each
task (bread: canonical), so an ablation changes one thing only. Existing
checkpoints are kept unless ``--force``. Jobs run in ``--workers`` processes,
one torch thread each.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
import shlex
import sys
import time

from .errors import ConfigError, SimAssemblyError
from .tasks import get_task

DEFAULT_STEPS = 600
# relative cost per step on these CPUs (1 thread, 256 points), to start the slowest jobs first
_COST = {"twobytwo-matched": 56, "twobytwo-joint": 52, "twobytwo-single-scale": 44, "se3assembly": 33,
         "twobytwo-dgcnn": 29, "twobytwo-pointnet": 4}


#: Branch A's translation head per task, as in the shipped ``policies/twobytwo/<task>.pt`` (their model cards
#: say why: where A goes is a fact of B's canonical geometry, which the canonical head reads directly)
A_TRANSLATION = {"cup": "equivariant", "flower": "equivariant", "bread": "canonical", "plug": "canonical"}


def shipped_a_translation(task: str) -> str:
    """Branch A's translation head of the shipped network for ``task`` (:data:`A_TRANSLATION`)."""
    return A_TRANSLATION.get(task, "equivariant")


def job_argv(policy: str, task: str, steps: int, minutes: float) -> list[str]:
    """``simassembly.train`` arguments for one (policy, task)."""
    from .policies.learned import LEARNED, checkpoint_dir

    flags = shlex.split(LEARNED[policy].train_flags)
    if "--arch" not in flags:
        flags += ["--a-translation", shipped_a_translation(task)]
    return ["--task", task, "--name", task, "--out", str(checkpoint_dir(policy)), "--steps", str(steps),
            "--minutes", f"{minutes:g}", "--threads", "1", *flags]


def _run(argv: list[str]) -> tuple[list[str], int, float]:
    from .train import main as train_main

    t0 = time.perf_counter()
    rc = train_main(argv)
    return argv, rc, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    from .policies import LEARNED_NAMES

    choices = [n for n in LEARNED_NAMES if n != "twobytwo"]
    p = argparse.ArgumentParser(prog="python -m simassembly.train_baselines", description=__doc__.split("\n")[0])
    p.add_argument("--tasks", default="cup,flower,bread,plug")
    p.add_argument("--policies", default="all", help=f"all, or some of: {', '.join(choices)}")
    p.add_argument("--steps", type=int, default=DEFAULT_STEPS, help=f"steps per checkpoint [{DEFAULT_STEPS}]")
    p.add_argument("--minutes", type=float, default=60.0, help="time cap per checkpoint [60]")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--force", action="store_true", help="retrain existing checkpoints")
    a = p.parse_args(argv)
    try:
        tasks = [get_task(t.strip()).name for t in a.tasks.split(",") if t.strip()]
        pols = choices if a.policies == "all" else [x.strip() for x in a.policies.split(",") if x.strip()]
        bad = [x for x in pols if x not in choices]
        if bad:
            raise ConfigError(f"--policies {','.join(bad)}: not a comparison policy; valid: all, {', '.join(choices)}")
        if a.steps < 1 or a.workers < 1:
            raise ConfigError(f"--steps {a.steps}, --workers {a.workers}: must be >= 1")
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .policies.learned import checkpoint_dir

    jobs = [(pol, t) for pol in pols for t in tasks if a.force or not (checkpoint_dir(pol) / f"{t}.pt").exists()]
    jobs.sort(key=lambda j: -_COST.get(j[0], 50))
    print(f"{len(jobs)} checkpoints to train ({a.steps} steps each), {a.workers} workers", file=sys.stderr)
    failed = 0
    with cf.ProcessPoolExecutor(a.workers, mp_context=mp.get_context("spawn")) as pool:
        futs = {pool.submit(_run, job_argv(pol, t, a.steps, a.minutes)): (pol, t) for pol, t in jobs}
        for f in cf.as_completed(futs):
            pol, t = futs[f]
            _, rc, wall = f.result()
            failed += rc != 0
            print(f"{pol} {t}: rc {rc}, {wall / 60:.1f} min", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
