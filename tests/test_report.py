"""The HTML run report: its content from results dicts (parsed), what a real headless browser renders of it, and
the front ends' --report flag (a bad folder exits 2 before any trial; a 1-trial run with a video gets a page).

The browser tests drive Debian's chromium through chromedriver with selenium. Without them they are skipped,
unless ``SIMASSEMBLY_REQUIRE_BROWSER=1`` (CI), where a missing browser fails.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest

from simassembly.errors import ConfigError
from simassembly.eval.metrics import success_interval
from simassembly.eval.report import REPORT_FILE, check_report_dir, write_report
from simassembly.eval.results import summarize
from simassembly.eval.spec import RunSpec
from simassembly.eval.stages import STAGES
from simassembly.eval.trial import TrialResult
from simassembly.sim.video import VideoSpec

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
HOSTILE = '<script>alert("x")</script>&amp;'


# ----------------------------------------------------------------------------- fixtures
def _trial(seed: int, failure: str | None, stage: str, task: str = "plug", policy: str = "twobytwo",
           detail: str = "") -> TrialResult:
    nan = float("nan")
    return TrialResult(task=task, policy=policy, seed=seed, shape_seed=10000 + seed, success=failure is None,
                       failure=failure, detail=detail, t_err_mm=nan if failure == "policy_error" else 0.5 + seed,
                       r_err_deg=nan if failure == "policy_error" else 0.3 * seed, pred_err_a_mm=1.5, pred_err_a_deg=2.0,
                       pred_err_b_mm=0.7, pred_err_b_deg=1.3, timings={"predict": 0.042, "simulate": 12.0}, stage=stage)


def _results(task: str = "plug", policy: str = "twobytwo", planned: int = 6, detail: str = "") -> dict:
    """6 trials: 3 successes, 2 failures, 1 policy_error (not counted): k/N = 3/5."""
    trials = [_trial(0, None, "assembled", task, policy), _trial(1, "pins_not_inserted", "settled", task, policy, detail),
              _trial(2, None, "assembled", task, policy), _trial(3, "policy_error", "none", task, policy, "PolicyError: boom"),
              _trial(4, "missed_grasp", "planned", task, policy, "pads closed to 1 mm"),
              _trial(5, None, "assembled", task, policy)][:planned]
    cfg = RunSpec(task=task, policy=policy, trials=6, seed=0)
    return json.loads(json.dumps(summarize(cfg, trials, "sha-of-task", "fp-of-model")))  # as read from a file


def _tiny_videos(folder: Path, task: str, policy: str, seeds: list[int]) -> None:
    """A 5-frame 64x48 mp4 per seed, named as run's --video names them."""
    import imageio.v2 as imageio

    folder.mkdir(parents=True, exist_ok=True)
    for s in seeds:
        frames = [np.full((48, 64, 3), (40 * i, 200 - 30 * i, 90), np.uint8) for i in range(5)]
        imageio.mimwrite(VideoSpec(str(folder)).path_for(task, policy, s), frames, fps=5, codec="libx264",
                         macro_block_size=2, ffmpeg_log_level="error")


class Node:
    """An element of the parsed page: tag, attributes and its children (elements and text, in order)."""

    def __init__(self, tag: str, attrs: dict, parent: Node | None):
        self.tag, self.attrs, self.parent, self.children = tag, attrs, parent, []

    def text(self) -> str:
        return "".join(c if isinstance(c, str) else c.text() for c in self.children)

    def iter(self):
        yield self
        for c in self.children:
            if isinstance(c, Node):
                yield from c.iter()

    def find_all(self, tag: str | None = None, cls: str | None = None) -> list[Node]:
        return [n for n in self.iter() if (tag is None or n.tag == tag)
                and (cls is None or cls in n.attrs.get("class", "").split())]


class _Tree(HTMLParser):
    VOID = {"meta", "img", "br", "link", "input", "hr", "col", "source"}

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.root = self.cur = Node("#root", {}, None)

    def handle_starttag(self, tag, attrs):
        node = Node(tag, {k: v or "" for k, v in attrs}, self.cur)
        self.cur.children.append(node)
        if tag not in self.VOID:
            self.cur = node

    def handle_startendtag(self, tag, attrs):
        self.cur.children.append(Node(tag, {k: v or "" for k, v in attrs}, self.cur))

    def handle_endtag(self, tag):
        n = self.cur
        while n is not None and n.tag != tag:
            n = n.parent
        if n is not None and n.parent is not None:
            self.cur = n.parent

    def handle_data(self, data):
        self.cur.children.append(data)


