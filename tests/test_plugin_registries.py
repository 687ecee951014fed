"""Families, task files and sensor presets from outside the package, and ``--task PATH.toml``.

``tests/plugin_pkg`` is a distribution as a researcher would write one (a peg-in-hole family, its task file, a
depth-sensor preset). The fast tests make it "installed" with a hand-written dist-info on ``sys.path`` and the
package's source beside it; the slow one pip-installs it (offline) and runs its oracle through the CLI. Broken
plugins are dist-infos whose entry points name bad things: every one must be a ConfigError naming the entry point
and its distribution, never a traceback and never ignored.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from simassembly import plugins, run
from simassembly.errors import ConfigError, UnknownNameError
from simassembly.eval.checks import check_assembly
from simassembly.families import family_names, get_family
from simassembly.families import registry as family_registry
from simassembly.geometry import axis_angle_to_matrix, make_pose, rot_z
from simassembly.sim import sensor as sensor_mod
from simassembly.sim.sensor import get_sensor, noisy_sensor_names, sensor_names
from simassembly.tasks import get_task, known_task_names, task_names, tasks_dir

REPO = Path(__file__).resolve().parents[1]
PLUGIN_SRC = REPO / "tests" / "plugin_pkg"
PLUGIN_MODULES = ("simassembly_peg", "bad_plugin")
PEG_ENTRY_POINTS = ("[simassembly.families]\npeg = simassembly_peg.family:Peg\n"
                    "[simassembly.tasks]\npeg = simassembly_peg.tasks\n"
                    "[simassembly.sensors]\npeg_cam = simassembly_peg.sensor:PEG_CAM\n")
BAD_SOURCE = '''
from simassembly.sim.sensor import IDEAL, SensorPreset
from simassembly_peg.family import Peg

class Cup(Peg):
    name = "cup"

NOT_A_PRESET = object()
OTHER_NAME = SensorPreset("other", IDEAL, "the exact render", "none")
'''


def _forget() -> None:
    """Every trace of a plugin: its modules, the registries' entries and the entry points read."""
    for name in list(sys.modules):
        if name.split(".")[0] in PLUGIN_MODULES:
            del sys.modules[name]
    for name, fam in list(family_registry._FAMILIES.items()):
        if not type(fam).__module__.startswith("simassembly."):
            del family_registry._FAMILIES[name]
    for name in list(sensor_mod.PRESETS):
        if name not in sensor_mod._BUILTIN_PRESETS:
            del sensor_mod.PRESETS[name]
    import simassembly.tasks as tasks_mod

    tasks_mod._BY_PATH.clear()
    for key in [k for k in tasks_mod._LOADED if not k[0].startswith(str(tasks_dir().resolve()))]:
        del tasks_mod._LOADED[key]
    plugins.forget()


@pytest.fixture
def clean():
    _forget()
    yield
    _forget()


def _dist(site: Path, name: str, entry_points: str) -> None:
    info = site / f"{name.replace('-', '_')}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entry_points)


@pytest.fixture
def peg(clean, tmp_path, monkeypatch):
    """The peg plugin "installed": its metadata in a site folder, its package importable from its source."""
    site = tmp_path / "site"
    _dist(site, "simassembly-peg", PEG_ENTRY_POINTS)
    (site / "bad_plugin.py").write_text(BAD_SOURCE)
    monkeypatch.syspath_prepend(str(PLUGIN_SRC))
    monkeypatch.syspath_prepend(str(site))
    return site


def _broken(site: Path, entry_points: str) -> None:
    """A second distribution, simassembly-bad, with these entry points; read afresh."""
    _dist(site, "simassembly-bad", entry_points)
    plugins.forget()


# ----------------------------------------------------------------------------- a good plugin
def test_plugin_names_are_listed_without_importing_it(peg):
    assert "peg" in family_names() and "peg" in task_names() and "peg_cam" in sensor_names()
    assert sensor_names()[: len(sensor_mod._BUILTIN_PRESETS)] == tuple(sensor_mod._BUILTIN_PRESETS)  # built-ins first
    assert not any(m.startswith("simassembly_peg.family") or m == "simassembly_peg.sensor" for m in sys.modules)


def test_plugin_family_task_and_sensor_load_and_validate(peg):
    task = get_task("peg")
    fam = get_family("peg")
    assert task.family == "peg" and type(fam).__module__ == "simassembly_peg.family" and get_family("peg") is fam
    assert task.path.parent.name == "tasks" and len(task.sha256) == 64
    pair = task.make_pair(task.test_seeds[0])
    assert isinstance(pair.features, fam.Features)
    model = get_sensor("peg_cam")
    assert not model.is_ideal and "peg_cam" in noisy_sensor_names() and get_sensor("peg_cam", 0.0).is_ideal
    with pytest.raises(UnknownNameError, match="peg_cam"):
        get_sensor("d999")
    with pytest.raises(UnknownNameError, match="'teapot'.*peg"):
        get_family("teapot")


def _world_b() -> np.ndarray:
    return make_pose(rot_z(0.4), [0.55, -0.2, 0.0])


