"""Output paths: files, folders and locks are checked before any work, and the front ends exit 2 on a bad one."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from simassembly.errors import ConfigError
from simassembly.outputs import PROBE_PREFIX, ResultsLock, check_output_dir, check_output_file

# procfs refuses new files even to root, where a chmod'ed folder would not (the probe must catch both)
UNWRITABLE = Path("/proc/self")
needs_procfs = pytest.mark.skipif(not UNWRITABLE.is_dir(), reason="needs Linux procfs")


def _leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(PROBE_PREFIX)]


# ------------------------------------------------------------------ check_output_file
def test_file_absent_or_regular_is_accepted_and_nothing_is_left(tmp_path):
    assert check_output_file(tmp_path / "r.json", "--json") == tmp_path / "r.json"
    assert check_output_file(tmp_path / "new" / "deeper" / "r.json", "--json") == tmp_path / "new" / "deeper" / "r.json"
    f = tmp_path / "old.json"
    f.write_text("{}")
    assert check_output_file(f, "--json") == f and f.read_text() == "{}"  # checked, not touched
    assert not (tmp_path / "new").exists() and not _leftovers(tmp_path)


def test_a_symlink_is_resolved_to_its_target(tmp_path):
    target = tmp_path / "real" / "r.json"
    target.parent.mkdir()
    target.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert check_output_file(link, "--json") == target  # the caller writes through the link
    dangling = tmp_path / "dangling.json"
    dangling.symlink_to(tmp_path / "real" / "later.json")
    assert check_output_file(dangling, "--json") == tmp_path / "real" / "later.json"
    (tmp_path / "dirlink").symlink_to(tmp_path / "real")
    with pytest.raises(ConfigError, match=r"--json .*dirlink.*-> .*real\): is a folder"):
        check_output_file(tmp_path / "dirlink", "--json")


@pytest.mark.parametrize("kind", ["folder", "fifo", "socket", "device"])
def test_non_regular_files_are_refused(tmp_path, kind):
    p = tmp_path / "out"
    if kind == "folder":
        p.mkdir()
        words = "is a folder"
    elif kind == "fifo":
        os.mkfifo(p)
        words = "is a FIFO"
    elif kind == "socket":
        s = socket.socket(socket.AF_UNIX)
        s.bind(str(p))
        s.close()
        words = "is a socket"
    else:
        p = Path("/dev/null")
        words = "is a character device"
    with pytest.raises(ConfigError, match=f"--json {p}: {words}"):
        check_output_file(p, "--json")


def test_a_file_under_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match=r"f is a regular file, not a folder"):
        check_output_file(tmp_path / "f" / "r.json", "--json")


@needs_procfs
def test_an_unwritable_folder_is_refused_by_probing():
    with pytest.raises(ConfigError, match="cannot write in the folder"):
        check_output_file(UNWRITABLE / "r.json", "--json")
    with pytest.raises(ConfigError, match="cannot write in the folder"):
        check_output_dir(UNWRITABLE / "new", "--out")


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores permission bits (the procfs test covers root)")
def test_a_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(ConfigError, match="cannot write in the folder"):
            check_output_file(ro / "r.json", "--json")
    finally:
        ro.chmod(0o755)


# ------------------------------------------------------------------ check_output_dir
def test_dir_rules(tmp_path):
    assert check_output_dir(tmp_path / "absent", "--out") == tmp_path / "absent"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert check_output_dir(empty, "--out") == empty
    full = tmp_path / "full"
    full.mkdir()
    (full / "scene.xml").write_text("<mujoco/>")
    with pytest.raises(ConfigError, match=r"--out .*full: the folder is not empty \(1 entries: scene.xml\); pass --fresh"):
        check_output_dir(full, "--out")
    assert check_output_dir(full, "--out", force=True) == full
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="is a regular file, not a folder"):
        check_output_dir(tmp_path / "file", "--out", force=True)
    (tmp_path / "link").symlink_to(full)
    assert check_output_dir(tmp_path / "link", "--out", force=True) == full
    assert not _leftovers(tmp_path) and not _leftovers(full)


# ------------------------------------------------------------------ ResultsLock
def test_a_second_writer_is_refused_and_the_lock_is_released(tmp_path):
    results = tmp_path / "r.json"
    with ResultsLock(results) as lock:
        assert lock.lock_path == Path(f"{results}.lock") and lock.lock_path.exists()
        with pytest.raises(ConfigError, match=r"r\.json: another run is writing this results file"):
            ResultsLock(results).acquire()
        link = tmp_path / "alias.json"
        link.symlink_to(results)
        with pytest.raises(ConfigError, match="another run"):  # another name for the same file
            ResultsLock(link).acquire()
    assert not Path(f"{results}.lock").exists()
    with ResultsLock(results):  # free again
        pass


def test_the_lock_dies_with_a_crashed_process(tmp_path):
    results = tmp_path / "r.json"
    code = ("import fcntl, os, sys, time; fd = os.open(sys.argv[1] + '.lock', os.O_RDWR | os.O_CREAT); "
            "fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB); print('locked', flush=True); time.sleep(60)")
    holder = subprocess.Popen([sys.executable, "-c", code, str(results)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(ConfigError, match="another run"):
            ResultsLock(results).acquire()
    finally:
        holder.kill()  # a crash: no cleanup runs, the stale lock file stays
        holder.wait()
    assert Path(f"{results}.lock").exists()
    deadline = time.monotonic() + 5
    while True:
        try:
            with ResultsLock(results):
                break
        except ConfigError:
            assert time.monotonic() < deadline, "the lock outlived its process"
            time.sleep(0.05)


# ------------------------------------------------------------------ the front ends
def test_scene_export_refuses_bad_output_and_seed(tmp_path, capsys, monkeypatch):
    import simassembly.scene as sc
    import simassembly.sim.scene

    monkeypatch.setattr(simassembly.sim.scene, "build_trial_scene", lambda *a: pytest.fail("built a scene for a bad --out/--seed"))
    (tmp_path / "file").write_text("x")
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("keep me")
    cases = [(["--out", str(tmp_path / "file")], "is a regular file, not a folder"),
             (["--out", str(tmp_path / "new"), "--seed", "-1"], "--seed -1: must be an integer >= 0"),
             (["--out", str(full)], "pass --fresh")]
    for flags, words in cases:
        assert sc.main(["--task", "bread", *flags]) == 2
        assert words in capsys.readouterr().err
    assert (full / "notes.txt").read_text() == "keep me" and not (tmp_path / "new").exists()
    # one task per scene: a list is refused, naming it
    with pytest.raises(SystemExit) as exc:
        sc.main(["--task", "bread,cup", "--out", str(tmp_path / "new")])
    assert exc.value.code == 2 and "--task 'bread,cup': takes one task" in capsys.readouterr().err


def test_scene_force_is_an_old_spelling_of_fresh(tmp_path, capsys, monkeypatch):
    import simassembly.scene as sc

    class Stop(Exception):
        pass

    seen = []

    def stop(out, fresh):
        seen.append(fresh)
        raise Stop

    monkeypatch.setattr(sc, "check_export_dir", stop)
    for flag in ("--fresh", "--force"):
        with pytest.raises(Stop):
            sc.main(["--task", "bread", "--out", str(tmp_path), flag])
    assert seen == [True, True] and "--force is an old spelling of --fresh" in capsys.readouterr().err


@needs_procfs
def test_dataset_refuses_an_unwritable_out_before_any_shape(tmp_path, capsys, monkeypatch):
    import simassembly.dataset as ds

    monkeypatch.setattr(ds, "build_dataset", lambda *a, **k: pytest.fail("generated shapes for an unwritable --out"))
    for flags, words in [(["--out", str(UNWRITABLE / "data")], "cannot write in the folder"),
                         (["--out", str(tmp_path), "--split", "tset"], "unknown split 'tset'"),
                         (["--out", str(tmp_path), "--seed", "-3"], "--seed -3"),
                         (["--out", str(tmp_path), "--shapes", "100000"], "has only")]:
        assert ds.main(["--task", "bread", *flags]) == 2
        assert words in capsys.readouterr().err
    (tmp_path / "bread_train.npz").mkdir()  # the dataset's own file name taken by a folder
    assert ds.main(["--task", "bread", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
