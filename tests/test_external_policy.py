"""Policies from outside the package (docs/guides/own_policy.md, "Adding a policy").

The template in ``examples/template_policy`` is evaluated the way a researcher's package would be:
by module path (the folder on ``sys.path``) and by entry point (a distribution's metadata on
``sys.path``, made here without installing anything). Broken policies must get errors that name
what is wrong, before any trial runs, and a policy that returns a bad pose must end its trial as
``policy_error``.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from simassembly import run
from simassembly.errors import ConfigError, PolicyError
from simassembly.eval.trial import run_trial
from simassembly.geometry import invert_pose
from simassembly.policies import Policy, PosePrediction, make_policy, plugin_names
from simassembly.tasks import get_task

REPO = Path(__file__).resolve().parents[1]
TEMPLATE_DIR = REPO / "examples" / "template_policy"
TEMPLATE_PACKAGE = "simassembly_template_policy"
TEMPLATE_SPEC = f"{TEMPLATE_PACKAGE}:make_policy"
TEMPLATE_PLUGIN = "template-centroid"
HELPERS = "ext_policy_helpers"  # bad factories, written to a temporary folder (tests/ is not a package)

HELPERS_SOURCE = textwrap.dedent('''
    import numpy as np
    from simassembly.policies import Policy, PosePrediction


    class NotAPolicy:
        pass


    def not_a_policy(task=None):
        return NotAPolicy()


    def raising_factory(task=None):
        raise RuntimeError("weights file model.pt is missing")


    class ClaimsTruth(Policy):
        name = "claims-truth"
        uses_ground_truth = True

        def predict(self, cloud_a, cloud_b):
            return PosePrediction(np.eye(4), np.eye(4))


    def claims_truth(task=None):
        return ClaimsTruth()
''')

OUTSIDE_MODULES = (TEMPLATE_PACKAGE, HELPERS)


def _forget_outside_modules() -> None:
    for name in list(sys.modules):
        if name.split(".")[0] in OUTSIDE_MODULES:
            del sys.modules[name]


@pytest.fixture
def helpers_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "helpers"
    folder.mkdir()
    (folder / f"{HELPERS}.py").write_text(HELPERS_SOURCE)
    return folder


@pytest.fixture
def site_dir(tmp_path: Path) -> Path:
    """A folder holding the metadata of a fake installed distribution that declares policy entry points."""
    folder = tmp_path / "site"
    info = folder / "simassembly_template_policy-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: simassembly-template-policy\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[simassembly.policies]\n"
        f"{TEMPLATE_PLUGIN} = {TEMPLATE_SPEC}\n"
        "ext-broken-import = nosuch_plugin_module:make_policy\n"
        f"ext-claims-truth = {HELPERS}:claims_truth\n")
    return folder


@pytest.fixture
def outside(monkeypatch: pytest.MonkeyPatch, helpers_dir: Path):
    """The template package and the bad-factory helpers importable by module path; forgotten afterwards."""
    _forget_outside_modules()
    monkeypatch.syspath_prepend(str(TEMPLATE_DIR))
    monkeypatch.syspath_prepend(str(helpers_dir))
    yield
    _forget_outside_modules()


@pytest.fixture
def installed(outside, monkeypatch: pytest.MonkeyPatch, site_dir: Path):
    """As :func:`outside`, plus the fake distribution's entry points."""
    monkeypatch.syspath_prepend(str(site_dir))
    return site_dir


def _assert_named_outcome(success: bool, failure: str | None) -> None:
    if success:
        assert failure is None
    else:
        assert failure is not None and re.fullmatch(r"[a-z][a-z_]*", failure), failure
        assert failure not in ("internal_error", "policy_error"), failure


