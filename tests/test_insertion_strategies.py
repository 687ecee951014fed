"""The insertion strategies behind one protocol (simassembly/control/insertion/): the registry, the typed outcome
and its round trip, the prose rendered from it, and the jam recoveries' choice of turn on a scripted arm."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from simassembly.control.insertion import (
    GIVE_UP_REASONS,
    Contact,
    InsertionOutcome,
    InsertionStrategy,
    Move,
    Pivot,
    Roll,
    SearchConfig,
    StrategyOutcome,
    Tilt,
    get_strategy,
    strategy_names,
)
from simassembly.errors import ConfigError, UnknownNameError
from simassembly.tasks.spec import SEARCH_PATTERNS


def test_every_search_pattern_a_task_file_may_name_is_a_registered_strategy():
    assert set(strategy_names(search_patterns_only=True)) == set(SEARCH_PATTERNS)
    for name in strategy_names():
        cls = get_strategy(name)
        assert issubclass(cls, InsertionStrategy) and cls.name == name
    with pytest.raises(UnknownNameError, match="spiral"):  # an unknown name lists the valid ones
        get_strategy("corkscrew")


def test_an_outcome_survives_its_json_round_trip_and_bad_fields_are_refused():
    roll = StrategyOutcome("roll", False, tries=6, advance=0.004, turn_deg=-4.0, push="stall")
    spiral = StrategyOutcome("spiral", True, tries=3, where=0.0021, advance=0.0093, push="stall", elapsed=1.25,
                             false_entries=2, recoveries=(roll,))
    out = InsertionOutcome((StrategyOutcome("straight", False, tries=1, advance=0.0, past_seat=-0.011, gave_up="contact"),
                            spiral), contact_to_seat=0.011)
    back = InsertionOutcome.from_json(out.to_json())
    assert back.final.recoveries[0].turn_deg == -4.0 and back.final.false_entries == 2
    assert back.note == out.note and back.went_in
    assert math.isnan(InsertionOutcome.from_json(InsertionOutcome((StrategyOutcome("seek", True, travel=0.02),)).to_json())
                      .final.advance)  # NaN travels as null
    bad = out.to_json()
    bad["steps"][1]["tries"] = -1
    with pytest.raises(ConfigError, match=r"steps\[1\]\.tries"):
        InsertionOutcome.from_json(bad)
    bad = out.to_json()
    bad["steps"][0]["depth"] = 1.0
    with pytest.raises(ConfigError, match="unknown field 'depth'"):
        InsertionOutcome.from_json(bad)
    with pytest.raises(ConfigError, match="gave_up='bored'"):
        StrategyOutcome("spiral", False, gave_up="bored")
    assert "bored" not in GIVE_UP_REASONS


def test_the_prose_is_rendered_from_the_typed_fields():
    spiral = StrategyOutcome("spiral", True, tries=1, where=0.0021, advance=0.0093, push="stall", elapsed=1.25,
                             recoveries=(StrategyOutcome("roll", False, tries=6, turn_deg=-4.0),
                                         StrategyOutcome("pivot", True, tries=2, turn_deg=3.0)))
    line = StrategyOutcome("straight", False, tries=1, advance=0.0, past_seat=-0.011, gave_up="contact")
    assert str(InsertionOutcome((line, spiral))) == (
        "insertion: in after 1.2 s of search at 2.1 mm from the contact point (0 false entries); push stalled (home), "
        "rocked (deepest at -4 deg about the axis), pivoted (+3 deg), 9.3 mm past the contact")
    seated = StrategyOutcome("straight", True, tries=1, advance=0.0, past_seat=-0.0004)
    assert InsertionOutcome((seated,)).note == "seated on the straight line (0.4 mm short of the estimate)"
    gave_up = StrategyOutcome("spiral", False, where=0.009, elapsed=4.0, false_entries=11, gave_up="false_entries")
    assert InsertionOutcome((line, gave_up)).note.endswith("11 false entries): gave up, A would slip in the hand")
    unstable = StrategyOutcome("roll", False, unstable="nan qacc", unstable_while="while rocking")
    assert InsertionOutcome((line, unstable), unstable="nan qacc", unstable_while="while rocking").note == "unstable while rocking"


@dataclass
class _ScriptedMotion:
    """An arm whose depth after a turn-and-push is scripted per turn [deg] (0 before any turn)."""

    depth_after: dict[float, float]
    cfg: SearchConfig = SearchConfig()
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    T_world_tcp_seat: np.ndarray = field(default_factory=lambda: np.eye(4))
    seat_depth: float = 0.010
    turns: list[float] = field(default_factory=list)

    def depth(self) -> float:
        return self.depth_after.get(self.turns[-1] if self.turns else 0.0, self.depth_after[0.0])

    def normals(self):
        return np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])

    def roll_and_push(self, angle, R, about=None) -> Move:
        self.turns.append(round(math.degrees(angle), 6))
        return Move(None, "stall")

    def pivot_and_push(self, angle, about) -> Move:
        return self.roll_and_push(angle, None, about)


CONTACT = Contact(np.zeros(3), 0.0)  # seat 10 mm past it: an entry verifies at 7.5 mm


def test_roll_tries_every_turn_and_ends_at_the_deepest():
    m = _ScriptedMotion({0.0: 0.005, 2.0: 0.0052, -2.0: 0.007, 4.0: 0.006, -4.0: 0.0065, 6.0: 0.005, -6.0: 0.004})
    out = Roll().run(m, CONTACT)
    assert m.turns == [2.0, -2.0, 4.0, -4.0, 6.0, -6.0, -2.0]  # all six, then back to the deepest
    assert out.turn_deg == -2.0 and out.advance == pytest.approx(0.007) and out.tries == 6
    none_deeper = _ScriptedMotion({0.0: 0.005})
    assert Roll().run(none_deeper, CONTACT).turn_deg == 0.0 and none_deeper.turns[-1] == 0.0  # back to level


def test_pivot_stops_at_the_first_turn_that_verifies_and_otherwise_ends_at_the_deepest():
    m = _ScriptedMotion({0.0: 0.005, 3.0: 0.006, -3.0: 0.008})
    out = Pivot().run(m, CONTACT)
    assert m.turns == [3.0, 3.0, -3.0] and out.went_in and out.turn_deg == -3.0 and out.gave_up is None
    m = _ScriptedMotion({0.0: 0.005, -6.0: 0.0062})
    out = Pivot().run(m, CONTACT)
    assert len(m.turns) == 9 and m.turns[-1] == -6.0 and out.turn_deg == -6.0 and out.gave_up == "no_deeper"
    flat = _ScriptedMotion({0.0: 0.005})
    out = Pivot().run(flat, CONTACT)
    assert out.turn_deg is None and len(flat.turns) == 8 and Pivot.describe(out) == "pivoted (none went deeper)"


def test_tilt_returns_level_when_no_tilt_goes_deeper():
    m = _ScriptedMotion({0.0: 0.004, 3.0: 0.0042})  # +0.2 mm: under rock_gain, not deeper
    out = Tilt().run(m, CONTACT)
    assert m.turns[-1] == 0.0 and out.turn_deg == 0.0 and Tilt.describe(out) == "level (no tilt went deeper)"
