"""Outline refinement: the rectangle fit, the turn it gives an estimate, when it keeps the estimate, the plug's
promise, where the refine stage applies it, the run's flag and resume key, the stores' keys, and a robot trial."""

import json

import numpy as np
import pytest

from simassembly.errors import ConfigError
from simassembly.families import PlanOutline, get_family
from simassembly.geometry import make_pose, rot_z
from simassembly.tasks import get_task, task_names
from simassembly.tasks.outline import (
    MIN_POINTS,
    OUTLINE_REFINEMENT_VERSION,
    fit_outline,
    refine_by_outline,
    task_outline,
)

PLUG = PlanOutline(side_axis=1, side_is_long=True, centred=True)


def _turn_z(deg: float) -> np.ndarray:
    return rot_z(np.radians(deg))


def _plug_on_table(yaw_deg: float, xy=(0.42, 0.2), shape_seed: int = 10003):
    """A test plug's true pose at rest (turned ``yaw_deg`` about the vertical) and 2000 noisy points of its surface."""
    task = get_task("plug")
    pair = task.make_pair(shape_seed)
    T_rest = pair.rest_poses[0].T_support_a
    T_true = make_pose(_turn_z(yaw_deg), [*xy, 0.0]) @ T_rest
    rng = np.random.default_rng(1)
    pts = np.asarray(pair.a.mesh.sample(2000, seed=1))
    pts = pts @ T_true[:3, :3].T + T_true[:3, 3] + rng.normal(scale=0.0008, size=(len(pts), 3))
    return T_true, pts


def _yaw_error_deg(T_est: np.ndarray, T_true: np.ndarray) -> float:
    a, b = T_est[:2, 1], T_true[:2, 1]
    return float(np.degrees(np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b)))


def _turned(T: np.ndarray, deg: float, pivot: np.ndarray, shift=(0.0, 0.0)) -> np.ndarray:
    R = _turn_z(deg)
    out = T.copy()
    out[:3, :3] = R @ T[:3, :3]
    out[:3, 3] = pivot + R @ (T[:3, 3] - pivot) + [*shift, 0.0]
    return out


def _box_cloud(size, deg: float, centre, n: int, seed: int) -> np.ndarray:
    """``n`` noisy points of a box's surface (``size`` [m]) on the table, turned ``deg`` about the vertical."""
    import trimesh

    rng = np.random.default_rng(seed)
    pts = np.asarray(trimesh.creation.box(extents=size).sample(n, seed=seed)) + [0.0, 0.0, 0.5 * size[2]]
    return pts @ _turn_z(deg).T + [*centre, 0.0] + rng.normal(scale=0.0005, size=(n, 3))


def test_fit_finds_a_rectangles_sides_and_centre():
    for k, deg in enumerate((0.0, 17.0, 44.0, 71.0, 133.0)):
        xy = _box_cloud((0.06, 0.03, 0.03), deg, (0.4, -0.1), 800, k)[:, :2]
        xy[:8] += 0.05  # stray points: the trimmed extents must ignore them
        fit = fit_outline(xy)
        d = fit.long_direction
        err = (np.degrees(np.arctan2(d[1], d[0])) - deg + 90.0) % 180.0 - 90.0
        assert abs(err) < 1.0, (deg, err)
        assert fit.centre == pytest.approx([0.4, -0.1], abs=0.0015)
        assert 1.8 < fit.aspect < 2.2 and fit.length == pytest.approx(0.06, abs=0.002)


def test_fit_needs_enough_finite_points():
    rng = np.random.default_rng(0)
    assert fit_outline(rng.normal(size=(MIN_POINTS - 1, 2))) is None
    bad = rng.normal(size=(200, 2))
    bad[3, 0] = np.nan
    assert fit_outline(bad) is None
    assert fit_outline(np.zeros((200, 2))) is None  # no extent
    assert fit_outline(rng.normal(size=(200, 3))) is None  # not plan-view points


