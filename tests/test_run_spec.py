"""The run spec (eval/spec.py): one typed field reaches the flags, the worker job, the resume key and every cache
key; its checks name the flag; one default sensor across the CLI, run_trial, the gym envs and compare."""

from __future__ import annotations

import argparse
import dataclasses
import inspect

import pytest

from simassembly.errors import ConfigError
from simassembly.eval import batch as batch_mod
from simassembly.eval.batch import Batch, run_batches
from simassembly.eval.runner import LocalPool, TrialJob
from simassembly.eval.spec import RunSpec, add_spec_arguments, identity_fields, identity_sha256, option, run_identity, spec_argv, spec_from_args
from simassembly.eval.store import TrialStore
from simassembly.eval.trial import TrialResult
from simassembly.sim.sensor import DEFAULT_SENSOR
from simassembly.tasks import get_task


# ----------------------------------------------------------------------------- a new run option is one field
@dataclasses.dataclass(frozen=True)
class ToySpec(RunSpec):
    """The run spec with one more option, as a contributor would add it: a field and its help, nothing else."""

    grip_force_scale: float = option(1.0, "a toy option: factor on the gripper's force")


def _parse(argv: list[str], cls=ToySpec) -> RunSpec:
    p = argparse.ArgumentParser()
    add_spec_arguments(p, cls)
    return spec_from_args(p.parse_args(argv), cls, task="bread")


def test_a_new_field_reaches_the_cli_the_job_the_resume_key_and_the_cache_key(tmp_path):
    task = get_task("bread")
    plain, toy = _parse(["--policy", "oracle"]), _parse(["--policy", "oracle", "--grip-force-scale", "0.5"])
    assert toy.grip_force_scale == 0.5 and plain.grip_force_scale == 1.0  # the flag, built from the field
    assert "--grip-force-scale" in spec_argv(toy) and "--grip-force-scale" not in spec_argv(plain)
    assert "grip_force_scale" in identity_fields(ToySpec)
    # the worker's job carries the spec itself: the option travels to the trial with nothing else to wire
    assert TrialJob(task, toy, 3).spec.grip_force_scale == 0.5
    # one hash for every key: the run's resume key and compare's/the sweeps' cache keys all come from it
    key_plain, key_toy = (identity_sha256(run_identity(s, task, "fp")) for s in (plain, toy))
    assert key_plain != key_toy
    # the resume key: a results file of the toy option at 0.5 refuses a run at 1.0, and continues one at 0.5
    path = tmp_path / "r.json"
    with TrialStore.open(path, run_identity(toy, task, "fp")) as store:
        store.add({"seed": 0, "success": True})
        store.save()
    with pytest.raises(ConfigError, match="grip_force_scale: 0.5 in the file, 1.0 now"):
        TrialStore.open(path, run_identity(plain, task, "fp"))
    with TrialStore.open(path, run_identity(toy, task, "fp")) as again:
        assert len(again) == 1
    # a cache (on_mismatch="discard") recomputes for the other value instead
    with TrialStore.open(path, run_identity(plain, task, "fp"), on_mismatch="discard") as cache:
        assert len(cache) == 0


def test_the_seed_range_is_not_part_of_the_identity():
    task = get_task("bread")
    a, b = RunSpec(task="bread", policy="oracle", seed=0, trials=5), RunSpec(task="bread", policy="oracle", seed=7, trials=2)
    assert run_identity(a, task, None) == run_identity(b, task, None)
    assert run_identity(a, task, None) != run_identity(dataclasses.replace(a, split="train"), task, None)


def test_the_identity_names_the_task_file_the_sensor_and_the_pipeline_versions():
    ident = run_identity(RunSpec(task="plug", sensor="realistic"), get_task("plug"), "fp")
    assert ident["task_file_sha256"] == get_task("plug").sha256 and ident["policy_fingerprint"] == "fp"
    assert set(ident["versions"]) == {"perception", "planner", "control", "refinement"}
    assert ident["sensor_sha256"] != run_identity(RunSpec(task="plug", sensor="harsh"), get_task("plug"), "fp")["sensor_sha256"]
    # where the family promises no outline the refinement never acts: either setting shares the key
    cup = get_task("cup")
    assert run_identity(RunSpec(task="cup"), cup, None) == run_identity(RunSpec(task="cup", outline_refinement=False), cup, None)


def test_a_checkpoint_is_known_by_its_fingerprint_not_its_path():
    task = get_task("cup")
    here, there = (RunSpec(task="cup", policy_options=(f"checkpoint={p}",)) for p in ("a/cup.pt", "b/cup.pt"))
    assert run_identity(here, task, "sha-1") == run_identity(there, task, "sha-1")
    assert run_identity(here, task, None) != run_identity(there, task, None)  # no fingerprint: the path is all there is


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"trials": 0}, "--trials 0"), ({"seed": -1}, "--seed -1"), ({"split": "val"}, "'val'"),
    ({"sensor": "lidar"}, "'lidar'"), ({"sensor_noise_scale": float("nan")}, "--sensor-noise-scale nan"),
    ({"sensor_noise_scale": -1.0}, "--sensor-noise-scale -1.0"), ({"policy": "magic"}, "'magic'"),
    ({"policy_options": ("novalue",)}, "--policy-opt"), ({"trials": True}, "--trials True"),
    ({"outline_refinement": "yes"}, "--outline-refinement 'yes'"),
])
def test_a_bad_field_is_refused_when_the_spec_is_made_and_names_its_flag(kwargs, needle):
    with pytest.raises(ConfigError) as err:
        RunSpec(task="cup", **kwargs)
    assert needle in str(err.value)


