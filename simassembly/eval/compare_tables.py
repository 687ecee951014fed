"""The policy comparison's outputs (``eval/compare.py`` runs it): the robot and pose tables, the bar chart,
``results.md`` and the CSV files. Every one names the sensor the trials and the pose benchmark scanned with."""

from __future__ import annotations

import csv
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..outputs import replace_atomically, write_text_atomic
from .compare import Entry, learned_names, training_budget
from .results import success_lower_bound
from .spec import RunSpec
from .stages import STAGES, stage_counts
from .trial import TrialResult

#: The 2BY2 paper's real-robot table (successes of 10), for reference only: other robot, other objects.
PAPER_ROBOT = {"twobytwo": {"cup": 8, "flower": 10, "bread": 6, "plug": 7},
               "se3assembly": {"cup": 2, "flower": 4, "bread": 1, "plug": 2}}


def sensor_text(spec: RunSpec) -> str:
    """``realistic`` or ``realistic x 0.5``: the depth cameras' model as the tables name it."""
    return spec.sensor + ("" if spec.sensor_noise_scale == 1.0 else f" x {spec.sensor_noise_scale:g}")


# ------------------------------------------------------------------------------------------- robot table
def _reasons(results: list[TrialResult]) -> str:
    counts: dict[str, int] = {}
    for r in results:
        if not r.success:
            counts[r.failure or "?"] = counts.get(r.failure or "?", 0) + 1
    return ", ".join(f"{k} x{v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))


def robot_rows(robot: dict, policies: list[str], tasks: list[str], sensor: str = "") -> list[dict]:
    """One row per policy: successes per task, overall % and its 95% lower bound, failures, furthest stages."""
    rows = []
    for pol in policies:
        per = {t: robot[pol, t] for t in tasks}
        k = sum(sum(r.success for r in v) for v in per.values())
        n = sum(len(v) for v in per.values())
        rows.append({"policy": pol, **{t: sum(r.success for r in per[t]) for t in tasks}, "successes": k, "trials": n,
                     "overall_pct": 100.0 * k / n, "lower95_pct": 100.0 * success_lower_bound(k, n),
                     "failures": "; ".join(f"{t}: {_reasons(per[t])}" for t in tasks if _reasons(per[t])),
                     **{f"stage_{s}": c for s, c in stage_counts(r.stage for v in per.values() for r in v).items()},
                     "sensor": sensor})
    return rows


def _stage_breakdown(row: dict) -> str:
    """The nonzero furthest-stage counts of a robot row, in stage order: "assembled x7, released x2, ..."."""
    counts = [(s, row.get(f"stage_{s}", 0)) for s in reversed(STAGES)]
    return ", ".join(f"{s} x{c}" for s, c in counts if c) or "none"


def robot_markdown(rows: list[dict], tasks: list[str], trials: int, descriptions: dict[str, str], sensor: str = "") -> str:
    lines = [f"Depth cameras: `{sensor}` (`sim/sensor.py`).", ""] if sensor else []
    lines += ["| policy | " + " | ".join(tasks) + " | overall | 95% lower bound |", "|" + "---|" * (len(tasks) + 3)]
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


# ------------------------------------------------------------------------------------------- pose table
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
                                 "latency_ms_median": res["latency_ms"]["median"], "shapes": res["shapes"],
                                 "sensor": res.get("sensor", "ideal")})
    return rows


def pose_markdown(rows: list[dict], policies: list[str], tasks: list[str]) -> str:
    parts = []
    sensors = sorted({str(r.get("sensor", "ideal")) for r in rows})
    for kind, title in (("cam", f"camera clouds (the robot's input, sensor `{', '.join(sensors)}`)"), ("full", "full surface clouds")):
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
    out: list[str] = []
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


# ------------------------------------------------------------------------------------------- files
def write_csv(path: Path, rows: list[dict]) -> None:
    def write(f) -> None:
        if rows:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)

    replace_atomically(path, write)


def bar_chart(path: Path, rows: list[dict], tasks: list[str], trials: int, sensor: str = "") -> None:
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
    if sensor:
        ax.set_title(f"sensor: {sensor}", fontsize=9)
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.1), frameon=False)
    fig.tight_layout()
    try:
        replace_atomically(path, lambda f: fig.savefig(f, format="png"), binary=True)
    finally:
        plt.close(fig)


