"""The furthest stage a trial reached: a graded outcome, in the spirit of the NIST assembly task boards.

A success is ``assembled``; a failure says how far the robot got before it went wrong. The stages, in
order, and what each one means (the first ones from the executor's completed phases, which already
passed its failure monitors; the last ones from the physical check):

============  ====================================================================================
``none``      no plan was executed: the policy failed or planning found no feasible motion
``planned``   a plan ran, but the gripper did not close on A (a fault before or at CLOSE)
``grasped``   CLOSE done, and the pads closed on something (the missed-grasp monitor passed)
``lifted``    LIFT done, and A rose with the hand
``carried``   TRANSIT done without a drop: A is above B
``aligned``   DESCEND done without a drop: A is at the pre-insert pose, ready to insert
``inserted``  INSERT done without a gross drop (for a guarded insertion: it ended at the seat)
``released``  RELEASE and RETREAT done, the scene settled without instability, and the check's release
              test passed (the pads are open and off A)
``settled``   A also came to rest (the check's speed test passed); the pose or the family's predicate failed
``assembled`` the trial succeeded
============  ====================================================================================
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum

from ..control.trajectory import Phase


class Stage(StrEnum):
    """Furthest stage of one trial, in order (see the module's table)."""

    NONE = "none"
    PLANNED = "planned"
    GRASPED = "grasped"
    LIFTED = "lifted"
    CARRIED = "carried"
    ALIGNED = "aligned"
    INSERTED = "inserted"
    RELEASED = "released"
    SETTLED = "settled"
    ASSEMBLED = "assembled"


#: The stage names, in order.
STAGES: tuple[str, ...] = tuple(s.value for s in Stage)

# the stage each completed phase reaches, in plan order
_PHASE_STAGES = ((Phase.CLOSE, Stage.GRASPED), (Phase.LIFT, Stage.LIFTED), (Phase.TRANSIT, Stage.CARRIED),
                 (Phase.DESCEND, Stage.ALIGNED), (Phase.INSERT, Stage.INSERTED))
_RELEASE_PHASES = (Phase.RELEASE, Phase.RETREAT)
NOT_RELEASED, NOT_SETTLED = "not_released", "not_settled"  # the check's failures before its pose test


def execution_stage(phases_done: Iterable[Phase]) -> Stage:
    """The stage an executed plan reached from its completed phases alone (``planned`` .. ``inserted``)."""
    done = set(phases_done)
    stage = Stage.PLANNED
    for phase, reached in _PHASE_STAGES:
        if phase not in done:
            break
        stage = reached
    return stage


def trial_stage(phases_done: Iterable[Phase], checked: bool, check_failure: str | None = None,
                success: bool = False) -> Stage:
    """Furthest stage of an executed trial.

    ``phases_done``: the executor's completed phases; ``checked``: execution and settling ended without
    a failure, so :func:`~simassembly.eval.checks.check_trial` ran, with ``check_failure`` (None when it
    passed) and ``success``. A trial that was never executed is :attr:`Stage.NONE` (not derived here).
    """
    done = list(phases_done)
    stage = execution_stage(done)
    if not checked or stage is not Stage.INSERTED or not all(p in done for p in _RELEASE_PHASES):
        return stage
    if check_failure == NOT_RELEASED:
        return Stage.INSERTED
    if check_failure == NOT_SETTLED:
        return Stage.RELEASED
    return Stage.ASSEMBLED if success else Stage.SETTLED


def stage_counts(stages: Iterable[str]) -> dict[str, int]:
    """Number of trials per furthest stage, every stage in order (zeros included)."""
    counts = dict.fromkeys(STAGES, 0)
    for s in stages:
        counts[s] += 1
    return counts