def _random_rigid(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    T = np.eye(4)
    T[:3, :3] = q * np.sign(np.linalg.det(q))
    T[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    return T


def _box_cloud(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """A skewed box of distinct extents, so its principal axes and their signs are well defined."""
    pts = rng.uniform(0.0, 1.0, size=(n, 3)) ** np.array([2.0, 3.0, 1.0]) * np.array([0.12, 0.06, 0.02])
    return pts + np.array([0.4, 0.1, 0.05])


# ----------------------------------------------------------------------------- the template itself
def test_template_predicts_rigid_poses_that_move_with_the_cloud(outside):
    policy = make_policy(TEMPLATE_SPEC, task="bread", options={"max_points": "1000"})  # no thinning: exact
    rng = np.random.default_rng(0)
    cloud_a, cloud_b = _box_cloud(rng), _box_cloud(rng) + np.array([0.1, -0.3, 0.0])
    pred = policy.predict(cloud_a, cloud_b)
    assert isinstance(pred, PosePrediction)
    assert np.allclose(pred.T_world_a[:3, 3], cloud_a.mean(axis=0))
    # the estimate is equivariant: the same object moved by T is estimated moved by T
    T = _random_rigid(rng)
    moved = (cloud_a @ T[:3, :3].T) + T[:3, 3]
    again = policy.predict(moved, cloud_b)
    assert np.allclose(again.T_world_a, T @ pred.T_world_a, atol=1e-9)
    assert np.allclose(again.m_a, pred.m_a @ invert_pose(T), atol=1e-9)


def test_template_is_repeatable_per_trial_seed(outside):
    rng = np.random.default_rng(1)
    cloud_a, cloud_b = _box_cloud(rng, 1024), _box_cloud(rng, 1024)
    policy = make_policy(TEMPLATE_SPEC, options={"max_points": "64", "seed": "7"})
    policy.reseed(3)
    first = policy.predict(cloud_a, cloud_b)
    policy.reseed(4)
    other = policy.predict(cloud_a, cloud_b)
    policy.reseed(3)
    repeat = policy.predict(cloud_a, cloud_b)
    assert np.array_equal(first.m_a, repeat.m_a) and np.array_equal(first.m_b, repeat.m_b)
    assert not np.array_equal(first.m_a, other.m_a)  # 64 of 1024 points: another seed thins differently
    assert policy.fingerprint and "seed=7" in policy.fingerprint and "max_points=64" in policy.fingerprint


@pytest.mark.parametrize(("key", "value"), [("seed", "-1"), ("seed", "abc"), ("max_points", "2"), ("max_points", "1.5")])
def test_template_rejects_a_bad_option_value_naming_it(outside, key, value):
    with pytest.raises(ConfigError, match=rf"{key}='{re.escape(value)}'.*integer"):
        make_policy(TEMPLATE_SPEC, task="bread", options={key: value})


def test_template_rejects_a_cloud_too_small_for_axes(outside):
    policy = make_policy(TEMPLATE_SPEC)
    with pytest.raises(PolicyError, match=r"cloud A has shape \(2, 3\)"):
        policy.predict(np.zeros((2, 3)), _box_cloud(np.random.default_rng(2)))


# ----------------------------------------------------------------------------- by module path
def test_module_path_builds_the_template(outside):
    policy = make_policy(TEMPLATE_SPEC, task="bread")
    assert isinstance(policy, Policy)
    assert policy.name == TEMPLATE_PLUGIN and not policy.uses_ground_truth
    assert type(policy.inner).__module__ == TEMPLATE_PACKAGE
    assert policy.task == "bread"


@pytest.mark.slow
def test_module_path_template_runs_a_robot_trial_to_a_named_outcome(outside):
    r = run_trial(get_task("bread"), make_policy(TEMPLATE_SPEC, task="bread"), seed=0)
    _assert_named_outcome(r.success, r.failure)
    assert math.isfinite(r.pred_err_a_mm) and math.isfinite(r.pred_err_b_mm)  # it predicted, and was measured


# ----------------------------------------------------------------------------- by entry point
def test_entry_point_is_listed_and_builds_the_template(installed):
    assert TEMPLATE_PLUGIN in plugin_names()
    policy = make_policy(TEMPLATE_PLUGIN, task="bread", options={"seed": "2"})
    assert isinstance(policy, Policy) and type(policy.inner).__module__ == TEMPLATE_PACKAGE
    assert policy.seed == 2


def test_unknown_name_lists_the_installed_plugins(installed):
    with pytest.raises(ConfigError, match=TEMPLATE_PLUGIN) as err:
        make_policy("template-centroidd")
    assert "template-centroidd" in str(err.value)


@pytest.mark.slow
def test_entry_point_template_through_the_cli(installed, tmp_path):
    out = tmp_path / "out.json"
    path = os.pathsep.join([str(installed), str(TEMPLATE_DIR), *filter(None, [os.environ.get("PYTHONPATH")])])
    proc = subprocess.run(
        [sys.executable, "-m", "simassembly.run", "--task", "bread", "--trials", "1", "--policy", TEMPLATE_PLUGIN,
         "--json", str(out)],
        cwd=tmp_path, env={**os.environ, "PYTHONPATH": path}, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads(out.read_text())
    assert results["policy"] == TEMPLATE_PLUGIN and len(results["trials"]) == 1
    trial = results["trials"][0]
    _assert_named_outcome(trial["success"], trial["failure"])


# ----------------------------------------------------------------------------- bad policies, named errors
@pytest.mark.parametrize(("spec", "options", "expected"), [
    ("nosuch.module:X", {}, [r"nosuch\.module", "cannot import"]),
    ("simassembly.geometry:missing_attr", {}, [r"simassembly\.geometry", "no attribute 'missing_attr'"]),
    (f"{HELPERS}:not_a_policy", {}, ["NotAPolicy", "not a simassembly.policies.Policy"]),
    (f"{HELPERS}:raising_factory", {}, [f"{HELPERS}:raising_factory", "RuntimeError", "model.pt is missing"]),
    (TEMPLATE_SPEC, {"bogus": "1"}, ["'bogus'", "seed, max_points"]),
    (f"{HELPERS}:claims_truth", {}, ["uses_ground_truth"]),
], ids=["no-module", "no-attribute", "not-a-policy", "factory-raises", "unknown-option", "claims-truth"])
def test_bad_module_path_policy_is_a_named_config_error(outside, spec, options, expected):
    with pytest.raises(ConfigError) as err:
        make_policy(spec, task="bread", options=options)
    for pattern in expected:
        assert re.search(pattern, str(err.value)), (pattern, str(err.value))


@pytest.mark.parametrize(("name", "expected"), [
    ("ext-broken-import", ["ext-broken-import", "does not load", "nosuch_plugin_module"]),
    ("ext-claims-truth", ["ext-claims-truth", "uses_ground_truth"]),
])
def test_bad_entry_point_is_a_named_config_error(installed, name, expected):
    assert name in plugin_names()
    with pytest.raises(ConfigError) as err:
        make_policy(name, task="bread")
    for pattern in expected:
        assert re.search(pattern, str(err.value)), (pattern, str(err.value))


def _run_cli(argv: list[str]) -> int:
    try:
        return run.main(argv)
    except SystemExit as exc:  # argparse's own errors
        return int(exc.code or 0)


@pytest.mark.parametrize(("policy_args", "expected"), [
    (["--policy", "nosuch.module:X"], [r"nosuch\.module"]),
    (["--policy", f"{HELPERS}:not_a_policy"], ["NotAPolicy"]),
    (["--policy", TEMPLATE_PLUGIN, "--policy-opt", "bogus=1"], ["'bogus'", "seed, max_points"]),
    (["--policy", "ext-broken-import"], ["does not load", "nosuch_plugin_module"]),
], ids=["no-module", "not-a-policy", "unknown-option", "broken-entry-point"])
def test_cli_refuses_a_bad_policy_with_exit_code_2(installed, tmp_path, capsys, policy_args, expected):
    out = tmp_path / "out.json"
    code = _run_cli(["--task", "bread", "--trials", "1", *policy_args, "--json", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    for pattern in expected:
        assert re.search(pattern, err), (pattern, err)
    assert not out.exists()  # refused before any trial


# ----------------------------------------------------------------------------- bad poses at run time
class _FixedPosePolicy(Policy):
    name = "fixed-pose"

    def __init__(self, m: np.ndarray):
        self.m = m

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        return PosePrediction(self.m, np.eye(4))


class _RaisingPolicy(Policy):
    name = "raising"

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray) -> PosePrediction:
        raise RuntimeError("the model ran out of memory")


class _BareArraysPolicy(Policy):
    name = "bare-arrays"

    def predict(self, cloud_a: np.ndarray, cloud_b: np.ndarray):
        return np.eye(4), np.eye(4)  # the matrices, but not wrapped in a PosePrediction


def _nan_pose() -> np.ndarray:
    m = np.eye(4)
    m[0, 3] = np.nan
    return m


def _shear_pose() -> np.ndarray:
    m = np.eye(4)
    m[0, 1] = 0.3
    return m


@pytest.mark.parametrize(("policy", "expected"), [
    (_FixedPosePolicy(_nan_pose()), "NaN"),
    (_FixedPosePolicy(_shear_pose()), "not a rigid transform"),
    (_RaisingPolicy(), "ran out of memory"),
    (_BareArraysPolicy(), "not a PosePrediction"),
], ids=["nan", "shear", "predict-raises", "bare-arrays"])
@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_bad_prediction_ends_the_trial_as_policy_error(policy, expected):
    r = run_trial(get_task("bread"), policy, seed=0)
    assert not r.success
    assert r.failure == "policy_error", (r.failure, r.detail)
    assert expected in r.detail
