"""The HTML run report: one self-contained page ``<dir>/index.html`` over one or more results files.

``write_report(results, out_dir, videos_dir=None)`` takes results as written by ``eval/results.py``
(``summarize``: one dict per (task, policy), ``run`` writes one and ``compare`` one per pair) and writes:

* a summary per (task, policy): k/N successes, the rate, its two-sided 95% Clopper-Pearson interval
  (``metrics.success_interval``) and the trials left out of the rate (``results.INFRASTRUCTURE_FAILURES``),
  counted as the run's table counts them (``results.counted``);
* a bar chart of the rates with the interval as error bars (matplotlib, inlined as SVG);
* per (task, policy): the failure reasons and the furthest stages reached (``stages.py``), the config,
  the task file's digest and the model's fingerprint, and a row per trial with its outcome, stage, pose
  errors and a thumbnail (the video's last frame, the outcome written on it) linking to the trial's video.

The page needs no network: CSS and the chart are inline, and each video and thumbnail is copied under
``<dir>/media/`` and linked relatively, so the folder can be moved or archived whole. Every text that
comes from a results file (task names, policy specs, details) is HTML-escaped. See docs/guides/evaluation.md,
"Reports".
"""

from __future__ import annotations

import html
import io
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from ..errors import ConfigError
from ..outputs import check_output_dir, copy_file_atomic, output_subdir, path_component, replace_atomically, write_text_atomic
from ..sim.video import VideoSpec
from .metrics import success_interval
from .results import INFRASTRUCTURE_FAILURES, counted, trial_from_json
from .stages import STAGES, Stage, stage_counts
from .trial import TrialResult

REPORT_FILE = "index.html"
MEDIA_DIR = "media"  # under the report folder: copied videos and their thumbnails
THUMB_MAX = (320, 240)  # [px] a thumbnail's largest width and height
CONFIDENCE = 0.95
_VIDEO_CONFIG_KEYS = ("video_camera", "video_size", "video_fps", "video_wrist", "video_msaa")


def check_report_dir(path: str | os.PathLike, flag: str = "--report") -> Path:
    """The report folder, checked before any trial (``outputs.check_output_dir``): absent and creatable, or
    a writable folder (a folder holding an earlier report is accepted; its page is replaced). A file, FIFO
    or device, or a place that cannot be written, is refused with a ConfigError naming the path."""
    return check_output_dir(path, flag, force=True)


# ----------------------------------------------------------------------------- the data of one section
@dataclass(frozen=True)
class RunSection:
    """One results file's part of the report: its (task, policy), trials in seed order and counts."""

    label: str  # the policy's name on the page (compare's row label, else the spec)
    task: str
    policy: str  # the policy spec
    raw: dict  # the results file as given
    trials: list[TrialResult]
    successes: int  # k of the counted trials
    n_counted: int  # N: the trials the success rate counts
    n_excluded: int  # infrastructure failures, kept but not counted

    @property
    def rate(self) -> float | None:
        return self.successes / self.n_counted if self.n_counted else None

    @property
    def interval(self) -> tuple[float, float]:
        return success_interval(self.successes, self.n_counted, CONFIDENCE)

    @property
    def config(self) -> dict:
        """The results file's ``config`` (what the run was asked for), empty if it has none."""
        return self.raw["config"] if isinstance(self.raw.get("config"), dict) else {}

    @property
    def planned(self) -> int | None:
        """How many trials the run asked for (its config's ``trials``), if the file says."""
        n = self.config.get("trials")
        return n if isinstance(n, int) and not isinstance(n, bool) else None


def section_from_results(raw: dict, where: str = "results") -> RunSection:
    """A results dict -> its section, every trial type-checked (``results.trial_from_json``); a ConfigError
    names what is malformed."""
    if not isinstance(raw, dict) or not isinstance(raw.get("trials"), list):
        raise ConfigError(f"{where}: not a simassembly results file (expected an object with 'trials')")
    for key in ("task", "policy"):
        if not isinstance(raw.get(key), str):
            raise ConfigError(f"{where}.{key} = {raw.get(key)!r}: expected a string")
    trials = sorted((trial_from_json(t, f"{where}.trials[{i}]") for i, t in enumerate(raw["trials"])),
                    key=lambda r: r.seed)
    scored = counted(trials)
    label = raw.get("label") if isinstance(raw.get("label"), str) else raw["policy"]
    return RunSection(label=label, task=raw["task"], policy=raw["policy"], raw=raw, trials=trials,
                      successes=sum(r.success for r in scored), n_counted=len(scored),
                      n_excluded=len(trials) - len(scored))