def provenance(robot_ran: int, robot_total: int, pose_ran: int, pose_total: int, out: Path) -> str:
    """What this invocation computed, and where the rest came from."""
    text = f"This invocation ran {robot_ran} of the {robot_total} trials and {pose_ran} of the {pose_total} benchmarks"
    if robot_ran < robot_total or pose_ran < pose_total:
        text += f"; the rest came from `{out}/cache/` (same checkpoints, task files and sensor, earlier runs of this command)"
    return text + "."


def descriptions(entries: Sequence[Entry]) -> dict[str, str]:
    """What each row is, for the table's "Policies:" line."""
    from ..policies.learned import LEARNED

    return {"oracle": "(true poses: the pipeline's ceiling)", **{k: f"({v.description})" for k, v in LEARNED.items()},
            **{e.label: f"(`{e.spec}`{', ' + ', '.join(f'{k}={v}' for k, v in e.options) if e.options else ''})"
               for e in entries if e.label != e.spec or e.options}}


@dataclass(frozen=True)
class Comparison:
    """What one compare invocation measured and asked for (``robot``/``pose``: (label, task) -> trials / figures)."""

    entries: Sequence[Entry]
    tasks: list[str]
    spec: RunSpec
    shapes: int
    robot: dict
    pose: dict
    robot_ran: int
    pose_ran: int


def results_markdown(c: Comparison, robot_md: str, pose_md: str, observed: list[str], out: Path, cmd: str, commit: str) -> str:
    budgets = [f"| {e.label} | " + " | ".join(training_budget(e, t) for t in c.tasks) + " |"
               for e in c.entries if e.spec in learned_names()]
    s = c.spec
    return f"""# Policy comparison: robot trials and pose benchmark

Command: `{cmd}`
Commit: `{commit}`
Date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; robot trials at seeds {s.seed}..{s.seed + s.trials - 1} on
the test shapes; pose benchmark on {c.shapes} test shapes per task; depth cameras `{sensor_text(s)}` in both.
{provenance(c.robot_ran, len(c.robot) * s.trials, c.pose_ran, len(c.pose), out)}

## Robot trials (successes of {s.trials})

{robot_md}

![success per task and policy](success.png)

## Pose benchmark (test shapes)

RMSE(T) of the object's centre, RMSE(R) over symmetry-aligned Euler angles (docs/guides/training.md, "The network"), Chamfer
distance (CD, mean squared nearest distance both ways) between the cloud moved by the predicted and the
true pose. Per-object (A, B) figures and latency are in `pose.csv`.

{pose_md}

## Read off the tables

{chr(10).join('- ' + x for x in observed) or '- (no learned policy)'}

## Training budgets (steps, wall minutes on this machine's CPU)

| policy | {' | '.join(c.tasks)} |
|---|{'---|' * len(c.tasks)}
{chr(10).join(budgets)}
"""


def write_outputs(c: Comparison, out: Path, cmd: str, commit: str) -> tuple[str, str]:
    """robot.md/csv, pose.md/csv, success.png and results.md in ``out``; returns the two tables' markdown."""
    policies, sensor = [e.label for e in c.entries], sensor_text(c.spec)
    out.mkdir(parents=True, exist_ok=True)
    rrows = robot_rows(c.robot, policies, c.tasks, sensor)
    prow = pose_rows(c.pose, policies, c.tasks)
    robot_md = robot_markdown(rrows, c.tasks, c.spec.trials, descriptions(c.entries), sensor)
    pose_md = pose_markdown(prow, policies, c.tasks) if prow else "(no learned policy, or --no-pose)"
    write_text_atomic(out / "robot.md", robot_md + "\n")
    write_text_atomic(out / "pose.md", pose_md + "\n")
    write_csv(out / "robot.csv", rrows)
    write_csv(out / "pose.csv", prow)
    bar_chart(out / "success.png", rrows, c.tasks, c.spec.trials, sensor)
    write_text_atomic(out / "results.md", results_markdown(c, robot_md, pose_md, observations(rrows, prow, c.tasks), out, cmd, commit))
    return robot_md, pose_md
