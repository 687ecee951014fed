"""The trial store (eval/store.py): one schema-versioned format, refusal of another identity, the migration from
schema 1, atomic saves and the lock."""

from __future__ import annotations

import json

import pytest

from simassembly.errors import ConfigError
from simassembly.eval.results import load_results, summarize
from simassembly.eval.spec import RunSpec, run_identity
from simassembly.eval.store import SCHEMA, SCHEMA_VERSION, TrialStore
from simassembly.eval.trial import failed_result
from simassembly.outputs import write_json_atomic
from simassembly.tasks import get_task

IDENT = {"identity_version": 2, "task": "cup", "policy": "oracle"}


def test_a_store_round_trips_in_one_versioned_format(tmp_path):
    path = tmp_path / "s.json"
    with TrialStore.open(path, IDENT, axes=("mm",)) as store:
        for mm, seed in ((5.0, 1), (0.0, 1), (5.0, 0)):
            store.add({"mm": mm, "seed": seed, "ok": seed == 0})
        store.extra = {"note": "kept"}
        store.save()
    raw = json.loads(path.read_text())
    assert raw["schema"] == SCHEMA and raw["schema_version"] == SCHEMA_VERSION and raw["identity"] == IDENT
    assert len(raw["identity_sha256"]) == 64 and raw["axes"] == ["mm"] and raw["note"] == "kept"
    assert [(t["mm"], t["seed"]) for t in raw["trials"]] == [(0.0, 1), (5.0, 0), (5.0, 1)]  # ordered by axes, then seed
    assert path.read_text().count("\n{") == 3  # one record a line: a committed store diffs line by line
    with TrialStore.open(path, IDENT, axes=("mm",)) as again:
        assert again.records == raw["trials"] and again.stored == {"note": "kept"}


@pytest.mark.parametrize(("text", "needle"), [
    ("{not json", "not readable JSON"),
    ("[1, 2]", "not a simassembly trial store"),
    ('{"schema": "other", "trials": []}', "schema 'other'"),
    ('{"schema": "simassembly.trials", "schema_version": 99, "identity": {}, "trials": []}', "schema version 99"),
    ('{"schema": "simassembly.trials", "schema_version": 2, "identity": [], "trials": []}', "'identity' is not an object"),
    ('{"key": {}, "trials": []}', "earlier simassembly"),  # schema 1 of a kind with no migration
    ('{"schema": "simassembly.trials", "schema_version": 2, "identity": {"identity_version": 2, "task": "cup", '
     '"policy": "oracle"}, "trials": [{"seed": -1}]}', "non-negative integer 'seed'"),
    ('{"schema": "simassembly.trials", "schema_version": 2, "identity": {"identity_version": 2, "task": "cup", '
     '"policy": "oracle"}, "trials": [{"seed": 1}, {"seed": 1}]}', "seed 1 appears twice"),
])
def test_a_bad_file_is_refused_with_its_reason_and_left_as_it_is(tmp_path, text, needle):
    path = tmp_path / "s.json"
    path.write_text(text)
    with pytest.raises(ConfigError, match="s.json") as err:
        TrialStore.open(path, IDENT)
    assert needle in str(err.value) and path.read_text() == text


def test_another_identity_is_refused_naming_each_key_or_discarded_by_a_cache(tmp_path):
    path = tmp_path / "s.json"
    with TrialStore.open(path, IDENT) as store:
        store.add({"seed": 0})
        store.save()
    other = {**IDENT, "policy": "twobytwo", "sensor": "harsh"}
    with pytest.raises(ConfigError, match="policy: 'oracle' in the file, 'twobytwo' now; sensor: None in the file, 'harsh' now"):
        TrialStore.open(path, other)
    with TrialStore.open(path, other, on_mismatch="discard") as cache:
        assert len(cache) == 0
    with TrialStore.open(path, IDENT, fresh=True) as fresh:
        assert len(fresh) == 0


def test_a_second_writer_is_refused_until_the_first_closes(tmp_path):
    path = tmp_path / "s.json"
    first = TrialStore.open(path, IDENT)
    with pytest.raises(ConfigError, match="another run is writing"):
        TrialStore.open(path, IDENT)
    first.close()
    TrialStore.open(path, IDENT).close()
    TrialStore.open(path, IDENT, lock=False).close()  # a reader takes no lock


def test_a_failed_save_leaves_the_old_file_whole(tmp_path, monkeypatch):
    path = tmp_path / "s.json"
    with TrialStore.open(path, IDENT) as store:
        store.add({"seed": 0})
        store.save()
        before = path.read_text()
        store.add({"seed": 1, "value": float("nan")})  # NaN is written as null: standard JSON
        store.save()
        assert json.loads(path.read_text())["trials"][1]["value"] is None

        def boom(*a, **k):
            raise OSError("disk full")

        monkeypatch.setattr(json, "dump", boom)
        monkeypatch.setattr("simassembly.eval.store.json.dumps", boom)
        with pytest.raises(OSError):
            store.save()
    assert json.loads(path.read_text())["trials"] != json.loads(before)["trials"]  # the second save stands, whole
    assert not list(tmp_path.glob(".s.json.*.tmp"))