# ----------------------------------------------------------------------------- media


@dataclass(frozen=True)
class Media:
    """A trial's video and thumbnail as the page links them (paths relative to the report folder), or why not."""

    video: str | None = None
    thumb: str | None = None
    thumb_size: tuple[int, int] = (0, 0)  # [px] width, height
    note: str = "no video recorded"


def _last_frame(video: Path):
    """The last frame of an mp4 (H, W, 3 uint8): the video writes the trial's outcome on its last second."""
    import imageio.v2 as imageio

    last = None
    with imageio.get_reader(str(video)) as reader:
        for frame in reader:
            last = frame
    if last is None:
        raise ValueError("the video has no frames")
    return last


def _media(sec: RunSection, trial: TrialResult, folder: str, videos_dir: Path | None, out_dir: Path) -> Media:
    """Copy ``trial``'s video under ``out_dir/media/<folder>/`` (unless it already lies in ``out_dir``, a resolved
    path) and write its thumbnail there."""
    if videos_dir is None:
        return Media()
    src = VideoSpec(directory=str(videos_dir)).path_for(sec.task, sec.policy, trial.seed)  # the name run's --video gives
    if not src.is_file():
        return Media(note=f"no video ({src.name} not in the video folder)")
    media = output_subdir(out_dir, MEDIA_DIR, folder)  # refuses a link planted at media/ or below
    src_real = src.resolve()
    if src_real.is_relative_to(out_dir):  # already inside the report folder: link it where it is
        video = src_real
    else:
        video = media / f"seed{int(trial.seed)}.mp4"
        copy_file_atomic(src_real, video)
    try:
        frame = _last_frame(video)
    except Exception as exc:  # a decoder's failure on one file must not lose the page: the cell says so
        return Media(video=video.relative_to(out_dir).as_posix(),
                     note=f"video unreadable ({type(exc).__name__}: {str(exc)[:200]})")  # a decoder's log can be long
    from PIL import Image

    img = Image.fromarray(frame)
    img.thumbnail(THUMB_MAX)
    thumb = media / f"seed{int(trial.seed)}.jpg"
    replace_atomically(thumb, lambda f: img.save(f, format="JPEG", quality=82), binary=True)
    return Media(video=video.relative_to(out_dir).as_posix(), thumb=thumb.relative_to(out_dir).as_posix(),
                 thumb_size=img.size, note="")


