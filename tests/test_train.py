"""Training options: fixed step budgets, fine-tuning from a finished checkpoint, every architecture trains."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from simassembly.errors import ConfigError  # noqa: E402
from simassembly.eval.datasets import build_dataset, dataset_path, load_training_data  # noqa: E402
from simassembly.learning.checkpoints import load_network  # noqa: E402
from simassembly.learning.se3assembly import SE3AssemblyConfig  # noqa: E402
from simassembly.learning.training import TrainConfig  # noqa: E402
from simassembly.learning.training import train as train_on  # noqa: E402
from simassembly.learning.twostep import TwoStepConfig  # noqa: E402
from simassembly.policies.learned import LearnedPosePolicy  # noqa: E402
from simassembly.tasks import get_task  # noqa: E402
from simassembly.train import main  # noqa: E402


def train(cfg, data_dir, out_dir):
    """Train ``cfg`` on the datasets in ``data_dir`` (one folder or several) into ``out_dir``."""
    return train_on(cfg, load_training_data(cfg.tasks, data_dir), out_dir)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    np.savez(dataset_path(d, "bread", "train"), **build_dataset(get_task("bread"), "train", 3, n_points=128, progress=False))
    return d


@pytest.mark.parametrize("model, policy", [(SE3AssemblyConfig.tiny(), "se3assembly"),
                                           (replace(TwoStepConfig.tiny(), joint=True), "twobytwo-joint"),
                                           (replace(TwoStepConfig.tiny(), encoder="pointnet"), "twobytwo-pointnet")])
def test_every_architecture_trains_saves_and_loads_as_a_policy(data_dir, tmp_path, model, policy):
    info = train(TrainConfig(tasks=("bread",), name="m", steps=3, batch=2, threads=1, model=model), data_dir, tmp_path)
    assert info["steps"] == 3
    pol = LearnedPosePolicy(policy, task="bread", checkpoint=tmp_path / "m.pt")  # the policy the network is
    rng = np.random.default_rng(0)
    pred = pol.predict(rng.normal(size=(200, 3)) * 0.05, rng.normal(size=(300, 3)) * 0.1)
    assert np.allclose(pred.m_a[:3, :3] @ pred.m_a[:3, :3].T, np.eye(3), atol=1e-5)
    card = (tmp_path / "m.md").read_text()
    assert "--steps 3" in card and "3 steps" in card


def test_step_budget_stops_at_the_step_count(data_dir, tmp_path):
    info = train(TrainConfig(tasks=("bread",), name="s", steps=4, minutes=60, batch=2, threads=1,
                             model=TwoStepConfig.tiny()), data_dir, tmp_path)
    # the step count is the budget in force, not the 60 min cap: the card says so
    assert info["steps"] == 4 and "4 steps (fixed)" in (tmp_path / "s.md").read_text()


def test_fine_tuning_starts_from_the_weights_and_adds_up_the_budget(data_dir, tmp_path):
    base = TrainConfig(tasks=("bread",), name="base", steps=2, batch=2, threads=1, model=TwoStepConfig.tiny())
    info0 = train(base, data_dir, tmp_path)
    net0, _ = load_network(tmp_path / "base.pt")
    ft = replace(base, name="ft", steps=1, lr=1e-9, init=str(tmp_path / "base.pt"))
    info = train(ft, data_dir, tmp_path)
    assert info["prior_steps"] == 2 and info["prior_minutes"] == pytest.approx(info0["train_minutes"])
    net1, _ = load_network(tmp_path / "ft.pt")
    # one step at a vanishing learning rate: the weights are the initial ones (float16 storage aside)
    for (k, a), (_, b) in zip(net0.state_dict().items(), net1.state_dict().items(), strict=True):
        assert torch.allclose(a, b, atol=2e-3), k
    assert "in all" in (tmp_path / "ft.md").read_text()
    with pytest.raises(ConfigError, match="differs"):
        train(replace(ft, name="bad", model=replace(TwoStepConfig.tiny(), k=(8,))), data_dir, tmp_path)


def test_cli_rejects_ablation_flags_for_the_baseline(capsys):
    assert main(["--task", "bread", "--arch", "se3assembly", "--joint"]) == 2
    assert "se3assembly takes none of" in capsys.readouterr().err
    assert main(["--task", "bread", "--steps", "0"]) == 2


def test_a_dataset_from_since_changed_shapes_is_refused(data_dir, tmp_path, monkeypatch):
    """The dataset stores a digest of the task file and generator; training on stale data is an error."""
    import shutil

    from simassembly.errors import SimAssemblyError
    from simassembly.tasks import tasks_dir

    tasks = tmp_path / "tasks"
    shutil.copytree(tasks_dir(), tasks)
    f = tasks / "bread.toml"
    f.write_text(f.read_text().replace("bread_width = [0.09, 0.11]", "bread_width = [0.08, 0.10]"))
    monkeypatch.setenv("SIMASSEMBLY_TASKS_DIR", str(tasks))
    cfg = TrainConfig(tasks=("bread",), name="x", steps=1, batch=2, threads=1, model=TwoStepConfig.tiny())
    with pytest.raises(SimAssemblyError, match="other bread shapes.*python -m simassembly.dataset --task bread"):
        train(cfg, data_dir, tmp_path)


def test_comparison_set_configs_change_one_thing_each(capsys):
    """Every comparison policy trains with its own network, the shared step budget and the task's Branch A head."""
    from simassembly.learning.training import model_config
    from simassembly.policies.learned import LEARNED
    from simassembly.train_baselines import job_config
    from simassembly.train_baselines import main as tb_main

    seen = set()
    for pol in LEARNED:
        if pol == "twobytwo":
            continue
        cfg = job_config(pol, "bread", 600, 30)
        assert (cfg.tasks, cfg.name, cfg.steps, cfg.minutes, cfg.threads) == (("bread",), "bread", 600, 30, 1)
        seen.add(cfg.model)
        if pol != "se3assembly":
            assert cfg.model.a_translation == "canonical"  # bread's shipped head
    assert len(seen) == len(LEARNED) - 1  # no two policies train the same network
    assert model_config("twostep", encoder="pointnet").encoder == "pointnet"
    assert tb_main(["--policies", "nope"]) == 2 and "nope" in capsys.readouterr().err


