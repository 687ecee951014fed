"""The compliant search insertion (plug): it finds holes a few mm off the estimate, and only those."""

from __future__ import annotations

import dataclasses

import pytest
from offset_policy import AOffsetPolicy, BOffsetPolicy

from simassembly.control.insertion import GuardedInsertion, InsertionOutcome
from simassembly.control.planner import PlannerConfig, plan_assembly
from simassembly.control.trajectory import Phase, Segment
from simassembly.errors import ConfigError
from simassembly.eval.trial import run_trial, setup_trial
from simassembly.tasks import InsertionSpec, get_task, load_task_file

pytestmark = pytest.mark.slow


def test_search_finds_a_hole_the_straight_insertion_misses():
    task = get_task("plug")
    assert task.insertion.search_radius > 0
    off = [0.0, 0.003, -0.003]  # 4.2 mm in the wall plane: far more than the 0.3-0.6 mm hole clearance
    with_search = run_trial(task, BOffsetPolicy(off), seed=2)
    assert with_search.success, with_search.detail
    line, spiral = InsertionOutcome.from_json(with_search.insertion).steps
    assert line.strategy == "straight" and line.gave_up == "contact"  # met the wall off the holes
    assert spiral.strategy == "spiral" and spiral.went_in and spiral.where > 0.0 and spiral.push is not None
    assert spiral.advance >= 0.75 * InsertionOutcome.from_json(with_search.insertion).contact_to_seat  # verified depth
    assert "in after" in with_search.detail and f"{1000 * spiral.advance:.1f} mm past the contact" in with_search.detail
    straight = run_trial(dataclasses.replace(task, insertion=InsertionSpec()), BOffsetPolicy(off), seed=2)
    assert not straight.success and straight.failure == "pins_not_inserted", straight.detail


def test_a_plug_farther_back_in_the_hand_is_pushed_home_past_the_estimated_seat():
    """A's estimate 6 mm towards its pins: the tips enter the holes untouched and reach the estimated seat 6 mm
    short (pins 57-67% in, under the 70% the check asks); the spiral pattern then pushes on until A stalls home."""
    task = get_task("plug")
    r = run_trial(task, AOffsetPolicy([0.0, -0.006, 0.0]), seed=2)
    assert r.success, r.detail
    (line,) = InsertionOutcome.from_json(r.insertion).steps  # no search: the tips went in untouched
    assert line.strategy == "straight" and line.went_in and line.push == "stall" and line.gave_up is None
    assert 4.0 < 1000 * line.past_seat < 8.0, r.insertion  # it went on by about the offset, no more
    assert "straight in, no contact before the seat; push stalled (home)" in r.detail, r.detail


def test_the_plan_ends_in_one_guarded_insertion_step_only_with_a_search_radius():
    """The search step owns insert, release and retreat; without a search radius they are three plain segments."""
    task = get_task("plug")
    setup = setup_trial(task, 2)
    s = setup.scene
    q0 = s.data.qpos[s.robot_ids.arm_qpos_adr].copy()
    cfg = PlannerConfig(retreat_distance=0.08)
    search = plan_assembly(task, setup.pair, s.pose_a(), s.pose_b(), q0, cfg)
    last = search.steps[-1]
    assert isinstance(last, GuardedInsertion) and last.phases == (Phase.INSERT, Phase.RELEASE, Phase.RETREAT)
    assert last.retreat_distance == cfg.retreat_distance and last.radius == task.insertion.search_radius
    assert all(isinstance(x, Segment) for x in search.steps[:-1])
    straight = plan_assembly(dataclasses.replace(task, insertion=InsertionSpec()), setup.pair, s.pose_a(), s.pose_b(), q0, cfg)
    assert all(isinstance(x, Segment) for x in straight.steps)
    assert [x.phase for x in straight.steps] == list(Phase)
    assert straight.duration == pytest.approx(search.duration)  # same planned segments, grouped differently


def test_search_gives_up_beyond_its_radius():
    task = get_task("plug")
    r = run_trial(task, BOffsetPolicy([0.0, 0.0, -0.02]), seed=2)  # 20 mm: outside the 9 mm search
    # it gives up on the face, or its pushes on false entries shove A out of (or back in) the hand, so a push
    # that the TCP's travel calls "in" left the pins short: never a success, and the detail says it searched
    assert not r.success and r.failure in ("pins_not_inserted", "dropped"), r.detail
    spiral = InsertionOutcome.from_json(r.insertion).final
    assert spiral.strategy == "spiral" and spiral.tries >= 1, r.insertion
    # it gave up, or the arm's own travel called an entry "in" after false ones (A pushed back in the hand) with the
    # pins short: the typed outcome is the arm's belief, the physical check above the truth
    assert spiral.gave_up in ("radius", "false_entries", "ik") or (spiral.went_in and spiral.false_entries > 0), r.insertion
    assert "search" in r.detail and f"({spiral.false_entries} false entries)" in r.detail, r.detail


def test_insertion_section_is_validated(tmp_path):
    src = get_task("plug").path.read_text()
    bad = tmp_path / "plug.toml"
    bad.write_text(src.replace("search_pitch_mm = 0.8", "search_pitch_mm = 0.8\nspeed = 3"))
    with pytest.raises(ConfigError, match="insertion.speed.*search_pitch_mm, search_radius_mm"):
        load_task_file(bad)
    bad.write_text(src.replace("search_pitch_mm = 0.8", "search_pitch_mm = 0"))
    with pytest.raises(ConfigError, match="search_pitch_mm = 0"):
        load_task_file(bad)
