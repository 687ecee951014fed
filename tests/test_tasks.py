"""Task files: every shipped task parses; malformed files get clear errors."""

import math
import pathlib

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
    assert "'toast'" in msg and all(n in msg for n in task_names()) and "PATH.toml" in msg


CUP = (pathlib.Path(get_task("cup").path)).read_text()
GOOD = CUP.replace('name = "cup"', 'name = "x"')


def _load(tmp_path, text, name="x"):
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p, load_task_file(p)


def test_a_copy_of_a_shipped_task_loads(tmp_path):
    _, t = _load(tmp_path, GOOD)
    assert t.family == "cup" and t.shape_ranges == get_task("cup").shape_ranges


@pytest.mark.parametrize(
    "text, needle",
    [
        (GOOD.replace('mount = "table"', 'mount = "ceiling"'), "ceiling"),
        (GOOD.replace('family = "cup"', 'family = "teapot"'), "teapot"),
        (GOOD.replace('family = "cup"', "family = 3"), "family"),
        (GOOD.replace('name = "x"', 'name = "y"'), "does not match the file name"),
        (GOOD.replace("test = [10000, 10020]", "test = [100, 600]"), "overlaps"),
        (GOOD.replace("test = [10000, 10020]", "test = [10020, 10000]"), "split.test"),
        (GOOD.replace("test = [10000, 10020]", "test = [true, 10020]"), "split.test"),
        (GOOD.replace("test = [10000, 10020]", "test = [-5, 0]"), "split.test"),
        (GOOD.replace("b_x = [0.50, 0.60]", "b_x = [0.6, 0.5]"), "lower bound"),
        (GOOD.replace("b_x = [0.50, 0.60]", "b_q = [0.5, 0.6]"), "b_q"),
        (GOOD.replace("b_x = [0.50, 0.60]", "b_x = [0.5, nan]"), "finite"),
        (GOOD.replace("b_x = [0.50, 0.60]", "b_x = true"), "initial_pose.b_x"),
        (GOOD.replace("max_rotation_deg = 10.0", "max_rotation_deg = -1"), "max_rotation_deg"),
        (GOOD.replace("max_rotation_deg = 10.0", "max_rotation_deg = inf"), "max_rotation_deg"),
        (GOOD.replace("max_translation_mm = 10.0", 'max_translation_mm = "10"'), "max_translation_mm"),
        (GOOD.replace("seat_tolerance_mm = 3.0", "seat_tol = 3.0"), "seat_tol"),  # unknown key, valid ones listed
        (GOOD.replace("seat_tolerance_mm = 3.0", ""), "success.seat_tolerance_mm is missing"),
        (GOOD.replace("height = [0.08, 0.11]", "height = [0.11, 0.08]"), "height"),
        (GOOD.replace("height = [0.08, 0.11]", "height = [-0.1, 0.11]"), "height"),
        (GOOD.replace("height = [0.08, 0.11]", ""), "'height' has no range"),
        (GOOD.replace("height = [0.08, 0.11]", "height = [0.08, 0.11]\nrim_radius = [0.03, 0.04]"), "rim_radius"),
        (GOOD.replace("[physics]", "[physics]") + "\n[physics]\nnoslip_iterations = 1.5\n", "noslip_iterations"),
        (GOOD.replace("search_radius_mm = 12.0", "search_radius_mm = 500"), "insertion.search_radius_mm"),
        ("bogus = 1\n" + GOOD, "bogus"),
        (GOOD.replace("[split]", "[split]\nvalid = [0, 3]"), "split.valid"),
        ("name = [", "cannot read"),
        (GOOD.replace('family = "cup"', ""), "'family'"),
        (GOOD.replace("[success]", "[nosuccess]"), "nosuccess"),
    ],
)
def test_malformed_task_files(tmp_path, text, needle):
    p = tmp_path / "x.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_task_file(p)
    assert needle in str(e.value) and str(p) in str(e.value)


def test_a_shape_that_cannot_be_built_fails_at_load(tmp_path):
    """Valid numbers that make no pair (a lid lip wider than the cup) fail when the file is loaded, naming it."""
    text = GOOD.replace("lip_clearance = [0.0015, 0.0025]", "lip_clearance = [0.2, 0.3]")
    p = tmp_path / "x.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_task_file(p)
    assert str(p) in str(e.value)


def test_an_initial_pose_that_cannot_be_drawn_fails_at_load(tmp_path):
    text = GOOD.replace("a_x = [0.38, 0.52]", "a_x = [0.55, 0.55]").replace("a_y = [0.10, 0.28]", "a_y = [-0.2, -0.2]")
    text = text.replace("b_x = [0.50, 0.60]", "b_x = [0.55, 0.55]").replace("b_y = [-0.30, -0.12]", "b_y = [-0.2, -0.2]")
    p = tmp_path / "x.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match="initial pose"):
        load_task_file(p)