def test_plugin_check_passes_assembled_and_fails_wrong_poses(peg):
    task = get_task("peg")
    pair = task.make_pair(task.test_seeds[0])
    fam, crit, f = get_family("peg"), task.success.criteria, pair.features
    depth = f.hole_top_z - f.hole_floor_z
    assert fam.check(np.eye(4), pair, crit) is None
    Tb = _world_b()
    assert check_assembly(Tb, Tb, pair, task).success
    # within the generic 10 mm pose tolerance, so only the family's predicate can fail them
    lifted = make_pose(translation=[0.0, 0.0, 0.3 * depth])
    beside = make_pose(translation=[f.hole_half_x - f.peg_bottom_corners[-1][0] + 0.001, 0.0, 0.0])  # a corner 1 mm out
    for T in (lifted, beside):
        assert 0.3 * depth < 0.010
        why = fam.check(T, pair, crit)
        assert why is not None and why.startswith("peg_not_in_hole"), why
        assert check_assembly(Tb @ T, Tb, pair, task).failure is not None
    on_top = make_pose(translation=[0.0, 0.0, depth])  # resting on the block's top
    assert not check_assembly(Tb @ on_top, Tb, pair, task).success
    R = axis_angle_to_matrix([1, 0, 0], math.radians(15))
    c = pair.a.mesh.bounds.mean(0)
    assert not check_assembly(Tb @ make_pose(R, c - R @ c), Tb, pair, task).success
    T_support = make_pose(rot_z(0.3), [0.45, 0.2, 0.0])
    assert not check_assembly(T_support @ pair.rest_poses[0].T_support_a, Tb, pair, task).success


def test_a_plugin_task_file_by_path_is_the_registered_task(peg):
    spec = get_task("peg")
    assert get_task(str(spec.path)) is spec


# ----------------------------------------------------------------------------- broken plugins
@pytest.mark.parametrize(("entry_points", "lookup", "expected"), [
    ("[simassembly.families]\nwidget = nosuch_widget_module:Widget\n", lambda: get_family("widget"),
     r"family 'widget': entry point 'widget = nosuch_widget_module:Widget' \(simassembly.families\) of distribution "
     r"simassembly-bad does not load: ModuleNotFoundError"),
    ("[simassembly.families]\ncup = bad_plugin:Cup\n", lambda: get_family("cup"),
     r"family 'cup': entry point 'cup = bad_plugin:Cup'.*simassembly-bad takes the name of the built-in family of "
     r"simassembly.families.cup"),
    ("[simassembly.families]\nwidget = bad_plugin:NOT_A_PRESET\n", lambda: get_family("widget"),
     "simassembly-bad names a object, not a simassembly.families.Family subclass"),
    ("[simassembly.families]\nwidget = bad_plugin:Cup\n", lambda: get_family("widget"),
     "simassembly-bad names Cup, whose name is 'cup': the entry point's name must be the family's"),
    ("[simassembly.families]\npeg = simassembly_peg.family:Peg\n", lambda: get_family("peg"),
     "family 'peg': 2 installed plugins define it: .*of distribution simassembly-(peg|bad); .*of distribution simassembly-(peg|bad);"),
    ("[simassembly.sensors]\ncam = nosuch_cam_module:CAM\n", lambda: get_sensor("cam"),
     r"sensor preset 'cam': entry point 'cam = nosuch_cam_module:CAM'.*simassembly-bad does not load"),
    ("[simassembly.sensors]\nideal = bad_plugin:OTHER_NAME\n", lambda: get_sensor("ideal"),
     "sensor preset 'ideal': .*simassembly-bad takes the name of a built-in preset"),
    ("[simassembly.sensors]\ncam = bad_plugin:NOT_A_PRESET\n", lambda: get_sensor("cam"),
     "simassembly-bad names a object, not a simassembly.sim.sensor.SensorPreset"),
    ("[simassembly.sensors]\ncam = bad_plugin:OTHER_NAME\n", lambda: noisy_sensor_names(),
     "simassembly-bad names the preset 'other': the entry point's name must be the preset's"),
    ("[simassembly.tasks]\nwidget = nosuch_tasks_package\n", lambda: task_names(),
     r"task folder 'widget': entry point 'widget = nosuch_tasks_package'.*simassembly-bad does not load"),
    ("[simassembly.tasks]\nwidget = bad_plugin\n", lambda: get_task("cup"),
     "simassembly-bad names a module, not a package"),
    ("[simassembly.tasks]\nwidget = simassembly_peg\n", lambda: task_names(),
     "names the package simassembly_peg, whose folder .* holds no \\*.toml task file"),
])
def test_a_broken_plugin_is_a_config_error_naming_it(peg, entry_points, lookup, expected):
    _broken(peg, entry_points)
    with pytest.raises(ConfigError, match=expected):
        lookup()
    with pytest.raises(ConfigError, match=expected):  # every lookup, not only the first: never silently dropped
        lookup()


