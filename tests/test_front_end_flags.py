"""The front ends' shared flags: --task lists (repeatable, comma-separated), --out, --fresh, --backend; old spellings
still work and warn; a bad value exits 2 naming it (and the valid choices) before any work."""

from __future__ import annotations

import pytest


class Stop(Exception):
    """Raised by a stand-in for the first piece of real work: parsing and checking are done by then."""


def _stop(*a, **k):
    raise Stop


def test_soak_task_lists_and_old_spellings(tmp_path, capsys, monkeypatch):
    import simassembly.bench_soak as bs

    seen = {}

    class Pool:
        def __init__(self, n):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def run(self, jobs, record):
            seen["tasks"] = [j.task.name for j in jobs][:3]
            raise Stop

    monkeypatch.setattr(bs, "LocalPool", Pool)
    with pytest.raises(Stop):
        bs.main(["--trials", "103", "--task", "bread,cup", "--task", "plug", "--out", str(tmp_path / "s.csv")])
    assert seen["tasks"] == ["bread", "cup", "plug"]
    with pytest.raises(Stop):
        bs.main(["--trials", "103", "--tasks", "cup", "--csv", str(tmp_path / "s.csv")])
    err = capsys.readouterr().err
    assert seen["tasks"] == ["cup", "cup", "cup"]
    assert "--tasks is an old spelling of --task" in err and "--csv is an old spelling of --out" in err
    assert bs.main(["--task", "bread,nosuchtask"]) == 2
    err = capsys.readouterr().err
    assert "'nosuchtask'" in err and "valid choices" in err and "bread" in err
    assert bs.main(["--task", "bread", "--out", str(tmp_path)]) == 2  # a folder, not a file: before any trial
    assert f"--out {tmp_path}" in capsys.readouterr().err


def test_scan_accuracy_task_lists(capsys, monkeypatch):
    import simassembly.bench_scan_accuracy as bsa

    names = []
    real = bsa.get_task
    monkeypatch.setattr(bsa, "get_task", lambda t: names.append(t) or real(t))
    monkeypatch.setattr(bsa, "check_gl_env", _stop)
    with pytest.raises(Stop):
        bsa.main(["--task", "bread,cup", "--task", "plug"])
    assert names == ["bread", "cup", "plug"]
    assert bsa.main(["--task", "nosuchtask"]) == 2
    assert "'nosuchtask'" in capsys.readouterr().err


def test_pool_backend_flags_and_the_old_ray_switch(capsys, monkeypatch):
    import simassembly.bench_pool as bp

    seen = []
    monkeypatch.setattr(bp, "check_backend", lambda *a: seen.append(a) or _stop())
    with pytest.raises(Stop):
        bp.main(["--backend", "ray", "--address", "auto"])
    with pytest.raises(Stop):
        bp.main(["--ray", "--workers", "3"])
    assert seen == [("ray", 2, "auto"), ("ray", 3, None)]
    assert "--ray is an old spelling of --backend ray" in capsys.readouterr().err
    monkeypatch.undo()
    assert bp.main(["--backend", "nope"]) == 2
    err = capsys.readouterr().err
    assert "'nope'" in err and "local, ray" in err


@pytest.mark.parametrize("module, extra", [("dataset", []), ("bench_pose", []), ("bench_trial", []), ("bench_pool", []),
                                           ("scene", ["--out", "unused"])])
def test_one_task_commands_refuse_a_list(module, extra, capsys):
    import importlib

    main = importlib.import_module(f"simassembly.{module}").main
    with pytest.raises(SystemExit) as exc:
        main(["--task", "bread,cup", *extra])
    assert exc.value.code == 2 and "--task 'bread,cup': takes one task" in capsys.readouterr().err


def test_trial_benchmark_names_a_bad_task_or_count(capsys):
    from simassembly.bench_trial import main

    assert main(["--task", "nosuchtask"]) == 2
    err = capsys.readouterr().err
    assert "'nosuchtask'" in err and "valid choices" in err
    assert main(["--trials", "0"]) == 2 and "--trials 0" in capsys.readouterr().err


def test_every_flag_of_every_command_has_help(monkeypatch):
    """``--help`` says what each flag does: each command's parser is built and read, without running it."""
    import argparse
    import importlib

    from simassembly.__main__ import COMMANDS

    class Built(Exception):
        pass

    missing = []

    def read(parser: argparse.ArgumentParser, args=None, namespace=None):
        parsers = [parser] + [p for a in parser._actions if isinstance(a, argparse._SubParsersAction) for p in a.choices.values()]
        missing.extend((p.prog, a.option_strings) for p in parsers for a in p._actions if a.option_strings and a.help is None)
        raise Built

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", read)
    for module, _ in COMMANDS.values():
        with pytest.raises(Built):
            importlib.import_module(f"simassembly.{module}").main(["--help"])
    assert missing == []