def test_comparison_set_takes_the_shared_task_and_fresh_flags(capsys, monkeypatch):
    """--task is repeatable and comma-separated; --tasks and --force are old spellings that warn; a bad task exits 2."""
    import simassembly.train_baselines as tb

    class Stop(Exception):
        pass

    seen = []

    def first_job(pol, t, steps, minutes):
        seen.append((pol, t))
        raise Stop

    monkeypatch.setattr(tb, "job_config", first_job)
    with pytest.raises(Stop):
        tb.main(["--task", "bread,cup", "--task", "plug", "--policies", "se3assembly", "--fresh"])
    assert seen == [("se3assembly", "bread")]
    seen.clear()
    with pytest.raises(Stop):
        tb.main(["--tasks", "plug", "--policies", "se3assembly", "--force"])
    err = capsys.readouterr().err
    assert seen == [("se3assembly", "plug")]
    assert "--tasks is an old spelling of --task" in err and "--force is an old spelling of --fresh" in err
    assert tb.main(["--task", "nosuchtask"]) == 2
    err = capsys.readouterr().err
    assert "nosuchtask" in err and "bread" in err  # the bad value and the valid choices


def test_train_task_flag_repeats_and_splits(tmp_path, capsys):
    from simassembly.train import _parser, config_of

    a = _parser().parse_args(["--task", "bread,cup", "--task", "plug"])
    assert config_of(a).tasks == ("bread", "cup", "plug") and config_of(a).name == "bread_cup_plug"
    a = _parser().parse_args(["--tasks", "bread"])
    assert config_of(a).tasks == ("bread",) and "--tasks is an old spelling of --task" in capsys.readouterr().err
    assert main(["--task", "bread,nosuchtask", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "'nosuchtask'" in err and "bread" in err and not (tmp_path / "o").exists()
    assert main(["--task", ","]) == 2 and "--task ','" in capsys.readouterr().err


# ------------------------------------------------------------------ hostile input: refused before any step
@pytest.mark.parametrize("flags, bad", [
    (["--lr", "nan"], "--lr nan"), (["--lr", "inf"], "--lr inf"), (["--lr=-1e-3"], "--lr -0.001"),
    (["--lr", "0"], "--lr 0"), (["--minutes", "nan"], "--minutes nan"), (["--minutes", "-1"], "--minutes -1"),
    (["--batch", "0"], "--batch 0"), (["--steps", "-5"], "--steps -5"), (["--threads", "0"], "--threads 0"),
    (["--max-steps", "0"], "--max-steps 0"), (["--name", "../x"], "--name '../x'"),
])
def test_bad_numeric_flags_exit_2_before_training(flags, bad, tmp_path, capsys, monkeypatch):
    import simassembly.eval.datasets as ds

    monkeypatch.setattr(ds, "load_dataset", lambda *a: pytest.fail("read data despite a bad flag"))
    assert main(["--task", "bread", "--data", str(tmp_path), "--out", str(tmp_path / "o"), *flags]) == 2
    err = capsys.readouterr().err
    assert bad in err and not (tmp_path / "o").exists()


def test_too_few_points_in_the_dataset_exits_2_before_training(data_dir, tmp_path, capsys, monkeypatch):
    import simassembly.learning.training as tr

    monkeypatch.setattr(tr, "build_network", lambda *a: pytest.fail("built a network for unusable data"))
    # the shipped network samples 256 points; the fixture's clouds have 128
    assert main(["--task", "bread", "--data", str(data_dir), "--out", str(tmp_path / "o"), "--steps", "1"]) == 2
    err = capsys.readouterr().err
    assert "128 points" in err and "256" in err and "--points 256" in err


def test_a_batch_larger_than_the_data_is_refused(data_dir, tmp_path):
    cfg = TrainConfig(tasks=("bread",), name="b", steps=1, batch=64, threads=1, model=TwoStepConfig.tiny())
    with pytest.raises(ConfigError, match="--batch 64: the datasets give only 4 training samples"):
        train(cfg, data_dir, tmp_path)


def test_an_unwritable_out_exits_2_before_reading_data(tmp_path, capsys, monkeypatch):
    import simassembly.eval.datasets as ds

    monkeypatch.setattr(ds, "load_dataset", lambda *a: pytest.fail("read data for an unwritable --out"))
    # procfs refuses new files even to root (a chmod'ed folder would not stop root)
    for out in ("/proc/self/policies", str(tmp_path / "f")):
        (tmp_path / "f").write_text("a file, not a folder")
        assert main(["--task", "bread", "--data", str(tmp_path), "--out", out]) == 2
        assert f"--out {out}" in capsys.readouterr().err


def test_resume_loads_weights_only_and_refuses_a_crafted_file(data_dir, tmp_path, capsys):
    from simassembly.errors import CheckpointError

    cfg = TrainConfig(tasks=("bread",), name="r", steps=2, batch=2, threads=1, save_every=1, model=TwoStepConfig.tiny())
    train(cfg, data_dir, tmp_path)
    info = train(replace(cfg, steps=3), data_dir, tmp_path)  # resumes the step-2 state, one more step
    assert info["steps"] == 3 and "resumed" in capsys.readouterr().err

    class Touch:
        def __reduce__(self):
            return (open, (str(tmp_path / "pwned"), "w"))

    torch.save({"model": Touch()}, tmp_path / "r.ckpt.pt")
    with pytest.raises(CheckpointError, match="resume file .*r.ckpt.pt is unsafe or corrupt"):
        train(replace(cfg, steps=4), data_dir, tmp_path)
    assert not (tmp_path / "pwned").exists()


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_the_card_names_the_sensor_that_scanned_the_camera_clouds(tmp_path):
    d = tmp_path / "sensor_data"
    d.mkdir()
    data = build_dataset(get_task("bread"), "train", 3, n_points=128, progress=False, sensor="realistic",
                         sensor_randomise=(0.0, 2.0))
    np.savez(dataset_path(d, "bread", "train"), **data)
    info = train(TrainConfig(tasks=("bread",), name="n", steps=2, batch=2, threads=1, model=TwoStepConfig.tiny()), d,
                 tmp_path / "out")
    assert info["camera_sensor"] == {"bread": "realistic, randomised 0..2"}
    card = (tmp_path / "out" / "n.md").read_text()
    # the card names the sensor and the command with the --data it was given, so it can be rebuilt
    assert "`realistic, randomised 0..2`" in card and f"--data {d}" in card


def test_the_ideal_dataset_card_says_ideal(data_dir, tmp_path):
    train(TrainConfig(tasks=("bread",), name="i", steps=1, batch=2, threads=1, model=TwoStepConfig.tiny()), data_dir, tmp_path)
    assert "depth-sensor model `ideal`" in (tmp_path / "i.md").read_text()


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_scans_per_shape_are_the_single_scan_builds_of_consecutive_seeds(tmp_path):
    """K scans per shape: sample k of a shape is the one sample a build with seed + k gives, shapes in a row;
    training then holds out every scan of its held-out shapes, so no held-out shape is trained on."""
    from simassembly.errors import ConfigError as CfgErr

    task = get_task("bread")
    two = build_dataset(task, "train", 2, n_points=64, progress=False, seed=3, scans_per_shape=2)
    one = [build_dataset(task, "train", 2, n_points=64, progress=False, seed=s) for s in (3, 4)]
    assert two["shape_seed"].tolist() == [task.train_seeds[0]] * 2 + [task.train_seeds[1]] * 2
    for i, (src, j) in enumerate([(0, 0), (1, 0), (0, 1), (1, 1)]):
        np.testing.assert_array_equal(two["cam_cloud_a"][i], one[src]["cam_cloud_a"][j])
        np.testing.assert_array_equal(two["full_m_b"][i], one[src]["full_m_b"][j])
    assert int(two["scans_per_shape"]) == 2
    with pytest.raises(CfgErr, match="scans per shape 0"):
        build_dataset(task, "train", 1, scans_per_shape=0, progress=False)
    d = tmp_path / "k"
    d.mkdir()
    np.savez(dataset_path(d, "bread", "train"),
             **build_dataset(task, "train", 4, n_points=128, progress=False, scans_per_shape=3))
    info = train(TrainConfig(tasks=("bread",), name="k", steps=1, batch=2, threads=1, model=TwoStepConfig.tiny()), d,
                 tmp_path / "out")
    # 4 shapes x 3 scans x (full + camera): the last shape's 3 scans, both kinds, are held out, nothing else
    assert (info["n_train_samples"], info["n_val_samples"]) == (18, 6)
    assert "3 times" in (tmp_path / "out" / "k.md").read_text()


def test_dataset_cli_rejects_zero_scans_with_exit_2(tmp_path, capsys):
    from simassembly.dataset import main as dataset_main

    assert dataset_main(["--task", "bread", "--scans", "0", "--out", str(tmp_path)]) == 2
    assert "--scans 0" in capsys.readouterr().err and not list(tmp_path.iterdir())


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_several_data_folders_mix_and_hold_out_the_same_shapes_in_each(data_dir, tmp_path, capsys):
    """--data twice: the exact render's clouds and a noisy sensor's in one training set. A held-out shape is held
    out in every folder (the folders may cover different shapes), and the card names both sensors and folders."""
    task = get_task("bread")
    noisy = tmp_path / "noisy"
    noisy.mkdir()
    np.savez(dataset_path(noisy, "bread", "train"),
             **build_dataset(task, "train", 5, n_points=128, progress=False, seed=1, sensor="realistic"))
    cfg = TrainConfig(tasks=("bread",), name="mix", steps=1, batch=2, threads=1, model=TwoStepConfig.tiny())
    seen: dict = {}
    import simassembly.learning.training as tr

    real_subset = tr.PairSamples.subset

    def spy(self, idx):
        out = real_subset(self, idx)
        seen.setdefault("subsets", []).append(np.asarray(idx))
        return out

    tr.PairSamples.subset = spy
    try:
        info = train(cfg, [data_dir, noisy], tmp_path / "out")
    finally:
        tr.PairSamples.subset = real_subset
    # 3 exact shapes + 5 noisy ones, full and camera each: the union has 5 shapes, the last (of both folders) held out
    assert (info["n_train_samples"], info["n_val_samples"]) == (2 * 3 + 2 * 4, 2 * 1)
    train_idx, val_idx = seen["subsets"][:2]
    shapes = np.concatenate([np.tile(build_dataset(task, "train", 3, n_points=16, progress=False)["shape_seed"], 2),
                             np.tile(np.array(task.train_seeds[:5]), 2)])
    assert set(shapes[val_idx].tolist()) == {task.train_seeds[4]}
    assert task.train_seeds[4] not in set(shapes[train_idx].tolist())
    assert info["camera_sensor"] == {"bread": "ideal + realistic"} and info["scans_per_shape"] == {"bread": 2}
    card = (tmp_path / "out" / "mix.md").read_text()
    assert f"--data {data_dir} --data {noisy}" in card and "`ideal + realistic`" in card
    with pytest.raises(ConfigError, match="named twice"):
        train(cfg, [noisy, noisy], tmp_path / "out2")
    assert main(["--task", "bread", "--data", str(data_dir), "--data", str(tmp_path / "none"), "--out",
                 str(tmp_path / "o3"), "--steps", "1"]) == 2
    assert "no dataset" in capsys.readouterr().err


@pytest.mark.slow
def test_train_without_out_writes_to_the_users_runs_folder_never_over_a_shipped_checkpoint(tmp_path, monkeypatch):
    from simassembly.policies.learned import checkpoint_dir

    data_dir = tmp_path / "data"
    data_dir.mkdir()
    np.savez(dataset_path(data_dir, "bread", "train"), **build_dataset(get_task("bread"), "train", 3, n_points=256, progress=False))
    shipped = {p: p.read_bytes() for p in checkpoint_dir("twobytwo").glob("bread.*")}
    assert shipped  # the shipped bread checkpoint and its card
    monkeypatch.chdir(tmp_path)
    assert main(["--task", "bread", "--data", str(data_dir), "--steps", "1", "--batch", "2", "--threads", "1"]) == 0
    assert (tmp_path / "runs" / "train" / "bread.pt").is_file() and (tmp_path / "runs" / "train" / "bread.md").is_file()
    assert {p: p.read_bytes() for p in shipped} == shipped