def _parse(path: Path) -> Node:
    tree = _Tree()
    tree.feed(path.read_text(encoding="utf-8"))
    tree.close()
    return tree.root


# ----------------------------------------------------------------------------- the interval
def test_success_interval_is_the_exact_clopper_pearson_interval():
    from scipy.stats import beta

    for k, n in ((7, 10), (3, 5), (1, 1), (0, 10), (10, 10), (13, 40)):
        lo, hi = success_interval(k, n)
        want_lo = beta.ppf(0.025, k, n - k + 1) if k else 0.0  # the textbook formula
        want_hi = beta.ppf(0.975, k + 1, n - k) if k < n else 1.0
        assert lo == pytest.approx(want_lo, abs=1e-9) and hi == pytest.approx(want_hi, abs=1e-9), (k, n)
    assert success_interval(7, 10) == pytest.approx((0.3475, 0.9333), abs=1e-4)
    assert success_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="k=4, n=3"):
        success_interval(4, 3)


# ----------------------------------------------------------------------------- page content (parsed)
def test_page_holds_summary_trials_breakdown_config_and_escapes_text(tmp_path):
    vids = tmp_path / "vids"
    _tiny_videos(vids, "plug", "twobytwo", [0, 1])
    res = _results(detail=HOSTILE)
    other = {**_results(task="cup", policy="oracle"), "label": f"lab{HOSTILE}"}
    page = write_report([res, other], tmp_path / "rep", vids, commit="0123abc (with uncommitted changes)",
                        command=f"python -m simassembly.run --task {HOSTILE}")
    assert page == tmp_path / "rep" / REPORT_FILE
    root = _parse(page)
    text = root.text()
    assert not [s for s in root.find_all("script")], "no script element: the hostile text was escaped"
    assert HOSTILE in text  # shown as the text it is
    summary = root.find_all("tr", "summary-row")
    assert len(summary) == 2
    cells = [c.text() for c in summary[0].find_all("td")]
    assert cells[:7] == ["plug", "twobytwo", "3/5", "60%", "15%–95%", "1", "6"]  # CP(3, 5) = 14.7%..94.7%
    assert summary[1].find_all("td")[1].text() == f"lab{HOSTILE}"
    sections = root.find_all("section", "run")
    assert len(sections) == 2
    rows = sections[0].find_all("tr", "trial")
    assert [r.attrs["data-seed"] for r in rows] == ["0", "1", "2", "3", "4", "5"]
    assert [r.attrs["class"].split()[1] for r in rows] == ["ok", "fail", "ok", "infra", "fail", "ok"]
    assert [[x.text() for x in r.find_all("span", "reason")] for r in rows] == [
        [], ["pins_not_inserted"], [], ["policy_error"], ["missed_grasp"], []]
    assert rows[1].find_all("span", "detail")[0].text() == HOSTILE and not rows[0].find_all("span", "detail")
    first = [c.text() for c in rows[1].find_all("td")]
    assert first[:2] == ["1", "10001"] and "settled" in first[3] and first[5:11] == ["1.5", "0.3", "1.5", "2.0", "0.7", "1.3"]
    assert [c.text() for c in rows[3].find_all("td")][5] == "—"  # NaN error of a policy_error trial
    # failure breakdown and stages
    reasons = {r.find_all("td")[0].text(): r.find_all("td")[1].text() for r in sections[0].find_all("table", "reasons")[0].find_all("tr")[1:]}
    assert reasons == {"missed_grasp": "1", "pins_not_inserted": "1", "policy_error": "1"}
    names, furthest, reached = ([c.text() for c in row.find_all(None)[1:] if c.tag in ("th", "td")]
                                for row in sections[0].find_all("table", "stages")[0].find_all("tr"))
    assert names[0] == "stage" and furthest[0] == "furthest" and reached[0] == "reached"
    stages = {s: (f, r) for s, f, r in zip(names[1:], furthest[1:], reached[1:], strict=True)}
    assert list(stages) == list(STAGES)
    assert stages["assembled"] == ("3", "3") and stages["settled"] == ("1", "4") and stages["planned"] == ("1", "5")
    assert stages["none"] == ("0", "5")  # the policy_error trial is not counted
    # config and provenance
    config = sections[0].find_all("details", "config")[0].text()
    for want in ("sha-of-task", "fp-of-model", "split", "test", "trials", "6"):
        assert want in config
    assert "0123abc (with uncommitted changes)" in text and "--task " + HOSTILE in text
    # the chart: inline svg with one bar label per section
    svg = root.find_all("figure", "chart")[0].find_all("svg")
    assert svg and "plug / twobytwo" in svg[0].text() and "3/5" in svg[0].text()