def test_policy_options_are_sorted_pairs_from_either_form():
    assert RunSpec(task="cup", policy_options=("b=2", "a=1")).policy_options == (("a", "1"), ("b", "2"))
    assert RunSpec(task="cup", policy_options=(("b", "2"), ("a", "1"))).policy_options == (("a", "1"), ("b", "2"))


# ----------------------------------------------------------------------------- one default
def test_one_default_sensor_for_the_cli_the_library_the_gym_envs_and_compare():
    from simassembly import envs
    from simassembly.compare import parse as compare_parse
    from simassembly.eval.trial import predict, run_trial
    from simassembly.run import parse_args as run_parse

    assert RunSpec(task="cup").sensor == DEFAULT_SENSOR == "realistic"
    assert spec_from_args(run_parse(["--task", "cup"]), task="cup").sensor == DEFAULT_SENSOR
    compare_args = compare_parse(["--task", "cup", "--policies", "oracle"])
    assert spec_from_args(compare_args, task="cup").sensor == DEFAULT_SENSOR
    for fn in (run_trial, predict):  # None: the shared default, resolved where the scan happens
        assert inspect.signature(fn).parameters["sensor"].default is None
    for env in (envs.PoseAssemblyEnv, envs.JointAssemblyEnv):
        assert inspect.signature(env).parameters["sensor"].default == DEFAULT_SENSOR


def test_run_trial_scans_with_the_default_sensor_when_given_none(monkeypatch):
    """The library's default is the CLI's: run_trial with no sensor scans as ``run --sensor realistic``."""
    import numpy as np

    from simassembly.errors import PolicyError
    from simassembly.eval import trial
    from simassembly.sim.sensor import get_sensor

    seen = []

    def fake_scan(scene, cfg, rng=None):
        seen.append(cfg.sensor)
        return np.zeros((0, 3)), np.zeros((0, 3))

    monkeypatch.setattr("simassembly.sim.perception.scan_clouds", fake_scan)

    class Blind:
        name, uses_ground_truth, fingerprint = "blind", False, None

        def reseed(self, seed):
            pass

        def predict(self, cloud_a, cloud_b):
            raise PolicyError("sees nothing")

        def close(self):
            pass

    r = trial.run_trial(get_task("cup"), Blind(), 0)
    assert seen == [get_sensor(DEFAULT_SENSOR)] and r.failure == "policy_error"


# ----------------------------------------------------------------------------- the batch runner
def _fake_trial(job: TrialJob, policies, on_tick=None) -> TrialResult:
    return TrialResult(job.task.name, job.spec.policy, job.seed, 0, job.seed % 2 == 0, None if job.seed % 2 == 0 else "dropped",
                       f"scale {job.spec.sensor_noise_scale}", 0.0, 0.0)


def test_the_batch_runner_skips_what_the_store_holds_and_saves_after_each_trial(tmp_path, monkeypatch):
    from simassembly.eval import runner

    monkeypatch.setattr(runner, "run_job", _fake_trial)
    task, spec = get_task("bread"), RunSpec(task="bread", policy="oracle", trials=3)
    cells = [batch_mod.Cell(record={"scale": k}, spec={"sensor_noise_scale": k}) for k in (0.0, 2.0)]
    ident = run_identity(spec, task, None, vary=("sensor_noise_scale",))
    saves = []
    with TrialStore.open(tmp_path / "s.json", ident, axes=("scale",)) as store:
        store.add({"scale": 2.0, "seed": 1, "success": False})  # already there: not run again
        real_save = store.save
        monkeypatch.setattr(store, "save", lambda: (saves.append(len(store)), real_save())[1])
        with LocalPool(1) as pool:
            ran = run_batches([Batch(task, spec, store, cells)], pool)
    assert ran == 5 and saves == [2, 3, 4, 5, 6]  # one save per trial, each with one more record
    with TrialStore.open(tmp_path / "s.json", ident, axes=("scale",)) as again:
        assert [(r["scale"], r["seed"]) for r in again.records] == [(0.0, 0), (0.0, 1), (0.0, 2), (2.0, 0), (2.0, 1), (2.0, 2)]
        assert again.get(1, scale=2.0) == {"scale": 2.0, "seed": 1, "success": False}  # kept as it was
        assert again.get(2, scale=2.0)["detail"] == "scale 2.0"  # the cell's spec reached the trial


def test_an_interrupt_keeps_every_trial_that_finished(tmp_path, monkeypatch):
    from simassembly.eval import runner

    calls = []

    def second_one_interrupts(job, policies, on_tick=None):
        calls.append(job.seed)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return _fake_trial(job, policies)

    monkeypatch.setattr(runner, "run_job", second_one_interrupts)
    task, spec = get_task("bread"), RunSpec(task="bread", policy="oracle", trials=4)
    ident = run_identity(spec, task, None)
    with TrialStore.open(tmp_path / "r.json", ident) as store, LocalPool(1) as pool:
        with pytest.raises(KeyboardInterrupt):
            run_batches([Batch(task, spec, store)], pool)
    with TrialStore.open(tmp_path / "r.json", ident) as again:
        assert [r["seed"] for r in again.records] == [0]
