"""Task files: every shipped task parses; malformed files get clear errors."""

import math

import pytest

from simassembly.errors import ConfigError, UnknownNameError
from simassembly.tasks import get_task, load_task_file, task_names

REQUIRED = {"cup", "flower", "bread", "plug"}


def test_the_four_tasks_are_registered():
    assert REQUIRED <= set(task_names())


@pytest.mark.parametrize("name", task_names())
def test_task_parses_with_disjoint_split(name):
    t = get_task(name)
    assert t.name == name
    assert not set(t.train_seeds) & set(t.test_seeds)
    assert len(t.test_seeds) >= 10
    assert t.success.max_translation > 0 and 0 < t.success.max_rotation < math.pi
    assert t.success.settle_time >= 1.0


def test_unknown_task_lists_choices():
    with pytest.raises(UnknownNameError) as e:
        get_task("toast")
    msg = str(e.value)
    assert "'toast'" in msg and all(n in msg for n in REQUIRED)


GOOD = """
name = "x"
generator = "cup"
mount = "table"
[split]
train = [0, 10]
test = [10, 20]
"""


@pytest.mark.parametrize(
    "text, needle",
    [
        (GOOD.replace('mount = "table"', 'mount = "ceiling"'), "ceiling"),
        (GOOD.replace("test = [10, 20]", "test = [5, 20]"), "overlaps"),
        (GOOD.replace("test = [10, 20]", "test = [20, 10]"), "split.test"),
        (GOOD + "\n[initial_pose]\nb_x = [0.6, 0.5]\n", "lower bound"),
        (GOOD + "\n[initial_pose]\nb_q = [0.5, 0.6]\n", "b_q"),
        (GOOD + "\n[success]\nmax_rotation_deg = -1\n", "max_rotation_deg"),
        ("bogus = 1\n" + GOOD, "bogus"),
        (GOOD + "\nvalid = [0, 3]\n", "split.valid"),
        ("name = [", "cannot read"),
        (GOOD.replace('generator = "cup"\n', ""), "generator"),
    ],
)
def test_malformed_task_files(tmp_path, text, needle):
    p = tmp_path / "x.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_task_file(p)
    assert needle in str(e.value) and str(p) in str(e.value)


def test_degrees_become_radians(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text(GOOD + "\n[initial_pose]\nb_yaw_deg = [-90, 90]\n")
    t = load_task_file(p)
    assert t.initial_pose.b_yaw == pytest.approx((-math.pi / 2, math.pi / 2))