def test_thumbnails_and_videos_are_inside_the_folder_and_survive_a_move(tmp_path):
    vids = tmp_path / "vids"
    _tiny_videos(vids, "plug", "twobytwo", [0, 1])
    rep = tmp_path / "rep"
    write_report([_results()], rep, vids)
    moved = tmp_path / "elsewhere" / "moved"
    shutil.move(str(rep), moved)
    shutil.rmtree(vids)  # the page must not need the original videos
    root = _parse(moved / REPORT_FILE)
    rows = root.find_all("tr", "trial")
    imgs = [r.find_all("img") for r in rows]
    assert [len(i) for i in imgs] == [1, 1, 0, 0, 0, 0]
    for row, (img,) in zip(rows[:2], imgs[:2], strict=True):
        src, href = unquote(img.attrs["src"]), unquote(row.find_all("a")[0].attrs["href"])
        assert not src.startswith(("/", "file:", "http")) and (moved / src).stat().st_size > 0
        assert href.endswith(f"seed{row.attrs['data-seed']}.mp4") and (moved / href).stat().st_size > 0
        from PIL import Image

        assert Image.open(moved / src).size == (int(img.attrs["width"]), int(img.attrs["height"])) == (64, 48)
    for r in rows[2:]:
        assert "no video" in r.find_all("td", "media")[0].text()
    # nothing on the page reaches the network or outside the folder
    for n in root.iter():
        for key in ("src", "href", "xlink:href"):
            v = n.attrs.get(key)
            if v is not None and not v.startswith("#"):
                assert (moved / unquote(v)).is_file(), (n.tag, key, v)


def test_without_videos_each_cell_says_so_and_there_is_no_image(tmp_path):
    root = _parse(write_report([_results()], tmp_path / "rep"))
    assert not root.find_all("img")
    cells = [c.text() for c in root.find_all("td", "media")]
    assert cells == ["no video recorded"] * 6
    assert not (tmp_path / "rep" / "media").exists()


def test_an_unreadable_video_is_named_in_its_cell(tmp_path):
    vids = tmp_path / "vids"
    vids.mkdir()
    VideoSpec(str(vids)).path_for("plug", "twobytwo", 0).write_bytes(b"not an mp4")
    root = _parse(write_report([_results()], tmp_path / "rep", vids))
    cell = root.find_all("td", "media")[0]
    assert "video unreadable" in cell.text() and not cell.find_all("img")


def test_an_incomplete_run_is_marked_and_counts_only_what_finished(tmp_path):
    root = _parse(write_report([_results(planned=2)], tmp_path / "rep"))
    assert "Incomplete: 2 of 6 trials finished" in root.find_all("p", "banner")[0].text()
    assert [c.text() for c in root.find_all("tr", "summary-row")[0].find_all("td")][2:] == ["1/2", "50%", "1%–99%", "0", "2 of 6"]


def test_malformed_results_are_refused_naming_the_field(tmp_path):
    bad = _results()
    bad["trials"][2]["seed"] = "two"
    with pytest.raises(ConfigError, match=r"results\[0\]\.trials\[2\]\.seed"):
        write_report([bad], tmp_path / "rep")
    with pytest.raises(ConfigError, match="no results"):
        write_report([], tmp_path / "rep")
    with pytest.raises(ConfigError, match="'trials'"):
        write_report([{"task": "plug"}], tmp_path / "rep")
    assert not (tmp_path / "rep" / REPORT_FILE).exists()


# ----------------------------------------------------------------------------- --report checks
def test_check_report_dir_refuses_a_file_and_an_unwritable_place(tmp_path):
    f = tmp_path / "file.html"
    f.write_text("x")
    with pytest.raises(ConfigError, match=f"--report {f}: is a regular file"):
        check_report_dir(f)
    with pytest.raises(ConfigError, match="cannot write"):
        check_report_dir("/proc/self/report")
    old = tmp_path / "old"
    old.mkdir()
    (old / REPORT_FILE).write_text("earlier")
    assert check_report_dir(old) == old.resolve() and check_report_dir(tmp_path / "new") == (tmp_path / "new").resolve()


