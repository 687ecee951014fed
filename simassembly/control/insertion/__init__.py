"""Compliant, guarded insertion: the peg-in-hole routines a real arm runs, as small strategies.

Used for tasks whose ``[insertion]`` table asks for a guarded insertion (a search radius, or a seek depth):
the plug's 0.3-0.6 mm hole clearance is far tighter than any pose estimate from depth cameras, and a lid must
be felt onto its rim. The planner then ends its plan with one :class:`GuardedInsertion` step, which owns the
insert, release and retreat phases. Sensing is the robot's own (:class:`~simassembly.control.arm.Arm`): joint
encoders and forward kinematics, no simulator state about A or B.

Modules, each importing only those listed before it:

* ``config``: :class:`SearchConfig`, the settings every strategy shares;
* ``motion``: :class:`InsertionMotion`, the moves strategies are made of (guarded lines, pushes, turns, release);
* ``base``: the :class:`InsertionStrategy` protocol, its registry (:func:`get_strategy`), and what the insertion
  did, as data (:class:`StrategyOutcome`, :class:`InsertionOutcome`);
* ``straight``, ``seek``, ``turns`` (roll, pivot, tilt), ``spiral``, ``peck``: one strategy each;
* ``guarded``: :class:`GuardedInsertion`, the plan step that strings them together.
"""

from .base import (
                   GIVE_UP_REASONS,
                   PUSH_ENDS,
                   Contact,
                   InsertionOutcome,
                   InsertionStrategy,
                   StrategyOutcome,
                   get_strategy,
                   register_strategy,
                   strategy_names,
)
from .config import SearchConfig
from .guarded import GuardedInsertion
from .motion import InsertionMotion, Move
from .peck import Peck, search_points
from .seek import Seek
from .spiral import EntryGuard, Spiral
from .straight import Straight
from .turns import Pivot, Roll, Tilt, TurnRecovery

__all__ = [
    "GIVE_UP_REASONS", "PUSH_ENDS", "Contact", "EntryGuard", "GuardedInsertion", "InsertionMotion", "InsertionOutcome",
    "InsertionStrategy", "Move", "Peck", "Pivot", "Roll", "SearchConfig", "Seek", "Spiral", "Straight", "StrategyOutcome",
    "Tilt", "TurnRecovery", "get_strategy", "register_strategy", "search_points", "strategy_names",
]
