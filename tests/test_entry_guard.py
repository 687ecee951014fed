"""The spiral search's entry test and its config: fast, no physics."""

from __future__ import annotations

import pytest

from simassembly.control.insertion import EntryGuard, SearchConfig
from simassembly.errors import ConfigError


def test_an_entry_is_the_tcp_past_the_contact_by_the_entry_advance():
    g = EntryGuard(contact_depth=0.100, entry_advance=0.0015, rearm_travel=0.0015)
    assert not g.entered(0.1010) and not g.entered(0.1015)  # pressed into the face: not yet in
    assert g.entered(0.1016)


def test_after_a_false_entry_the_same_sunk_tips_do_not_count_until_the_spiral_moved_on():
    g = EntryGuard(contact_depth=0.100, entry_advance=0.0015, rearm_travel=0.0015)
    sunk = 0.1025  # where the last push stalled: still deeper than the entry depth
    assert g.entered(sunk)
    g.false_entry()
    for _ in range(14):  # 1.4 mm of spiral path
        g.travelled(0.0001)
        assert not g.entered(sunk)
    g.travelled(0.0002)
    assert g.entered(sunk)  # 1.6 mm on: a new place, a new try
    assert not g.entered(0.1005)  # and a shallow TCP is still no entry


def test_a_zero_rearm_travel_counts_the_next_tick():
    g = EntryGuard(contact_depth=0.0, entry_advance=0.001, rearm_travel=0.0)
    g.false_entry()
    assert g.entered(0.002)


@pytest.mark.parametrize("field, value, message", [
    ("rearm_travel", -0.001, "rearm_travel=-0.001 m: must be >= 0"),
    ("max_false_entries", -1, "max_false_entries=-1: must be an integer >= 0"),
    ("max_false_entries", 2.5, "max_false_entries=2.5"),
    ("ik_every", 0, "ik_every=0: must be an integer >= 1"),
    ("speed", 0.0, "speed=0.0: must be > 0"),
    ("stiffness_scale", -0.2, "stiffness_scale=-0.2"),
])
def test_search_config_rejects_bad_values(field, value, message):
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        SearchConfig(**{field: value})
