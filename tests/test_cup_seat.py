"""The cup's compliant, guarded place: the lid is lowered under force guard and pecked over a spiral
until its lip drops inside the rim (control/insertion/peck.py, ``search_pattern = "peck"``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from offset_policy import BOffsetPolicy

from simassembly.control.insertion import InsertionOutcome, SearchConfig, search_points
from simassembly.errors import ConfigError, UnknownNameError
from simassembly.eval.trial import run_trial
from simassembly.policies.oracle import OraclePolicy
from simassembly.tasks import InsertionSpec, get_task, load_task_file
from simassembly.tasks.spec import SEARCH_PATTERNS


# ----------------------------------------------------------------------------- fast: pure logic, validation
def test_search_points_cover_the_disc_nearest_first():
    radius, pitch = 0.012, 0.003
    pts = search_points(radius, pitch)
    assert np.allclose(pts[0], 0.0)  # the first try is where A touched
    r = np.hypot(pts[:, 0], pts[:, 1])
    assert r.max() <= radius and np.all(np.diff(r) >= 0)  # out to the radius, nearest first
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert steps.max() <= 1.1 * pitch and steps.min() >= 0.5 * pitch  # ~pitch apart along the spiral
    g = np.stack(np.meshgrid(np.linspace(-radius, radius, 61), np.linspace(-radius, radius, 61)), -1).reshape(-1, 2)
    g = g[np.hypot(g[:, 0], g[:, 1]) <= radius]
    gap = np.min(np.linalg.norm(g[:, None, :] - pts[None, :, :], axis=2), axis=1)
    assert gap.max() < 1.2 * pitch  # no hole in the pattern wider than the pitch
    assert len(search_points(0.0, pitch)) == 1
    with pytest.raises(ValueError, match="pitch"):
        search_points(radius, 0.0)


def test_insertion_spec_validates_its_values():
    assert InsertionSpec().search_pattern == "spiral" and set(SEARCH_PATTERNS) == {"spiral", "peck"}
    with pytest.raises(UnknownNameError, match="'zigzag'.*peck, spiral"):
        InsertionSpec(search_radius=0.01, search_pattern="zigzag")
    with pytest.raises(ConfigError, match="search_radius 0.2 m: must be in 0..0.05"):
        InsertionSpec(search_radius=0.2)
    with pytest.raises(ConfigError, match=r"search_pitch 0.0 m: must be in 0.0001..0.05 m"):
        InsertionSpec(search_pitch=0.0)


def test_cup_task_file_asks_for_the_peck_place_and_bad_patterns_are_refused(tmp_path):
    cup = get_task("cup")
    assert cup.insertion.search_pattern == "peck" and cup.insertion.search_radius == pytest.approx(0.012)
    assert get_task("plug").insertion.search_pattern == "spiral"  # the plug keeps its sliding spiral
    src = cup.path.read_text()
    bad = tmp_path / "cup.toml"
    bad.write_text(src.replace('search_pattern = "peck"', 'search_pattern = "wiggle"'))
    with pytest.raises(ConfigError, match="cup.toml.*'wiggle'.*valid choices: peck, spiral"):
        load_task_file(bad)
    bad.write_text(src.replace('search_pattern = "peck"', "search_pattern = 2"))
    with pytest.raises(ConfigError, match="search_pattern '2'"):
        load_task_file(bad)


# ----------------------------------------------------------------------------- slow: robot trials
@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_peck_seats_a_lid_the_straight_place_leaves_on_the_rim(seed):
    """7 mm off the cup's axis along world x, far beyond the 1.5-2.5 mm lip clearance and beyond the 4-7 mm
    (depending on the direction) a stiffly lowered lid still centres itself from: only the search seats it."""
    task = get_task("cup")
    off = [0.007, 0.0, 0.0]
    peck = run_trial(task, BOffsetPolicy(off), seed=seed)
    assert peck.success, peck.detail
    line, search = InsertionOutcome.from_json(peck.insertion).steps
    assert line.gave_up == "contact" and search.strategy == "peck" and search.went_in and search.tries >= 1
    assert 0.0 < search.where <= task.insertion.search_radius and search.advance >= SearchConfig().entry_advance
    assert "in at peck" in peck.detail
    straight = run_trial(dataclasses.replace(task, insertion=InsertionSpec()), BOffsetPolicy(off), seed=seed)
    assert not straight.success and straight.failure == "lid_not_seated", straight.detail


@pytest.mark.slow
def test_a_lid_far_beyond_the_search_radius_fails_the_physical_check():
    task = get_task("cup")
    r = run_trial(task, BOffsetPolicy([0.03, 0.0, 0.0]), seed=0)  # 30 mm: outside the 12 mm search
    assert not r.success and r.failure == "lid_not_seated", r.detail
    peck = InsertionOutcome.from_json(r.insertion).final
    assert peck.strategy == "peck" and not peck.went_in and peck.gave_up == "radius", r.insertion
    assert "found no opening" in r.detail
    assert r.t_err_mm > 10.0


@pytest.mark.slow
@pytest.mark.parametrize("task_name", ["flower", "bread", "plug"])
def test_other_tasks_oracle_unaffected(task_name):
    task = get_task(task_name)
    assert task.insertion.search_pattern == "spiral"
    for seed in (0, 1):
        r = run_trial(task, OraclePolicy(), seed=seed)
        assert r.success, (seed, r.detail)