# ----------------------------------------------------------------------------- a run's results file of schema 1
def _v1_run_file(path, spec: RunSpec, seeds, **edit) -> None:
    task = get_task(spec.task)
    doc = summarize(spec, [failed_result(task, spec.policy, s, spec.split, "dropped", "v1") for s in seeds], task.sha256)
    doc.update(edit)
    write_json_atomic(path, doc)  # no "schema": the layout before the trial store


def test_a_run_file_of_schema_1_migrates_and_a_mismatched_one_is_refused(tmp_path):
    spec = RunSpec(task="bread", policy="oracle", sensor="ideal", trials=3)
    path = tmp_path / "old.json"
    _v1_run_file(path, spec, [0, 2])
    assert [r.seed for r in load_results(path, spec, get_task("bread"))] == [0, 2]
    _v1_run_file(path, spec, [0], task_file_sha256="0" * 64)  # the task file changed since
    with pytest.raises(ConfigError, match="task_file_sha256"):
        load_results(path, spec, get_task("bread"))
    _v1_run_file(path, spec, [0], policy_fingerprint="other-model")
    with pytest.raises(ConfigError, match="policy_fingerprint: 'other-model' in the file, 'fp-now' now"):
        load_results(path, spec, get_task("bread"), "fp-now")
    _v1_run_file(path, RunSpec(task="bread", policy="oracle", sensor="ideal", seed=4, trials=3), [4])
    with pytest.raises(ConfigError, match="seed: 4 in the file, 0 now"):
        load_results(path, spec, get_task("bread"))


def test_a_run_writes_a_store_that_resumes_and_its_identity_is_the_specs(tmp_path):
    from simassembly.run import main as run_main

    path = tmp_path / "r.json"
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--sensor", "ideal", "--out", str(path)]) == 0
    raw = json.loads(path.read_text())
    spec = RunSpec(task="bread", policy="oracle", sensor="ideal", trials=1)
    assert raw["schema"] == SCHEMA and raw["identity"] == run_identity(spec, get_task("bread"), None)  # the oracle reports no fingerprint
    assert raw["sensor"] == "ideal" and raw["n_trials"] == 1 and len(raw["trials"]) == 1
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--sensor", "ideal", "--out", str(path)]) == 2
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--out", str(path), "--resume"]) == 2  # realistic
    assert json.loads(path.read_text()) == raw  # both refusals left the file alone


@pytest.mark.parametrize(("edit", "needle"), [
    (lambda t: t.update(seed=1), "draws shape"),  # relabelled to another seed: seed and shape no longer agree
    (lambda t: t.update(shape_seed=999_999), "shape_seed 999999"),
    (lambda t: t.update(success=True, failure=None, stage="assembled", t_err_mm=500.0, r_err_deg=0.0), "beyond the task's tolerance"),
    (lambda t: t.update(success=True, failure=None, stage="assembled", t_err_mm=None, r_err_deg=None), "beyond the task's tolerance"),
])
def test_a_trial_the_run_could_not_have_measured_is_refused(tmp_path, edit, needle):
    spec = RunSpec(task="bread", policy="oracle", sensor="ideal", trials=3)
    path = tmp_path / "r.json"
    _v1_run_file(path, spec, [0])
    doc = json.loads(path.read_text())
    edit(doc["trials"][0])
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=needle):
        load_results(path, spec, get_task("bread"))


def test_a_null_digest_or_fingerprint_in_an_old_file_is_not_taken_on_trust(tmp_path):
    spec = RunSpec(task="bread", policy="oracle", sensor="ideal", trials=2)
    path = tmp_path / "r.json"
    _v1_run_file(path, spec, [0], task_file_sha256=None)
    with pytest.raises(ConfigError, match="task_file_sha256: None in the file"):
        load_results(path, spec, get_task("bread"))
    _v1_run_file(path, spec, [0], policy_fingerprint=None)
    with pytest.raises(ConfigError, match="policy_fingerprint: None in the file, 'sha-of-the-checkpoint' now"):
        load_results(path, spec, get_task("bread"), "sha-of-the-checkpoint")
    _v1_run_file(path, spec, [0], policy_fingerprint=7)  # not even a string: refused, not a traceback
    with pytest.raises(ConfigError, match="policy_fingerprint: 7 in the file"):
        load_results(path, spec, get_task("bread"), "sha-of-the-checkpoint")
