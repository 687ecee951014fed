"""Dimensions of the Robotiq 2F-85 that code on every floor needs: the one home of these numbers.

Pair generators place grasps with them (no simulator needed), the planner caps openings at the
stroke, the robot model (``sim/robot.py``) agrees with them (``tests/test_robot.py`` measures the
stroke in the compiled model). Metres.
"""

from __future__ import annotations

GRIPPER_MAX_OPENING = 0.085  # [m] the 2F-85's stroke: pads' inner faces apart when fully open (datasheet)
PAD_LENGTH = 0.0375  # [m] a pad along the approach axis (TCP z)
PAD_WIDTH = 0.022  # [m] a pad across the approach, perpendicular to the closing line (TCP x)
PAD_HALF_LENGTH = 0.5 * PAD_LENGTH
PAD_HALF_WIDTH = 0.5 * PAD_WIDTH