@pytest.mark.parametrize("kind", ["a file", "unwritable"])
def test_run_with_a_bad_report_exits_2_before_any_trial(tmp_path, capsys, monkeypatch, kind):
    import simassembly.run as run

    bad = tmp_path / "taken" if kind == "a file" else Path("/proc/self/report")
    if kind == "a file":
        bad.write_text("x")
    monkeypatch.setattr(run, "run_batches", lambda *a, **k: pytest.fail("a trial ran"))
    out = tmp_path / "r.json"
    assert run.main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--json", str(out), "--report", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "--report" in err and str(bad) in err
    assert not out.exists()


def test_compare_with_a_bad_report_exits_2_before_any_trial(tmp_path, capsys, monkeypatch):
    import simassembly.compare as compare
    import simassembly.eval.compare as compare_lib

    bad = tmp_path / "taken"
    bad.write_text("x")
    monkeypatch.setattr(compare_lib, "run_robot", lambda *a, **k: pytest.fail("a trial ran"))
    assert compare.main(["--tasks", "bread", "--policies", "oracle", "--trials", "1", "--no-pose",
                         "--out", str(tmp_path / "out"), "--report", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "--report" in err and str(bad) in err


def test_an_interrupted_run_keeps_its_results_file_and_reports_what_finished(tmp_path, capsys, monkeypatch):
    import simassembly.run as run
    from simassembly.eval import runner

    def one_trial_then_ctrl_c(self, jobs, record):
        job = next(iter(jobs))
        record(job, _trial(job.seed, "missed_grasp", "planned", "bread", "oracle", "pads closed to 1 mm"))
        raise KeyboardInterrupt

    monkeypatch.setattr(runner.LocalPool, "run", one_trial_then_ctrl_c)
    out, rep = tmp_path / "r.json", tmp_path / "rep"
    assert run.main(["--task", "bread", "--policy", "oracle", "--trials", "3", "--json", str(out), "--report", str(rep)]) == 130
    assert [t["seed"] for t in json.loads(out.read_text())["trials"]] == [0]
    root = _parse(rep / REPORT_FILE)
    assert "Incomplete: 1 of 3 trials finished" in root.find_all("p", "banner")[0].text()
    assert [r.attrs["data-seed"] for r in root.find_all("tr", "trial")] == ["0"]
    assert "--report " + str(rep) in root.text()  # the command, as given


def test_compare_writes_one_section_per_task_and_policy(tmp_path, capsys, monkeypatch):
    import simassembly.compare as compare
    import simassembly.eval.compare as compare_lib

    def fake_robot(entries, tasks, spec, *a, **k):
        return {(e.label, t): [_trial(s, None if (s + i) % 2 else "pose_out_of_tolerance",
                                      "assembled" if (s + i) % 2 else "settled", t, e.spec)
                               for s in spec.seeds] for i, e in enumerate(entries) for t in tasks}, 0

    monkeypatch.setattr(compare_lib, "run_robot", fake_robot)
    rep = tmp_path / "rep"
    assert compare.main(["--tasks", "bread", "--policies", "oracle,noisy=noisy-oracle", "--trials", "3", "--no-pose",
                         "--out", str(tmp_path / "out"), "--report", str(rep)]) == 0
    root = _parse(rep / REPORT_FILE)
    summary = [[c.text() for c in row.find_all("td")][:4] for row in root.find_all("tr", "summary-row")]
    assert summary == [["bread", "oracle", "1/3", "33%"], ["bread", "noisy", "2/3", "67%"]]
    assert [len(s.find_all("tr", "trial")) for s in root.find_all("section", "run")] == [3, 3]
    assert "noisy-oracle" in root.find_all("section", "run")[1].find_all("p", "headline")[0].text()  # the spec


# ----------------------------------------------------------------------------- the browser
@pytest.fixture(scope="module")
def browser():
    """A headless chromium driven through chromedriver; skipped without one unless SIMASSEMBLY_REQUIRE_BROWSER=1."""
    required = os.environ.get("SIMASSEMBLY_REQUIRE_BROWSER") == "1"
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.is_file()]
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        missing.append("the selenium package")
    if missing:
        why = f"no browser for the report test: missing {', '.join(missing)} (apt-get install chromium chromium-driver)"
        if required:
            pytest.fail(why + "; SIMASSEMBLY_REQUIRE_BROWSER=1 requires it")
        pytest.skip(why)
    profile = tempfile.mkdtemp(prefix="simassembly-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                f"--user-data-dir={profile}", "--window-size=1280,1000"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=opts)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _rendered(driver, page: Path) -> dict:
    """What the browser shows of a report: summary cells' text, trial rows, images' load state, the chart's box."""
    from selenium.webdriver.common.by import By

    driver.get(page.resolve().as_uri())  # returns once the page and its images have loaded
    images = driver.execute_script(
        "return Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight, i.getAttribute('src')]);")
    chart = driver.find_element(By.CSS_SELECTOR, "figure.chart svg")
    return {
        "summary": [[c.text for c in row.find_elements(By.TAG_NAME, "td")]
                    for row in driver.find_elements(By.CSS_SELECTOR, "tr.summary-row")],
        "rows": driver.find_elements(By.CSS_SELECTOR, "tr.trial"),
        "images": images,
        "chart": (chart.is_displayed(), chart.size["width"], chart.size["height"]),
        "headline": driver.find_element(By.CSS_SELECTOR, "section.run p.headline").text,
        "no_video": [c.text for c in driver.find_elements(By.CSS_SELECTOR, "td.media") if "no video" in c.text],
    }


def _linked_video(driver) -> list:
    """[width, height, duration] of the first video the page links, as the browser decodes it (or ['error', code])."""
    driver.set_script_timeout(20)
    return driver.execute_async_script(
        "const done = arguments[arguments.length - 1], v = document.createElement('video');"
        "v.muted = true; v.preload = 'metadata';"
        "v.onloadedmetadata = () => done([v.videoWidth, v.videoHeight, v.duration]);"
        "v.onerror = () => done(['error', v.error && v.error.code]);"
        "v.src = document.querySelector('td.media a').href;")


@pytest.mark.slow
def test_browser_renders_summary_rows_thumbnails_and_chart(browser, tmp_path):
    vids = tmp_path / "vids"
    _tiny_videos(vids, "plug", "twobytwo", [0, 1, 2])
    page = write_report([_results(detail=HOSTILE)], tmp_path / "rep", vids)
    seen = _rendered(browser, page)
    assert seen["summary"] == [["plug", "twobytwo", "3/5", "60%", "15%–95%", "1", "6"]]
    assert "3/5 successes" in seen["headline"] and "60%" in seen["headline"]
    assert len(seen["rows"]) == 6
    assert len(seen["images"]) == 3
    for complete, width, height, src in seen["images"]:
        assert complete and width > 0 and height > 0, src
    assert len(seen["no_video"]) == 3
    shown, w, h = seen["chart"]
    assert shown and w > 100 and h > 50
    assert HOSTILE in seen["rows"][1].text  # rendered as text, not run
    assert _linked_video(browser)[:2] == [64, 48]  # the copied video plays
    assert browser.execute_script("return document.querySelectorAll('script').length") == 0


@pytest.mark.slow
def test_browser_sees_a_broken_thumbnail_as_broken(browser, tmp_path):
    """The image check can fail: a thumbnail whose file is gone is not complete with a width."""
    vids = tmp_path / "vids"
    _tiny_videos(vids, "plug", "twobytwo", [0])
    page = write_report([_results()], tmp_path / "rep", vids)
    next((tmp_path / "rep" / "media").rglob("*.jpg")).unlink()
    (_, width, _, src), = _rendered(browser, page)["images"]
    assert width == 0, src  # (a broken image is 'complete' too: the width is what tells)


@pytest.mark.slow
def test_a_real_run_with_video_gets_a_report_the_browser_renders(browser, tmp_path, capsys):
    from simassembly.run import main as run_main

    out, vids, rep = tmp_path / "r.json", tmp_path / "vids", tmp_path / "rep"
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--json", str(out), "--video", str(vids),
                     "--video-size", "96x72", "--video-fps", "4", "--report", str(rep)]) == 0
    assert f"report: {rep.resolve() / REPORT_FILE}" in capsys.readouterr().err
    results = json.loads(out.read_text())
    seen = _rendered(browser, rep / REPORT_FILE)
    k, n = results["successes"], results["n_trials"]
    assert seen["summary"][0][:3] == ["bread", "oracle", f"{k}/{n}"] and n == 1
    assert len(seen["rows"]) == 1 and seen["rows"][0].get_attribute("data-seed") == "0"
    (complete, width, height, src), = seen["images"]
    assert complete and (width, height) == (192, 72)  # the scene camera beside the wrist view
    width, height, duration = _linked_video(browser)
    assert (width, height) == (192, 72) and duration == pytest.approx(results["trials"][0]["sim_time"], abs=0.5)
    # the same page again from the results file alone
    again = write_report([results], tmp_path / "again", vids)
    assert _rendered(browser, again)["summary"] == seen["summary"]
