"""Every policy through the robot trials and the pose benchmark: the paper's two comparison tables.

    python -m simassembly.compare --tasks cup,flower,bread,plug --trials 10
        [--policies all|SPEC,LABEL=SPEC,...] [--policy-opt LABEL:KEY=VALUE ...]
        [--seed 0] [--shapes 20] [--out results/compare] [--workers 2] [--recompute robot,pose] [--report DIR]

Writes into ``--out``:

* ``robot.md`` / ``robot.csv``: successes per task per policy and overall %, with failure reasons
  (the paper's robot table; its real-robot figures are shown for reference);
* ``pose.md`` / ``pose.csv``: RMSE(T), RMSE(R), Chamfer per task per policy on the held-out test shapes
  (camera clouds, the robot's input, and full surface clouds), mean of A and B as in the paper;
* ``success.png``: a bar chart of success per task and policy;
* ``results.md``: both tables with the command, the commit and the training budgets of the checkpoints.

``--report DIR`` also writes an HTML page ``DIR/index.html`` of the robot trials, one section per (task,
policy) with every trial (``eval/report.py``). The robot trials scan with the exact render (the ``ideal``
sensor), the pose benchmark's camera clouds too: the comparison ranks the networks, not the camera.

"Every available policy": the oracle (upper reference) and each learned policy whose checkpoints exist
for all the tasks (``python -m simassembly.train_baselines`` trains the comparison set). Any policy spec
``run --policy`` takes may be listed instead (a plugin, ``package.module:Factory``, ``remote://HOST:PORT``),
as ``LABEL=SPEC`` to name its row (a spec holding ``:`` needs a label); ``--policy-opt LABEL:KEY=VALUE``
gives a policy its options. Results are cached per (policy, task) under ``--out/cache/`` keyed by the
spec, its options, the model's fingerprint (a checkpoint's SHA-256, a server's report) and the task
file's digest, and reused unless ``--recompute`` names them (code changes outside those keys need
``--recompute``); a policy with no fingerprint is never cached, nor is a trial the policy failed
(``policy_error``), which also stops the run. Robot results are written after every trial, so an
interrupted run keeps what finished and the next run only does the missing seeds.
"""

from __future__ import annotations

import argparse
import csv
import functools
import hashlib
import json
import re
import sys
import time
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

from .errors import ConfigError, InfrastructureError, PolicyError, SimAssemblyError
from .eval.backends import add_backend_arguments, check_backend, open_pool
from .eval.report import check_report_dir, write_report
from .eval.results import INFRASTRUCTURE_FAILURES, success_lower_bound, summarize, task_file_digest, write_json_atomic
from .eval.runner import RunConfig, TrialJob, execute_jobs
from .eval.stages import STAGES, stage_counts
from .eval.trial import TrialResult
from .outputs import check_output_dir
from .policies import PolicyOptions, check_policy_spec, make_policy, parse_policy_options
from .provenance import git_commit
from .sim.renderer import check_gl_env, check_renderer
from .sim.sensor import IDEAL
from .tasks import get_task
from .tasks.outline import outline_store_key

DEFAULT_OUT = Path("results/compare")
REFERENCE_POLICIES = ("oracle",)
#: The 2BY2 paper's real-robot table (successes of 10), for reference only: other robot, other objects.
PAPER_ROBOT = {"twobytwo": {"cup": 8, "flower": 10, "bread": 6, "plug": 7},
               "se3assembly": {"cup": 2, "flower": 4, "bread": 1, "plug": 2}}
RECOMPUTE_CHOICES = ("robot", "pose", "all")


# ------------------------------------------------------------------------------------------- policies
def learned_names() -> tuple[str, ...]:
    from .policies import LEARNED_NAMES

    return LEARNED_NAMES


@dataclass(frozen=True)
class Entry:
    """One row of the comparison: its label, its policy spec and options."""

    label: str
    spec: str
    options: PolicyOptions = ()


def checkpoint_file(entry: Entry, task: str) -> Path | None:
    """The checkpoint a built-in learned policy uses for ``task`` (None for any other policy)."""
    if entry.spec not in learned_names():
        return None
    given = dict(entry.options).get("checkpoint")
    if given:
        return Path(given)
    from .policies.learned import checkpoint_dir

    return checkpoint_dir(entry.spec) / f"{task}.pt"


