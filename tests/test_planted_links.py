"""Files the run did not make: a link planted in an output folder (a shared results folder, a checkout, an
unpacked archive) is replaced or refused, never written through; a name that becomes a path stays one file name."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from simassembly.errors import ConfigError
from simassembly.eval.report import MEDIA_DIR, REPORT_FILE, write_report
from simassembly.outputs import (
    copy_file_atomic,
    output_subdir,
    path_component,
    replace_atomically,
    write_json_atomic,
    write_text_atomic,
)
from simassembly.sim.video import TrialVideo, VideoSpec
from tests.test_report import _results, _tiny_videos


@pytest.fixture
def victim(tmp_path):
    v = tmp_path / "victim.txt"
    v.write_text("precious")
    return v


def _unchanged(victim: Path) -> bool:
    return victim.read_text() == "precious"


# ----------------------------------------------------------------------------- the one writer
@pytest.mark.parametrize("write", [
    lambda p: write_text_atomic(p, "page"),
    lambda p: write_json_atomic(p, {"a": 1}),
    lambda p: replace_atomically(p, lambda f: f.write(b"bytes"), binary=True),
], ids=["text", "json", "bytes"])
def test_a_link_at_the_destination_is_replaced_not_followed(tmp_path, victim, write):
    out = tmp_path / "out" / "file"
    out.parent.mkdir()
    out.symlink_to(victim)
    write(out)
    assert _unchanged(victim) and not out.is_symlink() and out.stat().st_size > 0
    assert sorted(p.name for p in out.parent.iterdir()) == ["file"]  # no temporary left


def test_the_temporary_name_is_fresh_so_a_link_planted_at_any_name_is_never_opened(tmp_path, victim):
    folder = tmp_path / "rep"
    folder.mkdir()
    for name in (".index.html.tmp", ".index.html.tmp.html", "index.tmp", ".index.html.0.tmp"):
        (folder / name).symlink_to(victim)
    write_text_atomic(folder / "index.html", "<html></html>")
    assert _unchanged(victim) and (folder / "index.html").read_text() == "<html></html>"


def test_a_copy_replaces_a_link_at_its_destination(tmp_path, victim):
    src = tmp_path / "src.bin"
    src.write_bytes(b"video")
    dst = tmp_path / "dst.mp4"
    dst.symlink_to(victim)
    copy_file_atomic(src, dst)
    assert _unchanged(victim) and dst.read_bytes() == b"video" and not dst.is_symlink()


def test_a_subfolder_that_is_a_link_or_a_file_is_refused(tmp_path, victim):
    root = tmp_path / "rep"
    root.mkdir()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (root / "media").symlink_to(elsewhere)
    with pytest.raises(ConfigError, match="media: is a symbolic link"):
        output_subdir(root, "media", "x")
    assert not any(elsewhere.iterdir())
    (root / "f").write_text("")
    with pytest.raises(ConfigError, match="f: is a regular file"):
        output_subdir(root, "f")
    with pytest.raises(ConfigError, match="not a plain folder name"):
        output_subdir(root, "../up")
    assert output_subdir(root, "a", "b") == root / "a" / "b" and (root / "a" / "b").is_dir()


# ----------------------------------------------------------------------------- the report
def test_a_report_never_writes_through_planted_links(tmp_path, victim):
    vids, rep = tmp_path / "vids", tmp_path / "rep"
    _tiny_videos(vids, "plug", "twobytwo", [0, 1])
    rep.mkdir()
    (rep / f".{REPORT_FILE}.tmp").symlink_to(victim)  # the name the old writer used
    (rep / REPORT_FILE).symlink_to(victim)
    thumbs = rep / MEDIA_DIR / "00-plug-twobytwo"
    thumbs.mkdir(parents=True)
    (thumbs / "seed0.jpg").symlink_to(victim)
    (thumbs / "seed1.mp4").symlink_to(victim)
    page = write_report([_results()], rep, vids)
    assert _unchanged(victim)
    assert not page.is_symlink() and "<html" in page.read_text().lower()
    assert not (thumbs / "seed0.jpg").is_symlink() and (thumbs / "seed0.jpg").read_bytes()[:2] == b"\xff\xd8"  # a JPEG
    assert not (thumbs / "seed1.mp4").is_symlink()


def test_a_report_refuses_a_media_folder_that_is_a_link(tmp_path):
    vids, rep, elsewhere = tmp_path / "vids", tmp_path / "rep", tmp_path / "elsewhere"
    _tiny_videos(vids, "plug", "twobytwo", [0])
    rep.mkdir()
    elsewhere.mkdir()
    (rep / MEDIA_DIR).symlink_to(elsewhere)
    with pytest.raises(ConfigError, match="symbolic link"):
        write_report([_results()], rep, vids)
    assert not any(elsewhere.iterdir())


# ----------------------------------------------------------------------------- videos
def test_a_video_replaces_a_link_at_its_name_and_leaves_no_partial_file(tmp_path, victim):
    from simassembly.seeding import trial_rng
    from simassembly.sim.scene import build_trial_scene
    from simassembly.tasks import get_task

    task = get_task("cup")
    spec = VideoSpec(str(tmp_path / "vids"), width=64, height=48, fps=4.0, wrist=False)
    final = spec.path_for("cup", "oracle", 0)
    final.parent.mkdir()
    final.symlink_to(victim)
    v = TrialVideo(spec, "cup", "oracle", 0)
    path = v.finish(True, None, scene=build_trial_scene(task, task.test_seeds[0], trial_rng(0)))
    assert path == final and _unchanged(victim) and not final.is_symlink() and final.stat().st_size > 1000
    assert [p.name for p in final.parent.iterdir()] == [final.name]


@pytest.mark.parametrize("task, policy", [
    ("../../x", "oracle"), ("/etc/cron.d/x", "oracle"), ("bread", "remote://127.0.0.1:8765"), ("bread", "../../../tmp/p"),
    ("bread", "pkg.mod:Factory"), ("bread", "twobytwo:/abs/path/ck.pt"), ("bread", "a\x00b"), ("bread", "x" * 300),
])
def test_a_video_name_is_one_file_in_the_video_folder(tmp_path, task, policy):
    path = VideoSpec(str(tmp_path)).path_for(task, policy, 3)
    assert path.parent == tmp_path and path.name.endswith("_seed3.mp4") and len(path.name) < 255
    assert "/" not in path.name and "\x00" not in path.name and not path.name.startswith(".")


def test_the_sanitiser_keeps_plain_names_and_keeps_changed_names_apart():
    for plain in ("bread", "oracle", "twobytwo-dgcnn", "my_task.v2", "00-plug-twobytwo"):
        assert path_component(plain) == plain
    changed = [path_component(n) for n in ("remote://h:1", "remote://h_1", "remote_h_1", "a/b", "a:b", "..", ".", "")]
    assert len(set(changed)) == len(changed)  # two names never collide into one file
    assert all(c and c not in (".", "..") and "/" not in c and not c.startswith(".") for c in changed)


def test_run_writes_videos_of_a_served_policy_inside_the_video_folder(tmp_path):
    """The spec of a served policy (remote://HOST:PORT) is part of each video's name, and stays a name."""
    name = VideoSpec(str(tmp_path)).path_for("bread", "remote://127.0.0.1:9", 0).name
    assert name.startswith("bread_remote_127.0.0.1_9-") and name.endswith("_seed0.mp4")


# ----------------------------------------------------------------------------- the results file
@pytest.mark.parametrize("target", ["/dev/stdout", "/dev/stderr", "/proc/self/fd/1", "/dev/fd/1"])
def test_a_results_file_that_is_a_stream_is_refused(target, capsys):
    from simassembly.run import main as run_main

    assert run_main(["--task", "bread", "--trials", "1", "--out", target]) == 2
    assert "not a file" in capsys.readouterr().err


@pytest.mark.slow  # a process of its own, whose stdout is the file
def test_a_results_file_that_is_where_stdout_goes_is_refused(tmp_path):
    printed = tmp_path / "out.txt"
    printed.write_text("kept\n")
    with open(printed, "a") as stdout:
        proc = subprocess.run([sys.executable, "-m", "simassembly.run", "--task", "bread", "--trials", "1", "--out", str(printed)],
                              stdout=stdout, stderr=subprocess.PIPE, text=True, timeout=120,
                              env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)})
    assert proc.returncode == 2 and "stdout goes to" in proc.stderr, proc.stderr
    assert printed.read_text() == "kept\n"
