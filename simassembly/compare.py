"""Every policy through the robot trials and the pose benchmark: the paper's two comparison tables.

    python -m simassembly.compare --task cup,flower,bread,plug --trials 10
        [--policies all|SPEC,LABEL=SPEC,...] [--policy-opt LABEL:KEY=VALUE ...] [--sensor realistic]
        [--sensor-noise-scale K] [--outline-refinement on|off] [--seed 0] [--shapes 20] [--out results/compare]
        [--workers 2] [--backend ray [--address HOST:PORT]] [--fresh [robot,pose|all]] [--report DIR]

Writes into ``--out``:

* ``robot.md`` / ``robot.csv``: successes per task per policy and overall %, with failure reasons
  (the paper's robot table; its real-robot figures are shown for reference);
* ``pose.md`` / ``pose.csv``: RMSE(T), RMSE(R), Chamfer per task per policy on the held-out test shapes
  (camera clouds, the robot's input, and full surface clouds), mean of A and B as in the paper;
* ``success.png``: a bar chart of success per task and policy;
* ``results.md``: both tables with the command, the commit, the sensor and the training budgets of the checkpoints.

Every output names the depth cameras' model (``--sensor``, the shared default ``realistic``), which the robot
trials and the pose benchmark's camera clouds both scan with. ``--report DIR`` also writes an HTML page
``DIR/index.html`` of the robot trials, one section per (task, policy) with every trial (``eval/report.py``).

"Every available policy": the oracle (upper reference) and each learned policy whose checkpoints exist
for all the tasks (``python -m simassembly.train_baselines`` trains the comparison set). Any policy spec
``run --policy`` takes may be listed instead (a plugin, ``package.module:Factory``, ``remote://HOST:PORT``),
as ``LABEL=SPEC`` to name its row (a spec holding ``:`` needs a label); ``--policy-opt LABEL:KEY=VALUE``
gives a policy its options. Results are cached per (row, task) under ``--out/cache/`` (``eval/compare.py``),
keyed by the run's identity (``eval/spec.py``: the spec, its options, the sensor, the model's fingerprint, the
task file's digest, the pipeline's versions) and reused unless ``--fresh`` names them; a cache of another identity,
or of the layout before this one, is recomputed. A policy with no fingerprint is never cached, nor is a trial the
policy failed (``policy_error``), which also stops the run. Robot trials are cached after every trial, so an
interrupted run keeps what finished and the next run only does the missing seeds.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .cli import add_old_spelling, add_out_argument, add_task_argument, tasks_of
from .errors import ConfigError, InfrastructureError, PolicyError, SimAssemblyError
from .eval import compare as lib
from .eval.backends import add_backend_arguments, check_backend
from .eval.compare_tables import Comparison, write_outputs
from .eval.report import check_report_dir, write_report
from .eval.results import summarize
from .eval.spec import RunSpec, add_spec_arguments, spec_from_args
from .outputs import check_output_dir
from .provenance import git_commit
from .sim.renderer import check_gl_env, check_renderer
from .tasks import get_task

DEFAULT_OUT = Path("results/compare")
DEFAULT_TASKS = ("cup", "flower", "bread", "plug")


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m simassembly.compare", description=__doc__.split("\n")[0])
    add_task_argument(p, "the tasks", default=DEFAULT_TASKS)
    add_spec_arguments(p, skip=("policy", "policy_options", "split"))
    p.add_argument("--policies", default="all", help="all (every available policy) or a comma-separated list of SPEC "
                   "or LABEL=SPEC")
    p.add_argument("--policy-opt", action="append", default=[], metavar="LABEL:KEY=VALUE", help="a policy's option (repeatable)")
    p.add_argument("--shapes", type=int, default=20, help="test shapes in the pose benchmark [20]")
    p.add_argument("--data", type=Path, default=Path("data"), help="the pose benchmark's test data, built when missing [data]")
    add_out_argument(p, f"the output folder; its cache/ is what a rerun reuses [{DEFAULT_OUT}]", type=Path, default=DEFAULT_OUT)
    add_backend_arguments(p, default_workers=2)
    p.add_argument("--fresh", nargs="?", const="all", default="", metavar="robot,pose|all",
                   help=f"recompute instead of reusing the cache; comma-separated: {', '.join(lib.FRESH_CHOICES)} [all]")
    add_old_spelling(p, "--recompute", "--fresh", "fresh")
    p.add_argument("--no-pose", action="store_true", help="robot table only")
    p.add_argument("--report", type=Path, default=None, metavar="DIR", help="also write an HTML report DIR/index.html")
    return p.parse_args(argv)


def _checked(a: argparse.Namespace) -> tuple[list[str], list[lib.Entry], RunSpec, set[str], Path | None]:
    """The tasks, rows, spec, what to recompute and the report folder; ConfigError names any bad value."""
    tasks = [get_task(t).name for t in tasks_of(a)]
    spec = spec_from_args(a)
    if a.shapes < 1:
        raise ConfigError(f"--shapes {a.shapes}: must be >= 1")
    check_backend(a.backend, a.workers, a.address)
    fresh = {x.strip() for x in a.fresh.split(",") if x.strip()}
    bad = fresh - set(lib.FRESH_CHOICES)
    if bad:
        raise ConfigError(f"--fresh {','.join(sorted(bad))}: valid: {', '.join(lib.FRESH_CHOICES)}")
    entries = lib.choose_policies(a.policies, tasks, a.policy_opt)
    check_output_dir(a.out, "--out", force=True)  # rewritten in place: its cache is what a rerun reuses
    report_dir = check_report_dir(a.report) if a.report is not None else None
    check_gl_env(rendering=False)
    if any(e.spec not in lib.NO_POSE_ROW for e in entries):  # the oracles are handed the poses: they never scan
        check_renderer()
    return tasks, entries, spec, fresh, report_dir


def _measure(a: argparse.Namespace) -> Comparison | int:
    """Both runs, or the exit code when one stopped (finished trials are cached either way)."""
    try:
        tasks, entries, spec, fresh, a.report = _checked(a)
        robot, robot_ran = lib.run_robot(entries, tasks, spec, a.out / "cache" / "robot", bool(fresh & {"robot", "all"}),
                                         backend=a.backend, workers=a.workers, address=a.address)
        pose, pose_ran = ({}, 0) if a.no_pose else lib.run_pose(entries, tasks, spec, a.shapes, a.data, a.out / "cache" / "pose",
                                                                bool(fresh & {"pose", "all"}))
    except InfrastructureError as exc:
        print(f"error: the machine failed, not a policy ({exc}); finished trials are cached", file=sys.stderr)
        return 1
    except PolicyError as exc:
        print(f"error: a policy failed, so no table was written ({exc}); the finished trials are cached, "
              "rerun the same command to go on", file=sys.stderr)
        return 1
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted: finished trials are cached; rerun the same command to go on", file=sys.stderr)
        return 130
    return Comparison(entries, tasks, spec, a.shapes, robot, pose, robot_ran, pose_ran)


def main(argv: list[str] | None = None) -> int:
    a = parse(argv)
    cmd = "python -m simassembly.compare " + " ".join(sys.argv[1:] if argv is None else argv)
    t0 = time.perf_counter()
    c = _measure(a)
    if isinstance(c, int):
        return c
    commit = git_commit(a.out)
    robot_md, pose_md = write_outputs(c, a.out, cmd, commit)
    if a.report is not None:  # one results dict per (task, row), as run writes them
        runs = [{**summarize(e.run_spec(c.spec, get_task(t)), c.robot[e.label, t], get_task(t).sha256, lib.fingerprint(e, t)),
                 "label": e.label} for t in c.tasks for e in c.entries]
        print(f"report: {write_report(runs, a.report, commit=commit, command=cmd)}", file=sys.stderr)
    print(robot_md)
    print()
    print(pose_md)
    print(f"\nwrote {a.out}/results.md, robot.md/csv, pose.md/csv, success.png in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