# ----------------------------------------------------------------------------- chart
def chart_svg(sections: list[RunSection]) -> str:
    """Horizontal bars, one per (task, policy): the success rate [%] with its interval as error bars; an
    ``<svg>`` element to inline."""
    from matplotlib import rc_context
    from matplotlib.figure import Figure

    n = len(sections)
    fig = Figure(figsize=(7.5, 0.9 + 0.42 * n), dpi=96)
    ax = fig.subplots()
    y = list(range(n))[::-1]  # the first section on top
    policies = list(dict.fromkeys(s.label for s in sections))
    colours = [f"C{policies.index(s.label) % 10}" for s in sections]
    for yi, s, colour in zip(y, sections, colours, strict=True):
        if s.rate is None:
            ax.text(1, yi, "no counted trial", va="center", fontsize=9, color="#666", parse_math=False)
            continue
        lo, hi = s.interval
        ax.barh(yi, 100 * s.rate, height=0.6, color=colour, alpha=0.85)
        ax.errorbar(100 * s.rate, yi, xerr=[[100 * (s.rate - lo)], [100 * (hi - s.rate)]], fmt="none",
                    ecolor="#222", elinewidth=1.2, capsize=4)
        ax.text(min(100 * hi + 2, 101), yi, f"{s.successes}/{s.n_counted}", va="center", fontsize=9, parse_math=False)
    ax.set_yticks(y, [f"{s.task} / {s.label}" for s in sections], parse_math=False)
    ax.set_xlim(0, 110)
    ax.set_xticks(range(0, 101, 20))
    ax.set_ylim(-0.6, n - 0.4)
    ax.set_xlabel(f"success [%]   (whiskers: {100 * CONFIDENCE:.0f}% Clopper–Pearson interval)")
    ax.grid(axis="x", alpha=0.3)
    ax.spines[["top", "right"]].set_visible(False)
    fig.tight_layout()
    buf = io.StringIO()
    # text stays text (selectable, escaped by matplotlib); a fixed salt and no date keep the file reproducible
    with rc_context({"svg.fonttype": "none", "svg.hashsalt": "simassembly-report"}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    svg = buf.getvalue()
    return svg[svg.index("<svg"):]


# ----------------------------------------------------------------------------- html
def _e(value: object) -> str:
    return html.escape(str(value), quote=True)


def _num(value: float | None, fmt: str = ".1f") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return format(value, fmt)


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{100 * value:.0f}%"


def _interval(sec: RunSection) -> str:
    """The interval as the page shows it ('—' without a counted trial: it would be all of 0..100%)."""
    if not sec.n_counted:
        return "—"
    lo, hi = sec.interval
    return f"{_pct(lo)}–{_pct(hi)}"


def _outcome(r: TrialResult) -> tuple[str, str]:
    """(css class, word) of a trial's outcome, as the run's table names it."""
    if r.success:
        return "ok", "success"
    if r.failure in INFRASTRUCTURE_FAILURES:
        return "infra", "not counted"
    return "fail", "failure"


def _stage_cell(stage: str) -> str:
    i = STAGES.index(stage)
    width = 100 * i / (len(STAGES) - 1)
    return (f'<td class="stage" title="{i} of {len(STAGES) - 1}: {" &lt; ".join(STAGES)}">'
            f'<span class="stagebar"><span style="width:{width:.0f}%"></span></span>{_e(stage)}</td>')


def _media_cell(m: Media, r: TrialResult) -> str:
    if m.thumb is not None:
        alt = f"last frame of seed {r.seed}"
        w, h = m.thumb_size
        return (f'<td class="media"><a href="{_e(quote(m.video))}" title="play the video of seed {r.seed}">'
                f'<img class="thumb" src="{_e(quote(m.thumb))}" width="{w}" height="{h}" alt="{_e(alt)}"></a></td>')
    if m.video is not None:
        return f'<td class="media"><a href="{_e(quote(m.video))}">video</a><br><span class="muted">{_e(m.note)}</span></td>'
    return f'<td class="media"><span class="muted">{_e(m.note)}</span></td>'


def _trial_rows(sec: RunSection, media: list[Media]) -> str:
    rows = []
    for r, m in zip(sec.trials, media, strict=True):
        cls, word = _outcome(r)
        latency = _num(1000 * r.timings["predict"], ".0f") if "predict" in r.timings else "—"
        reason = f'<span class="reason">{_e(r.failure)}</span>' if r.failure else ""
        detail = f'<span class="detail">{_e(r.detail)}</span>' if r.detail else ""
        rows.append(
            f'<tr class="trial {cls}" data-seed="{r.seed}"><td class="n">{r.seed}</td>'
            f'<td class="n">{r.shape_seed}</td><td><span class="pill {cls}">{word}</span></td>{_stage_cell(r.stage)}'
            f'<td class="failure">{reason}{detail}</td>'
            f'<td class="n">{_num(r.t_err_mm)}</td><td class="n">{_num(r.r_err_deg)}</td>'
            f'<td class="n">{_num(r.pred_err_a_mm)}</td><td class="n">{_num(r.pred_err_a_deg)}</td>'
            f'<td class="n">{_num(r.pred_err_b_mm)}</td><td class="n">{_num(r.pred_err_b_deg)}</td>'
            f'<td class="n">{latency}</td><td class="n">{_num(sum(r.timings.values()))}</td>{_media_cell(m, r)}</tr>')
    return "\n".join(rows)


def _breakdown(sec: RunSection) -> str:
    scored = counted(sec.trials)
    reasons: dict[str, int] = {}
    for r in sec.trials:
        if not r.success:
            reasons[r.failure or "?"] = reasons.get(r.failure or "?", 0) + 1
    reason_rows = "".join(
        f'<tr class="{"infra" if f in INFRASTRUCTURE_FAILURES else "fail"}"><td>{_e(f)}</td><td class="n">{c}</td>'
        f'<td class="muted">{"not counted" if f in INFRASTRUCTURE_FAILURES else ""}</td></tr>'
        for f, c in sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0])))
    reason_rows = reason_rows or '<tr><td colspan="3" class="muted">no failure</td></tr>'
    furthest = stage_counts(r.stage for r in scored)
    at_least, total = {}, 0
    for s in reversed(STAGES):  # a trial that reached a stage also passed every one before it
        total += furthest[s]
        at_least[s] = total

    def cls(s: str) -> str:
        return "ok" if s == Stage.ASSEMBLED else "zero" if not furthest[s] else ""

    stage_rows = (
        "<tr><th>stage</th>" + "".join(f'<th class="{cls(s)}">{_e(s)}</th>' for s in STAGES) + "</tr>"
        + '<tr class="furthest"><th>furthest</th>' + "".join(f'<td class="n {cls(s)}">{furthest[s]}</td>' for s in STAGES) + "</tr>"
        + '<tr class="reached"><th>reached</th>' + "".join(f'<td class="n">{at_least[s]}</td>' for s in STAGES) + "</tr>")
    return f"""<div class="breakdown">
<table class="small reasons"><caption>Failure reasons (all {len(sec.trials)} trials)</caption>
<thead><tr><th>failure</th><th>trials</th><th></th></tr></thead><tbody>{reason_rows}</tbody></table>
<div><table class="small stages"><caption>Stages of the {len(scored)} counted trials</caption>
<tbody>{stage_rows}</tbody></table>
<p class="note">furthest: trials that stopped at the stage; reached: trials that got at least that far.</p></div>
</div>"""