def test_a_plugin_task_that_takes_a_built_in_name_names_both_files(peg):
    pkg = peg / "bad_tasks"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    shutil.copy(tasks_dir() / "cup.toml", pkg / "cup.toml")
    _broken(peg, "[simassembly.tasks]\nwidget = bad_tasks\n")
    with pytest.raises(ConfigError, match=r"task 'cup' is defined twice: .*cup.toml \(the tasks folder .*\) and "
                                          r".*bad_tasks/cup.toml \(entry point 'widget = bad_tasks'.*simassembly-bad\)"):
        task_names()
    sys.modules.pop("bad_tasks", None)


def test_the_cli_names_a_broken_plugin_and_exits_2(peg, capsys):
    _broken(peg, "[simassembly.sensors]\ncam = nosuch_cam_module:CAM\n")
    assert run.main(["--task", "cup", "--policy", "oracle", "--trials", "1", "--sensor", "cam"]) == 2
    err = capsys.readouterr().err
    assert "error: sensor preset 'cam': entry point 'cam = nosuch_cam_module:CAM'" in err and "Traceback" not in err


# ----------------------------------------------------------------------------- --task PATH.toml
def _task_file(folder: Path, name: str, edit=lambda t: t) -> Path:
    text = (tasks_dir() / "cup.toml").read_text().replace('name = "cup"', f'name = "{name}"')
    p = folder / f"{name}.toml"
    p.write_text(edit(text))
    return p


def test_a_task_file_anywhere_is_loaded_by_its_stem(clean, tmp_path):
    p = _task_file(tmp_path, "mycup")
    spec = get_task(str(p))
    assert spec.name == "mycup" and spec.path == p and spec.sha256 == hashlib.sha256(p.read_bytes()).hexdigest()
    assert get_task("mycup") is spec and get_task(str(p)) is spec and "mycup" in known_task_names()
    assert "mycup" not in task_names()  # read by path, not registered
    assert get_task(str(tasks_dir() / "cup.toml")) is get_task("cup")  # a registered task's own file is that task


@pytest.mark.parametrize(("setup", "expected"), [
    (lambda d: d / "nowhere.toml", r"task file '.*nowhere.toml': no such file"),
    (lambda d: (d / "folder.toml").mkdir() or d / "folder.toml", r"task file '.*folder.toml': is not a file"),
    (lambda d: _task_file(d, "broken", lambda t: t.replace("max_rotation_deg = 10.0", "max_rotation_deg = -1")),
     r".*broken.toml: success.max_rotation_deg = -1"),
    (lambda d: _task_file(d, "named", lambda t: t.replace('name = "named"', 'name = "other"')),
     r".*named.toml: name = 'other' does not match the file name 'named'"),
    (lambda d: _task_file(d, "cup"), r"task file '.*cup.toml': its name 'cup' \(the file's stem\) is already the task of"),
])
def test_a_bad_task_file_is_named(clean, tmp_path, setup, expected):
    with pytest.raises(ConfigError, match=expected):
        get_task(str(setup(tmp_path)))


def test_the_cli_exits_2_naming_a_bad_task_file(clean, tmp_path, capsys):
    bad = tmp_path / "nowhere.toml"
    assert run.main(["--task", str(bad), "--policy", "oracle", "--trials", "1", "--sensor", "ideal"]) == 2
    assert f"error: task file '{bad}': no such file" in capsys.readouterr().err


def test_sweep_keys_a_task_file_by_its_name(clean, tmp_path):
    from simassembly import sweep

    p = _task_file(tmp_path, "mycup")
    cfg, _ = sweep.parse_args(["--task", str(p), "--pose-noise", "0,5", "--trials", "1", "--out", str(tmp_path / "out")])
    assert cfg.tasks == ("mycup",)


# ----------------------------------------------------------------------------- the distribution, installed
@pytest.mark.slow
def test_installed_plugin_oracle_runs_10_of_10(tmp_path):
    src, target = tmp_path / "src", tmp_path / "site"
    shutil.copytree(PLUGIN_SRC, src, ignore=shutil.ignore_patterns("__pycache__", "build", "*.egg-info"))  # builds in its tree
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index",
                          "--target", str(target), str(src)], capture_output=True, text=True, timeout=300)
    assert pip.returncode == 0, pip.stdout + pip.stderr
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), str(REPO), os.environ.get("PYTHONPATH", "")])}
    out = tmp_path / "peg.json"
    cmd = [sys.executable, "-m", "simassembly.run", "--task", "peg", "--policy", "oracle", "--trials", "10", "--sensor",
           "peg_cam", "--json", str(out)]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    summary = json.loads(out.read_text())
    assert summary["task"] == "peg" and summary["config"]["sensor"] == "peg_cam"
    assert (summary["successes"], summary["n_trials"]) == (10, 10), proc.stdout
    # the installed task file by path is the same task: same name, same digest, so --resume takes the results
    path = target / "simassembly_peg" / "tasks" / "peg.toml"
    resumed = subprocess.run([*cmd[:4], str(path), *cmd[5:], "--resume"], cwd=REPO, env=env, capture_output=True, text=True,
                             timeout=600)
    assert resumed.returncode == 0 and "10 of 10 trials done, 0 to run" in resumed.stderr, resumed.stderr[-3000:]