def available_policies(tasks: list[str]) -> list[Entry]:
    """The oracle and every learned policy with a checkpoint for each task, in the registry's order."""
    out = [Entry(n, n) for n in REFERENCE_POLICIES]
    for name in learned_names():
        if all(checkpoint_file(Entry(name, name), t).exists() for t in tasks):
            out.append(Entry(name, name))
    return out


_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")  # a row name that is also a safe cache file name


def choose_policies(text: str, tasks: list[str], option_args: list[str] | None = None) -> list[Entry]:
    """``--policies`` (``all`` or ``SPEC``/``LABEL=SPEC`` items) and ``--policy-opt LABEL:KEY=VALUE`` -> entries."""
    if text == "all":
        entries = available_policies(tasks)
    else:
        entries = []
        for item in (x.strip() for x in text.split(",") if x.strip()):
            label, sep, spec = item.partition("=")
            label, spec = (label, spec) if sep else (item, item)
            if not _LABEL.match(label):
                raise ConfigError(f"--policies {item!r}: label {label!r} must be letters, digits, '_.+-' "
                                  "(give LABEL=SPEC for a spec with ':' or '/')")
            try:
                check_policy_spec(spec, where="--policies")
            except ConfigError as exc:
                raise ConfigError(f"--policies: {exc}") from None
            entries.append(Entry(label, spec))
    labels = [e.label for e in entries]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"--policies: a label appears twice in {', '.join(labels)}")
    per: dict[str, list[str]] = {}
    for text_opt in option_args or []:
        label, sep, kv = text_opt.partition(":")
        if not sep or label not in labels:
            raise ConfigError(f"--policy-opt {text_opt!r}: expected LABEL:KEY=VALUE with LABEL one of: {', '.join(labels)}")
        per.setdefault(label, []).append(kv)
    entries = [Entry(e.label, e.spec, parse_policy_options(per.get(e.label, []))) for e in entries]
    for e in entries:
        missing = [str(checkpoint_file(e, t)) for t in tasks if checkpoint_file(e, t) is not None and not checkpoint_file(e, t).exists()]
        if missing:
            raise ConfigError(f"--policies {e.label}: no checkpoint {', '.join(missing)}; "
                              f"train it with: python -m simassembly.train_baselines --policies {e.spec}")
    return entries


def fingerprint(entry: Entry, task: str) -> str | None:
    """What identifies the model behind ``entry`` on ``task``: a built-in checkpoint's SHA-256 (read once), else
    what the policy reports (it is built once here, which also checks spec and options before any trial)."""
    ckpt = checkpoint_file(entry, task)
    if ckpt is not None:
        return _sha256(ckpt)
    if entry.spec in REFERENCE_POLICIES:
        return "builtin:" + entry.spec
    policy = make_policy(entry.spec, task=task, options=entry.options)
    try:
        return policy.fingerprint
    finally:
        policy.close()


def _sha256(path: Path | None) -> str | None:
    if path is None:
        return None
    st = path.stat()
    return _file_sha256(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=256)
def _file_sha256(path: str, mtime_ns: int, size: int) -> str:
    """A checkpoint's hash, read once per run (robot key, pose key) unless the file changes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def training_budget(entry: Entry, task: str) -> str:
    """'<steps> steps, <min> min' from a learned checkpoint's info ('' for any other policy)."""
    p = checkpoint_file(entry, task)
    if p is None:
        return ""
    import torch

    info = torch.load(p, map_location="cpu", weights_only=True).get("info", {})
    steps, minutes = info.get("steps", 0), info.get("train_minutes", float("nan"))
    if info.get("init"):  # fine-tuned: count the training it started from too
        return (f"{steps + info.get('prior_steps', 0)} steps, {minutes + info.get('prior_minutes', 0.0):.1f} min "
                f"(fine-tuned {steps} steps on a {info.get('prior_steps', 0)}-step start)")
    return f"{steps} steps, {minutes:.1f} min"