def _config_table(sec: RunSection) -> str:
    cfg = dict(sec.config)
    if not cfg.get("video"):  # without a video folder these keys hold RunConfig's defaults, not what ran
        for key in _VIDEO_CONFIG_KEYS:
            cfg.pop(key, None)
    cfg["task_file_sha256"] = sec.raw.get("task_file_sha256")
    cfg["policy_fingerprint"] = sec.raw.get("policy_fingerprint")
    if "git_commit" in sec.raw:
        cfg["git_commit"] = sec.raw["git_commit"]

    def show(v: object) -> str:
        if v is None:
            return '<span class="muted">—</span>'
        if isinstance(v, (list, tuple)):
            return _e(", ".join("=".join(map(str, x)) if isinstance(x, (list, tuple)) else str(x) for x in v) or "(none)")
        return _e(v)

    rows = "".join(f"<tr><th>{_e(k)}</th><td><code>{show(v)}</code></td></tr>" for k, v in cfg.items())
    return f'<details class="config"><summary>Config and provenance</summary><table class="kv">{rows}</table></details>'


def _section_html(j: int, sec: RunSection, media: list[Media]) -> str:
    planned = sec.planned
    incomplete = (f'<p class="banner">Incomplete: {len(sec.trials)} of {planned} trials finished '
                  "(the run was interrupted or stopped); the figures are of those.</p>"
                  if planned is not None and len(sec.trials) < planned else "")
    excluded = (f", {sec.n_excluded} not counted ({_e(', '.join(INFRASTRUCTURE_FAILURES))})" if sec.n_excluded else "")
    return f"""<section class="run" id="run-{j}">
<h2>{_e(sec.task)} / {_e(sec.label)}</h2>
{incomplete}<p class="headline"><span class="big">{sec.successes}/{sec.n_counted}</span> successes
({_pct(sec.rate)}, {100 * CONFIDENCE:.0f}% interval {_interval(sec)}){excluded}.
Policy <code>{_e(sec.policy)}</code>.</p>
{_breakdown(sec)}
{_config_table(sec)}
<div class="scroll"><table class="trials">
<thead><tr><th rowspan="2" class="n">seed</th><th rowspan="2" class="n">shape</th><th rowspan="2">outcome</th>
<th rowspan="2">furthest stage</th><th rowspan="2">failure and detail</th>
<th colspan="2" class="group" title="A relative to B after settling, vs assembled, modulo symmetry">final error</th>
<th colspan="2" class="group" title="the policy's estimate of A's pose vs the truth">policy error A</th>
<th colspan="2" class="group" title="the policy's estimate of B's pose vs the truth">policy error B</th>
<th rowspan="2" class="n" title="the policy's latency">policy<br>[ms]</th>
<th rowspan="2" class="n" title="wall time of the trial">time<br>[s]</th>
<th rowspan="2">video (last frame)</th></tr>
<tr><th class="n">mm</th><th class="n">deg</th><th class="n">mm</th><th class="n">deg</th><th class="n">mm</th><th class="n">deg</th></tr>
</thead>
<tbody>
{_trial_rows(sec, media)}
</tbody></table></div>
</section>"""