def test_missing_tasks_folder_is_named(tmp_path, monkeypatch):
    monkeypatch.setenv("SIMASSEMBLY_TASKS_DIR", str(tmp_path / "nowhere"))
    with pytest.raises(ConfigError, match="nowhere.*does not exist"):
        task_names()


def test_task_is_read_once_per_process(tmp_path, monkeypatch):
    p, _ = _load(tmp_path, GOOD)
    monkeypatch.setenv("SIMASSEMBLY_TASKS_DIR", str(tmp_path))
    first = get_task("x")
    p.write_text(GOOD.replace("max_translation_mm = 10.0", "max_translation_mm = 99.0"))
    assert get_task("x") is first and first.success.max_translation == pytest.approx(0.010)


def test_degrees_become_radians(tmp_path):
    _, t = _load(tmp_path, GOOD.replace("b_yaw_deg = [-30, 30]", "b_yaw_deg = [-90, 90]"))
    assert t.initial_pose.b_yaw == pytest.approx((-math.pi / 2, math.pi / 2))
    assert t.success.criteria.level_tolerance == pytest.approx(math.radians(5.0))
    assert t.success.criteria.seat_tolerance == pytest.approx(0.003)


# ----------------------------------------------------------------------------- physical ranges
@pytest.mark.parametrize("old, new, needle", [
    ("max_translation_mm = 10.0", "max_translation_mm = 1e300", "max_translation_mm = 1e\\+300: must be a finite number in \\(0, 50\\] mm"),
    ("max_translation_mm = 10.0", "max_translation_mm = 51", "max_translation_mm = 51"),
    ("settle_s = 1.0", "settle_s = 1e9", "settle_s = 1e\\+09: .* 0..10 s"),
    ("seat_tolerance_mm = 3.0", "seat_tolerance_mm = 1e300", "seat_tolerance_mm = 1e\\+300: must be in \\(0, 50\\]"),
    ("level_tolerance_deg = 5.0", "level_tolerance_deg = 90", "level_tolerance_deg = 90: must be in \\(0, 45\\]"),
    ("a_x = [0.38, 0.52]", "a_x = [0.38, 1e300]", "initial_pose.a_x = 1e\\+300: .* -1.5..1.5 m"),
    ("search_pitch_mm = 3.0", "search_pitch_mm = 1e-300", "search_pitch .* must be in 0.0001..0.05 m"),
    ("height = [0.08, 0.11]", "height = [0.08, 1e300]", "shape range 'height' must be finite with 0 <= lo <= hi <= 5"),
    ("max_translation_mm = 10.0", "max_translation_mm = 10.0\nmax_penetration_mm = 1e9", "max_penetration_mm = 1e\\+09"),
], ids=["tolerance-huge", "tolerance-51mm", "settle-forever", "criterion-huge", "criterion-deg", "pose-far",
        "pitch-tiny", "shape-huge", "penetration-huge"])
def test_every_number_of_a_task_file_has_a_physical_range(tmp_path, old, new, needle):
    assert old in GOOD
    p = tmp_path / "x.toml"
    p.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(ConfigError, match=needle) as exc:
        load_task_file(p)
    assert str(p) in str(exc.value)  # the file is named


def test_a_huge_tolerance_cannot_make_a_lid_far_off_its_cup_pass(tmp_path):
    """What the range protects: with the largest tolerance a file may give, a lid 1 m off still fails the check."""
    import numpy as np

    from simassembly.eval.checks import check_assembly
    from simassembly.geometry import make_pose

    p = tmp_path / "x.toml"
    p.write_text(GOOD.replace("max_translation_mm = 10.0", "max_translation_mm = 50"))
    task = load_task_file(p)
    pair = task.make_pair(task.test_seeds[0])
    Tb = make_pose(np.eye(3), [0.55, -0.2, 0.0])
    assert check_assembly(Tb, Tb, pair, task).success
    assert not check_assembly(Tb @ make_pose(translation=[1.0, 0.0, 0.0]), Tb, pair, task).success


@pytest.mark.parametrize("name", ["../../x", "/abs", "a b", ".hidden", "-rf", "x" * 200, ""])
def test_a_task_name_that_is_not_one_file_name_is_refused(name):
    from simassembly.tasks import TaskSpec

    with pytest.raises(ConfigError, match="task name"):
        TaskSpec(name=name, description="", family="cup", mount="table", shape_ranges={}, train_seeds=range(1),
                 test_seeds=range(1, 2), success=get_task("cup").success)


def test_an_empty_tasks_folder_says_so_and_a_task_file_path_still_runs(tmp_path, monkeypatch):
    monkeypatch.setenv("SIMASSEMBLY_TASKS_DIR", str(tmp_path))
    with pytest.raises(ConfigError, match="holds no \\*.toml task file"):
        get_task("bread")
    p = tmp_path.parent / "elsewhere_x.toml"
    p.write_text(GOOD.replace('name = "x"', 'name = "elsewhere_x"'))
    assert get_task(str(p)).name == "elsewhere_x"
