"""Training options: fixed step budgets, fine-tuning from a finished checkpoint, every architecture trains."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from simassembly.errors import ConfigError  # noqa: E402
from simassembly.eval.datasets import build_dataset, dataset_path  # noqa: E402
from simassembly.learning.checkpoints import load_network  # noqa: E402
from simassembly.learning.se3assembly import SE3AssemblyConfig  # noqa: E402
from simassembly.learning.twostep import TwoStepConfig  # noqa: E402
from simassembly.policies.learned import LearnedPosePolicy  # noqa: E402
from simassembly.tasks import get_task  # noqa: E402
from simassembly.train import TrainConfig, main, train  # noqa: E402


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    np.savez(dataset_path(d, "bread", "train"), **build_dataset(get_task("bread"), "train", 3, n_points=128, progress=False))
    return d


@pytest.mark.parametrize("model", [SE3AssemblyConfig.tiny(), replace(TwoStepConfig.tiny(), joint=True),
                                   replace(TwoStepConfig.tiny(), encoder="pointnet")])
def test_every_architecture_trains_saves_and_loads_as_a_policy(data_dir, tmp_path, model):
    info = train(TrainConfig(tasks=("bread",), name="m", steps=3, batch=2, threads=1, model=model), data_dir, tmp_path)
    assert info["steps"] == 3
    pol = LearnedPosePolicy("se3assembly", task="bread", checkpoint=tmp_path / "m.pt")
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


def test_comparison_set_flags_change_one_thing_each(capsys):
    """Every comparison policy trains with its own switch, the shared step budget and the task's Branch A head."""
    from simassembly.policies.learned import LEARNED, checkpoint_dir
    from simassembly.train import model_config
    from simassembly.train_baselines import job_argv
    from simassembly.train_baselines import main as tb_main

    seen = set()
    for pol in LEARNED:
        if pol == "twobytwo":
            continue
        argv = job_argv(pol, "bread", 600, 30)
        assert argv[argv.index("--steps") + 1] == "600" and argv[argv.index("--out") + 1] == str(checkpoint_dir(pol))
        out = argv.index("--out")
        seen.add(tuple(argv[:out] + argv[out + 2:]))  # all but the folder
        if pol != "se3assembly":
            assert argv[argv.index("--a-translation") + 1] == "canonical"  # bread's shipped head
    assert len(seen) == len(LEARNED) - 1  # no two policies train the same network
    assert model_config("twostep", encoder="pointnet").encoder == "pointnet"
    assert tb_main(["--policies", "nope"]) == 2 and "nope" in capsys.readouterr().err