@pytest.mark.parametrize("turn_deg", [-40.0, -12.0, 9.0, 30.0, 75.0, -80.0])
def test_refinement_undoes_a_turn_of_the_estimate(turn_deg):
    T_true, cloud = _plug_on_table(63.0)
    pivot = np.array([*cloud[:, :2].mean(axis=0), 0.0])
    T_est = _turned(T_true, turn_deg, pivot, shift=(0.003, -0.002))
    T_ref, turn = refine_by_outline(cloud, T_est, PLUG)
    assert abs(_yaw_error_deg(T_ref, T_true)) < 1.5
    assert np.degrees(turn) == pytest.approx(-turn_deg, abs=1.5)  # the turn it reports is the one it made
    across = T_true[:2, 0]  # the plug's canonical x: the centre line fixes the origin across it
    assert abs((T_ref[:2, 3] - T_true[:2, 3]) @ across) < 0.0015
    assert np.allclose(T_ref[2, 3], T_est[2, 3]) and np.allclose(T_ref[:3, :3].T @ T_ref[:3, :3], np.eye(3))
    assert abs(_yaw_error_deg(T_est, T_true)) > 5.0  # the check is not vacuous


def test_a_turn_beyond_the_sides_symmetry_is_not_undone():
    """The rectangle fixes the turn only up to its own symmetry: with the long side unknown, an estimate 75 deg off
    goes to the nearer side (90 deg off); with it known, 100 deg off lands on the wrong end (180 deg off)."""
    T_true, cloud = _plug_on_table(63.0)
    pivot = np.array([*cloud[:, :2].mean(axis=0), 0.0])
    unknown = PlanOutline(side_axis=1, side_is_long=False, centred=True)
    assert abs(_yaw_error_deg(refine_by_outline(cloud, _turned(T_true, 75.0, pivot), unknown)[0], T_true)) == pytest.approx(90.0, abs=1.5)
    flipped, _ = refine_by_outline(cloud, _turned(T_true, 100.0, pivot), PLUG)
    assert abs(_yaw_error_deg(flipped, T_true)) == pytest.approx(180.0, abs=1.5)


def test_a_square_footprint_uses_all_four_sides():
    cloud = _box_cloud((0.04, 0.04, 0.03), 20.0, (0.4, 0.1), 800, 2)
    # the estimate's y axis 82 deg from the x axis: the side nearest it is at 110 deg, not the "long" one at 20 deg
    T_est = make_pose(_turn_z(82.0 - 90.0), [0.4, 0.1, 0.015])
    T_ref, _ = refine_by_outline(cloud, T_est, PLUG)
    assert np.degrees(np.arctan2(T_ref[1, 1], T_ref[0, 1])) == pytest.approx(110.0, abs=1.5)


def test_estimate_kept_when_the_cloud_or_the_estimate_says_too_little():
    T_true, cloud = _plug_on_table(30.0)
    T_est = _turned(T_true, 20.0, np.array([*cloud[:, :2].mean(axis=0), 0.0]))
    assert refine_by_outline(cloud[: MIN_POINTS - 1], T_est, PLUG) is None
    assert refine_by_outline(cloud + [0.0, 0.0, 0.03], T_est, PLUG) is None  # not resting on the table
    assert refine_by_outline(np.zeros((0, 3)), T_est, PLUG) is None  # the oracles' empty clouds
    bad = cloud.copy()
    bad[5, 1] = np.inf
    assert refine_by_outline(bad, T_est, PLUG) is None
    assert refine_by_outline(cloud, T_est, PLUG) is not None
    tilted = T_est.copy()
    tilted[:3, :3] = T_est[:3, :3] @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # its y axis now vertical
    assert refine_by_outline(cloud, tilted, PLUG) is None


def test_plug_promises_its_outline_only_where_its_ranges_keep_the_length_side_long():
    task = get_task("plug")
    family = get_family(task.family)
    assert family.plan_outline(task.shape_ranges) == PLUG
    wide = {**task.shape_ranges, "body_width": (0.03, 0.06)}
    assert family.plan_outline(wide) == PlanOutline(side_axis=1, side_is_long=False, centred=True)
    for name in (n for n in task_names() if get_task(n).family != "plug"):
        t = get_task(name)
        assert get_family(t.family).plan_outline(t.shape_ranges) is None
    with pytest.raises(ValueError, match="side_axis"):
        PlanOutline(side_axis=3, side_is_long=True, centred=False)