# ------------------------------------------------------------------------------------------- cache
class Cache:
    """One JSON file per (kind, policy, task) under ``root``; an entry is valid only for its key."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def path(self, kind: str, policy: str, task: str) -> Path:
        return self.root / kind / f"{policy}__{task}.json"

    def load(self, kind: str, policy: str, task: str, key: dict) -> dict | None:
        p = self.path(kind, policy, task)
        try:
            entry = json.loads(p.read_text())
        except (OSError, ValueError):
            return None  # missing or unreadable: recompute
        return entry if isinstance(entry, dict) and entry.get("key") == key else None

    def store(self, kind: str, policy: str, task: str, key: dict, **data) -> None:
        p = self.path(kind, policy, task)
        p.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(p, {"key": key, **data})


def robot_key(entry: Entry, task: str, model: str | None) -> dict:
    # the seeds are not in the key: an entry holds whichever seeds finished, the run adds the missing ones
    spec = get_task(task)
    return {"policy": entry.spec, "options": [list(kv) for kv in entry.options], "task": task, "split": "test",
            "model_fingerprint": model, "task_sha256": task_file_digest(spec), **outline_store_key(spec)}


def pose_key(entry: Entry, task: str, shapes: int, model: str | None) -> dict:
    return {"policy": entry.spec, "options": [list(kv) for kv in entry.options], "task": task, "shapes": shapes,
            "model_fingerprint": model}


# ------------------------------------------------------------------------------------------- running
def run_robot(policies: list[Entry], tasks: list[str], seed: int, trials: int, workers: int, cache: Cache,
              recompute: bool, progress: bool = True, backend: str = "local",
              address: str | None = None) -> tuple[dict[tuple[str, str], list[TrialResult]], int]:
    """Trials at seeds ``seed..seed+trials-1`` for every (policy, task), reusing cached trials, all on one
    pool of ``backend`` (started only when a trial is missing); also returns how many trials this call ran.
    Raises :class:`PolicyError` when a policy fails a trial (nothing of it is cached; the trials that finished are)."""
    seeds = range(seed, seed + trials)
    done: dict[tuple[str, str], dict[int, TrialResult]] = {}
    keys: dict[tuple[str, str], dict | None] = {}
    jobs, owner = [], {}
    for e in policies:
        for t in tasks:
            model = fingerprint(e, t)
            keys[e.label, t] = robot_key(e, t, model) if model else None  # no identity, no cache
            entry = None if recompute or keys[e.label, t] is None else cache.load("robot", e.label, t, keys[e.label, t])
            have = {r["seed"]: TrialResult(**r) for r in (entry or {}).get("trials", [])}
            done[e.label, t] = have
            for s in seeds:
                if s not in have:
                    job = TrialJob(get_task(t), e.spec, s, "test", e.options, sensor=IDEAL)
                    jobs.append(job)
                    owner[job] = e.label
    bar = None
    if progress and jobs:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="robot trials", unit="trial", file=sys.stderr)

    def record(job: TrialJob, r: TrialResult) -> None:
        label, task = owner[job], job.task.name
        if r.failure in INFRASTRUCTURE_FAILURES:  # not a result: never cached, and the comparison would be wrong
            raise PolicyError(f"{label} on {task}, seed {r.seed}: {r.failure}: {r.detail}")
        have = done[label, task]
        have[r.seed] = r
        if keys[label, task] is not None:
            cache.store("robot", label, task, keys[label, task], trials=[x.to_json() for _, x in sorted(have.items())])
        if bar is not None:
            bar.update(1)

    try:
        if jobs:
            with closing(open_pool(backend, workers, address)) as pool:
                execute_jobs(jobs, workers, record, pool=pool)
    finally:
        if bar is not None:
            bar.close()
    return {k: [v[s] for s in seeds] for k, v in done.items()}, len(jobs)


def run_pose(policies: list[Entry], tasks: list[str], shapes: int, data_dir: Path, cache: Cache,
             recompute: bool) -> tuple[dict[tuple[str, str], dict], int]:
    """The pose benchmark of every policy that predicts from clouds on every task (the oracles have no
    pose row); also returns how many benchmarks this call ran."""
    from .eval.pose_benchmark import measure

    out, ran = {}, 0
    for e in policies:
        if e.spec in REFERENCE_POLICIES or e.spec == "noisy-oracle":
            continue
        for t in tasks:
            model = fingerprint(e, t)
            key = pose_key(e, t, shapes, model) if model else None
            entry = None if recompute or key is None else cache.load("pose", e.label, t, key)
            if entry is None:
                print(f"pose benchmark: {e.label} on {t}", file=sys.stderr)
                entry = {"result": measure(t, e.spec, shapes, data_dir, options=e.options)}
                if key is not None:
                    cache.store("pose", e.label, t, key, **entry)
                ran += 1
            out[e.label, t] = entry["result"]
    return out, ran


# ------------------------------------------------------------------------------------------- tables
def _reasons(results: list[TrialResult]) -> str:
    counts: dict[str, int] = {}
    for r in results:
        if not r.success:
            counts[r.failure or "?"] = counts.get(r.failure or "?", 0) + 1
    return ", ".join(f"{k} x{v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))


def robot_rows(robot: dict, policies: list[str], tasks: list[str]) -> list[dict]:
    rows = []
    for pol in policies:
        per = {t: robot[pol, t] for t in tasks}
        k = sum(sum(r.success for r in v) for v in per.values())
        n = sum(len(v) for v in per.values())
        rows.append({"policy": pol, **{t: sum(r.success for r in per[t]) for t in tasks}, "successes": k, "trials": n,
                     "overall_pct": 100.0 * k / n, "lower95_pct": 100.0 * success_lower_bound(k, n),
                     "failures": "; ".join(f"{t}: {_reasons(per[t])}" for t in tasks if _reasons(per[t])),
                     **{f"stage_{s}": c for s, c in stage_counts(r.stage for v in per.values() for r in v).items()}})
    return rows


def _stage_breakdown(row: dict) -> str:
    """The nonzero furthest-stage counts of a robot row, in stage order: "assembled x7, released x2, ..."."""
    counts = [(s, row.get(f"stage_{s}", 0)) for s in reversed(STAGES)]
    return ", ".join(f"{s} x{c}" for s, c in counts if c) or "none"


def robot_markdown(rows: list[dict], tasks: list[str], trials: int, descriptions: dict[str, str]) -> str:
    head = "| policy | " + " | ".join(tasks) + " | overall | 95% lower bound |"
    lines = [head, "|" + "---|" * (len(tasks) + 3)]
    for r in rows:
        lines.append(f"| {r['policy']} | " + " | ".join(f"{r[t]}/{trials}" for t in tasks)
                     + f" | {r['overall_pct']:.1f}% | {r['lower95_pct']:.1f}% |")
    if set(tasks) <= set(PAPER_ROBOT["twobytwo"]):
        for pol, vals in PAPER_ROBOT.items():
            k = sum(vals[t] for t in tasks)
            lines.append(f"| *paper, real robot: {pol}* | " + " | ".join(f"*{vals[t]}/10*" for t in tasks)
                         + f" | *{100 * k / (10 * len(tasks)):.1f}%* | |")
    lines += ["", "Policies: " + "; ".join(f"`{p}` {descriptions.get(p, '')}".rstrip() for p in [r["policy"] for r in rows]) + ".",
              "", "Failure reasons:", ""]
    lines += [f"- `{r['policy']}`: {r['failures'] or 'none'}" for r in rows]
    lines += ["", "Furthest stage reached (trials per stage, all tasks; " + " < ".join(STAGES) + "):", ""]
    lines += [f"- `{r['policy']}`: {_stage_breakdown(r)}" for r in rows]
    return "\n".join(lines)


def pose_rows(pose: dict, policies: list[str], tasks: list[str]) -> list[dict]:
    rows = []
    for pol in policies:
        for t in tasks:
            if (pol, t) not in pose:
                continue
            res = pose[pol, t]
            for kind in ("cam", "full"):
                for obj in ("a", "b", "mean"):
                    m = res[kind][obj]
                    rows.append({"policy": pol, "task": t, "clouds": kind, "object": obj, **m,
                                 "latency_ms_median": res["latency_ms"]["median"], "shapes": res["shapes"]})
    return rows


def pose_markdown(rows: list[dict], policies: list[str], tasks: list[str]) -> str:
    parts = []
    for kind, title in (("cam", "camera clouds (the robot's input)"), ("full", "full surface clouds")):
        lines = [f"### {title}: mean of A and B", "",
                 "| policy | " + " | ".join(f"{t} RMSE(T) [mm] | {t} RMSE(R) [deg] | {t} CD [mm^2]" for t in tasks) + " |",
                 "|---|" + "---|---|---|" * len(tasks)]
        by = {(r["policy"], r["task"]): r for r in rows if r["clouds"] == kind and r["object"] == "mean"}
        for pol in policies:
            if not any((pol, t) in by for t in tasks):
                continue
            cells = []
            for t in tasks:
                r = by.get((pol, t))
                cells += ["-"] * 3 if r is None else [f"{1000 * r['rmse_t']:.1f}", f"{r['rmse_r_deg']:.1f}",
                                                      f"{1e6 * r['chamfer']:.2f}"]
            lines.append(f"| {pol} | " + " | ".join(cells) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def observations(rrows: list[dict], prows: list[dict], tasks: list[str], reference: str = "twobytwo-matched") -> list[str]:
    """Plain statements read off the tables: the best learned policy per task, and every task where a
    comparison policy beats the matched-budget 2BY2 network (so a table that favours another design says so)."""
    learned = [r for r in rrows if r["policy"] in learned_names()]
    out = []
    if not learned:
        return out
    cam = {(r["policy"], r["task"]): r for r in prows if r["clouds"] == "cam" and r["object"] == "mean"}
    for t in tasks:
        best = max(r[t] for r in learned)
        names = [r["policy"] for r in learned if r[t] == best]
        out.append(f"{t}: most robot successes {best} by {', '.join(names)}.")
    ref = next((r for r in learned if r["policy"] == reference), None)
    if ref is None:
        return out
    for r in learned:
        if r["policy"] in (reference, "twobytwo"):
            continue
        wins = [t for t in tasks if r[t] > ref[t]]
        if wins:
            out.append(f"`{r['policy']}` beats `{reference}` in robot successes on {', '.join(wins)} "
                       f"({', '.join(f'{r[t]} vs {ref[t]}' for t in wins)}).")
        pose_wins = [t for t in tasks if (r["policy"], t) in cam and (reference, t) in cam
                     and cam[r["policy"], t]["rmse_r_deg"] < cam[reference, t]["rmse_r_deg"]
                     and cam[r["policy"], t]["rmse_t"] < cam[reference, t]["rmse_t"]]
        if pose_wins:
            out.append(f"`{r['policy']}` has lower camera-cloud RMSE(T) and RMSE(R) than `{reference}` on {', '.join(pose_wins)}.")
    return out


def write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        path.write_text("")
        return
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def bar_chart(path: Path, rows: list[dict], tasks: list[str], trials: int) -> None:
    """Grouped bars: one group per task (and overall), one bar per policy, success rate in %."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups = [*tasks, "overall"]
    x = np.arange(len(groups))
    width = 0.8 / max(len(rows), 1)
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(groups) + 0.15 * len(rows) * len(groups), 4.2), dpi=110)
    for i, r in enumerate(rows):
        vals = [100.0 * r[t] / trials for t in tasks] + [r["overall_pct"]]
        ax.bar(x - 0.4 + width * (i + 0.5), vals, width, label=r["policy"])
    ax.set_xticks(x, groups)
    ax.set_ylabel(f"success [%] ({trials} trials per task)")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.1), frameon=False)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)