def _summary_table(sections: list[RunSection]) -> str:
    head = (f"<tr><th>task</th><th>policy</th><th>successes</th><th>rate</th>"
            f"<th>{100 * CONFIDENCE:.0f}% interval</th><th>not counted</th><th>trials</th></tr>")
    rows = []
    for j, s in enumerate(sections):
        rows.append(f'<tr class="summary-row"><td><a href="#run-{j}">{_e(s.task)}</a></td><td>{_e(s.label)}</td>'
                    f'<td class="n k">{s.successes}/{s.n_counted}</td><td class="n rate">{_pct(s.rate)}</td>'
                    f'<td class="n ci">{_interval(s)}</td><td class="n">{s.n_excluded}</td>'
                    f'<td class="n">{len(s.trials)}{"" if s.planned in (None, len(s.trials)) else f" of {s.planned}"}</td></tr>')
    return f'<table class="summary"><thead>{head}</thead><tbody>{"".join(rows)}</tbody></table>'


_CSS = """
:root { --ok:#1a7f37; --ok-bg:#dafbe1; --fail:#cf222e; --fail-bg:#ffebe9; --infra:#9a6700; --infra-bg:#fff8c5;
  --line:#d0d7de; --muted:#656d76; --head:#f6f8fa; }
* { box-sizing: border-box; }
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color:#1f2328;
  margin: 0 auto; padding: 24px 28px 48px; max-width: 1400px; }
h1 { font-size: 22px; margin: 0 0 4px; } h2 { font-size: 18px; margin: 0 0 8px; }
.sub, .muted { color: var(--muted); }
code { font: 12px ui-monospace, "DejaVu Sans Mono", monospace; overflow-wrap: anywhere; }
table { border-collapse: collapse; }
th, td { border-bottom: 1px solid var(--line); padding: 4px 8px; text-align: left; vertical-align: middle; }
thead th { background: var(--head); font-weight: 600; }
th.group { text-align: center; border-bottom: 1px solid #b9c1c9; }
.scroll { overflow-x: auto; }
td.n, th.n { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
.provenance { margin: 12px 0 20px; } .provenance th { width: 9em; color: var(--muted); font-weight: 500; }
.summary { margin: 8px 0 16px; } .summary td.k { font-weight: 600; }
figure.chart { margin: 0 0 24px; } figure.chart svg { max-width: 100%; height: auto; }
section.run { border-top: 2px solid var(--line); padding-top: 16px; margin-top: 28px; }
.headline .big { font-size: 20px; font-weight: 700; }
.banner { background: var(--infra-bg); color: var(--infra); border: 1px solid #d4a72c; padding: 8px 12px; border-radius: 6px; }
.breakdown { display: flex; gap: 32px; flex-wrap: wrap; align-items: flex-start; margin: 8px 0 12px; }
table.small caption { text-align: left; font-weight: 600; padding-bottom: 4px; white-space: nowrap; }
.note { font-size: 12px; color: var(--muted); margin: 4px 0 0; }
table.small td, table.small th { padding: 2px 10px; }
table.stages th { font-weight: 500; text-align: right; } table.stages tr:first-child th { background: var(--head); }
table.stages tr th:first-child { text-align: left; color: var(--muted); }
table.stages .zero { color: #aab1b9; } table.stages th.ok, table.stages td.ok { color: var(--ok); font-weight: 700; }
table.reasons tr.fail td:first-child { color: var(--fail); } table.reasons tr.infra td:first-child { color: var(--infra); }
details.config { margin: 4px 0 12px; } details.config summary { cursor: pointer; color: var(--muted); }
table.kv th { font-weight: 500; color: var(--muted); } table.kv td, table.kv th { padding: 2px 10px; }
table.trials { font-size: 13px; }
table.trials tbody tr:nth-child(even) { background: #fafbfc; }
table.trials tr.ok td:first-child { box-shadow: inset 4px 0 var(--ok); }
table.trials tr.fail td:first-child { box-shadow: inset 4px 0 var(--fail); }
table.trials tr.infra td:first-child { box-shadow: inset 4px 0 var(--infra); }
td.failure { min-width: 15em; max-width: 23em; }
td.failure .reason { display: block; font-weight: 600; } tr.fail .reason { color: var(--fail); }
tr.infra .reason { color: var(--infra); } tr.ok .reason { color: var(--muted); font-weight: 400; }
td.failure .detail { display: block; overflow-wrap: anywhere; color: #57606a; font-size: 12px; line-height: 1.35; }
.pill { display: inline-block; padding: 1px 8px; border-radius: 10px; font-size: 12px; font-weight: 600; white-space: nowrap; }
.pill.ok { background: var(--ok-bg); color: var(--ok); } .pill.fail { background: var(--fail-bg); color: var(--fail); }
.pill.infra { background: var(--infra-bg); color: var(--infra); }
td.stage { white-space: nowrap; }
.stagebar { display: inline-block; width: 36px; height: 6px; background: #eaeef2; border-radius: 3px; margin-right: 6px;
  vertical-align: middle; overflow: hidden; }
.stagebar span { display: block; height: 100%; background: #8c959f; }
tr.ok .stagebar span { background: var(--ok); }
td.media img.thumb { display: block; border: 1px solid var(--line); border-radius: 4px; width: 200px; height: auto; }
td.media { font-size: 12px; min-width: 150px; max-width: 220px; }
"""