def test_only_the_plug_task_promises_an_outline_and_only_its_stores_record_the_refinement():
    from simassembly.eval.spec import RunSpec, run_identity

    assert task_outline(get_task("plug")) == PLUG
    plug = run_identity(RunSpec(task="plug"), get_task("plug"), None)
    assert plug["outline_refinement"] is True and plug["versions"]["refinement"] == OUTLINE_REFINEMENT_VERSION
    for name in (n for n in task_names() if n != "plug"):
        other = run_identity(RunSpec(task=name), get_task(name), None)
        assert task_outline(get_task(name)) is None and "outline_refinement" not in other and "refinement" not in other["versions"]


def test_the_refine_stage_turns_onto_the_outline_before_the_placement_prior(monkeypatch):
    """The refine stage hands the placement prior A's refined estimate when it has A's cloud and the outline is on,
    and the policy's estimate as given otherwise (the cloud missing, or the outline off)."""
    import simassembly.tasks.refinement as refinement

    task = get_task("plug")
    T_true, cloud = _plug_on_table(70.0, shape_seed=task.test_seeds[0])
    pair = task.make_pair(task.test_seeds[0])
    T_est = _turned(T_true, 25.0, np.array([*cloud[:, :2].mean(axis=0), 0.0]))
    seen = []

    class Stop(Exception):
        pass

    def spy(task_, pair_, T_a, T_b):
        seen.append(T_a.copy())
        raise Stop

    monkeypatch.setattr(refinement, "hold_to_placement", spy)
    for cloud_a, cfg in ((cloud, None), (None, None), (cloud, refinement.RefinementConfig(outline=False))):
        with pytest.raises(Stop):
            refinement.refine_estimate(task, pair, refinement.RefinementInput(T_est, np.eye(4), cloud_a), cfg)
    refined, raw, off = seen
    assert abs(_yaw_error_deg(refined, T_true)) < 1.5
    assert np.array_equal(raw, T_est) and np.array_equal(off, T_est)


def test_run_flag_and_resume_key(tmp_path, capsys):
    from simassembly.eval.results import load_results, summarize
    from simassembly.eval.spec import RunSpec
    from simassembly.outputs import write_json_atomic
    from simassembly.run import main as run_main

    with pytest.raises(SystemExit) as exit_:
        run_main(["--task", "plug", "--trials", "1", "--outline-refinement", "maybe"])
    assert exit_.value.code == 2 and "maybe" in (err := capsys.readouterr().err) and "on, off" in err
    path = tmp_path / "r.json"
    for task, applies in (("plug", True), ("cup", False)):
        on, off = RunSpec(task=task, policy="oracle"), RunSpec(task=task, policy="oracle", outline_refinement=False)
        write_json_atomic(path, summarize(on, [], _task_of(on).sha256))
        assert json.loads(path.read_text())["config"]["outline_refinement"] is True
        assert load_results(path, on, _task_of(on)) == []
        old = json.loads(path.read_text())
        del old["config"]["outline_refinement"]  # written before the refinement: it planned with the raw estimate
        path.write_text(json.dumps(old))
        if applies:
            with pytest.raises(ConfigError, match="outline_refinement: False in the file, True now"):
                load_results(path, on, _task_of(on))
        else:
            assert load_results(path, on, _task_of(on)) == []  # the refinement never acts on it
        assert load_results(path, off, _task_of(off)) == []


@pytest.mark.slow
def test_a_turned_estimate_fails_without_the_refinement_and_succeeds_with_it():
    """The network alone reads seed 20's plug 40 deg off under the realistic sensor: the grasp misses. The refined
    estimate puts the pins in. The success check is the physical one in both."""
    from simassembly.eval.trial import execute_prediction, predict, setup_trial
    from simassembly.policies import make_policy
    from simassembly.sim.sensor import get_sensor
    from simassembly.tasks.refinement import RefinementConfig

    task, policy = get_task("plug"), make_policy("twobytwo", task="plug")
    outcomes = {}
    for refine in (False, True):
        setup = setup_trial(task, 20)
        pred = predict(setup, policy, get_sensor("realistic"))
        r = execute_prediction(setup, "twobytwo", pred, refinement_config=RefinementConfig(outline=refine))
        outcomes[refine] = r
    assert outcomes[False].pred_err_a_deg == outcomes[True].pred_err_a_deg > 20.0  # the policy's own error, both ways
    assert not outcomes[False].success and np.isnan(outcomes[False].outline_turn_deg)
    assert outcomes[True].success and abs(outcomes[True].outline_turn_deg) > 20.0


def _task_of(spec):
    from simassembly.tasks import get_task

    return get_task(spec.task)