def provenance(robot_ran: int, robot_total: int, pose_ran: int, pose_total: int, out: Path) -> str:
    """What this invocation computed, and where the rest came from."""
    text = f"This invocation ran {robot_ran} of the {robot_total} trials and {pose_ran} of the {pose_total} benchmarks"
    if robot_ran < robot_total or pose_ran < pose_total:
        text += f"; the rest came from `{out}/cache/` (same checkpoints and task files, earlier runs of this command)"
    return text + "."


# ------------------------------------------------------------------------------------------- main
def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m simassembly.compare", description=__doc__.split("\n")[0])
    p.add_argument("--tasks", default="cup,flower,bread,plug")
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policies", default="all", help="all (every available policy) or a comma-separated list of SPEC "
                   "or LABEL=SPEC")
    p.add_argument("--policy-opt", action="append", default=[], metavar="LABEL:KEY=VALUE", help="a policy's option (repeatable)")
    p.add_argument("--shapes", type=int, default=20, help="test shapes in the pose benchmark [20]")
    p.add_argument("--data", type=Path, default=Path("data"))
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    add_backend_arguments(p, default_workers=2)
    p.add_argument("--recompute", default="", help=f"comma-separated: {', '.join(RECOMPUTE_CHOICES)}")
    p.add_argument("--no-pose", action="store_true", help="robot table only")
    p.add_argument("--report", type=Path, default=None, metavar="DIR", help="also write an HTML report DIR/index.html")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse(argv)
    cmd = "python -m simassembly.compare " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        tasks = [get_task(t.strip()).name for t in a.tasks.split(",") if t.strip()]
        if not tasks:
            raise ConfigError("--tasks: give at least one task")
        if a.trials < 1 or a.shapes < 1 or a.seed < 0:
            raise ConfigError(f"--trials {a.trials}, --shapes {a.shapes}, --seed {a.seed}: trials and shapes >= 1, seed >= 0")
        check_backend(a.backend, a.workers, a.address)
        recompute = {x.strip() for x in a.recompute.split(",") if x.strip()}
        bad = recompute - set(RECOMPUTE_CHOICES)
        if bad:
            raise ConfigError(f"--recompute {','.join(sorted(bad))}: valid: {', '.join(RECOMPUTE_CHOICES)}")
        entries = choose_policies(a.policies, tasks, a.policy_opt)
        check_output_dir(a.out, "--out", force=True)  # rewritten in place: its cache is what a rerun reuses
        report_dir = check_report_dir(a.report) if a.report is not None else None
        check_gl_env(rendering=False)
        if any(e.spec not in ("oracle", "noisy-oracle") for e in entries):
            check_renderer()
        cache = Cache(a.out / "cache")
        t0 = time.perf_counter()
        robot, robot_ran = run_robot(entries, tasks, a.seed, a.trials, a.workers, cache, recompute & {"robot", "all"} != set(),
                                     backend=a.backend, address=a.address)
        pose, pose_ran = ({}, 0) if a.no_pose else run_pose(entries, tasks, a.shapes, a.data, cache,
                                                           recompute & {"pose", "all"} != set())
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
    from .policies.learned import LEARNED

    policies = [e.label for e in entries]
    desc = {"oracle": "(true poses: the pipeline's ceiling)", **{k: f"({v.description})" for k, v in LEARNED.items()},
            **{e.label: f"(`{e.spec}`{', ' + ', '.join(f'{k}={v}' for k, v in e.options) if e.options else ''})"
               for e in entries if e.label != e.spec or e.options}}
    a.out.mkdir(parents=True, exist_ok=True)
    rrows = robot_rows(robot, policies, tasks)
    prow = pose_rows(pose, policies, tasks)
    robot_md = robot_markdown(rrows, tasks, a.trials, desc)
    pose_md = pose_markdown(prow, policies, tasks) if prow else "(no learned policy, or --no-pose)"
    (a.out / "robot.md").write_text(robot_md + "\n")
    (a.out / "pose.md").write_text(pose_md + "\n")
    write_csv(a.out / "robot.csv", rrows)
    write_csv(a.out / "pose.csv", prow)
    bar_chart(a.out / "success.png", rrows, tasks, a.trials)
    budgets = [f"| {e.label} | " + " | ".join(training_budget(e, t) for t in tasks) + " |"
               for e in entries if e.spec in learned_names()]
    commit = git_commit(a.out)
    text = f"""# Policy comparison: robot trials and pose benchmark

Command: `{cmd}`
Commit: `{commit}`
Date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; robot trials at seeds {a.seed}..{a.seed + a.trials - 1} on
the test shapes; pose benchmark on {a.shapes} test shapes per task.
{provenance(robot_ran, len(robot) * a.trials, pose_ran, len(pose), a.out)}

## Robot trials (successes of {a.trials})

{robot_md}

![success per task and policy](success.png)

## Pose benchmark (test shapes)

RMSE(T) of the object's centre, RMSE(R) over symmetry-aligned Euler angles (docs/guides/training.md, "The network"), Chamfer
distance (CD, mean squared nearest distance both ways) between the cloud moved by the predicted and the
true pose. Per-object (A, B) figures and latency are in `pose.csv`.

{pose_md}

## Read off the tables

{chr(10).join('- ' + x for x in observations(rrows, prow, tasks)) or '- (no learned policy)'}

## Training budgets (steps, wall minutes on this machine's CPU)

| policy | {' | '.join(tasks)} |
|---|{'---|' * len(tasks)}
{chr(10).join(budgets)}
"""
    (a.out / "results.md").write_text(text)
    if report_dir is not None:  # one results dict per (task, policy), as run writes them
        runs = [{**summarize(RunConfig(task=t, policy=e.spec, policy_options=e.options, trials=a.trials, seed=a.seed,
                                       workers=a.workers, backend=a.backend, address=a.address, sensor="ideal"),
                           robot[e.label, t], task_file_digest(get_task(t)), fingerprint(e, t)),
                 "label": e.label} for t in tasks for e in entries]
        print(f"report: {write_report(runs, report_dir, commit=commit, command=cmd)}", file=sys.stderr)
    print(robot_md)
    print()
    print(pose_md)
    print(f"\nwrote {a.out}/results.md, robot.md/csv, pose.md/csv, success.png in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