def render_page(sections: list[RunSection], media: list[list[Media]], *, commit: str | None = None,
                command: str | None = None, videos_dir: str | os.PathLike | None = None, written: str | None = None) -> str:
    """The whole page as one HTML string (no file access)."""
    if len(sections) == 1:
        title = f"{sections[0].task} / {sections[0].label}"
    else:
        title = (f"{len(sections)} runs: {len({s.label for s in sections})} policies × "
                 f"{len({s.task for s in sections})} tasks")
    seeds = sorted({r.seed for s in sections for r in s.trials})
    span = f", seeds {seeds[0]}..{seeds[-1]}" if seeds else ""
    splits = ", ".join(sorted({str(s.config.get("split", s.raw.get("split", "?"))) for s in sections}))
    commit = commit or next((s.raw["git_commit"] for s in sections if isinstance(s.raw.get("git_commit"), str)), None)
    prov = [("command", f"<code>{_e(command)}</code>" if command else '<span class="muted">not recorded</span>'),
            ("commit", f"<code>{_e(commit)}</code>" if commit else '<span class="muted">not recorded</span>'),
            ("written", _e(written or time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))),
            ("videos", f"<code>{_e(videos_dir)}</code> (copied under <code>{MEDIA_DIR}/</code>)" if videos_dir
             else '<span class="muted">none recorded (run with --video DIR)</span>')]
    prov_rows = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in prov)
    body = "\n".join(_section_html(j, s, m) for j, (s, m) in enumerate(zip(sections, media, strict=True)))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>simassembly report: {_e(title)}</title>
<style>{_CSS}</style></head>
<body>
<header><h1>simassembly report: {_e(title)}</h1>
<p class="sub">{sum(len(s.trials) for s in sections)} trials{span}, split {_e(splits)}.
Success needs A released, at rest and assembled on B within tolerance (docs/design.md, "Success checks").</p></header>
<table class="provenance">{prov_rows}</table>
<h2>Summary</h2>
{_summary_table(sections)}
<figure class="chart" id="chart">{chart_svg(sections)}</figure>
{body}
</body></html>
"""


def write_report(results: list[dict], out_dir: str | os.PathLike, videos_dir: str | os.PathLike | None = None, *,
                 commit: str | None = None, command: str | None = None) -> Path:
    """Write ``out_dir/index.html`` for ``results`` (results dicts: ``results.summarize``'s, or results files
    read back; a ``label`` key names the policy's row) and return its path.

    ``videos_dir``: the ``--video`` folder of those runs; each trial's ``<task>_<policy>_seed<S>.mp4`` found there
    is copied under ``out_dir/media/`` with a thumbnail. ``commit`` and ``command`` are shown as given (a results
    dict's own ``git_commit`` is used when ``commit`` is None). Raises ConfigError for a malformed results dict,
    OSError when the folder cannot be written. The page is replaced atomically.
    """
    if not results:
        raise ConfigError("report: no results to report")
    sections = [section_from_results(r, f"results[{i}]") for i, r in enumerate(results)]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    out = out.resolve()  # media paths are taken relative to it
    vdir = Path(videos_dir) if videos_dir is not None else None
    media = [[_media(s, r, f"{j:02d}-{path_component(s.task)}-{path_component(s.label)}", vdir, out) for r in s.trials]
             for j, s in enumerate(sections)]
    page = render_page(sections, media, commit=commit, command=command, videos_dir=videos_dir)
    path = out / REPORT_FILE
    write_text_atomic(path, page)
    return path
