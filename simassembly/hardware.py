"""Dimensions of the Robotiq 2F-85 that code on every floor needs: the one home of these numbers.

Pair generators place grasps with them (no simulator needed), the planner caps openings at the
stroke, the robot model (``sim/robot.py``) agrees with them (``tests/test_robot.py`` measures the
stroke in the compiled model). Metres.
"""

from __future__ import annotations

import numpy as np

GRIPPER_MAX_OPENING = 0.085  # [m] the 2F-85's stroke: pads' inner faces apart when fully open (datasheet)
PAD_LENGTH = 0.0375  # [m] a pad along the approach axis (TCP z)
PAD_WIDTH = 0.022  # [m] a pad across the approach, perpendicular to the closing line (TCP x)
PAD_HALF_LENGTH = 0.5 * PAD_LENGTH
PAD_HALF_WIDTH = 0.5 * PAD_WIDTH

GRIPPER_JOINT_CLOSED = 0.8  # [rad] the finger joint at ctrl 255, fully closed (ctrl maps linearly onto the joint target)

# The fingers' kinematics from the robot model, at 17 finger-joint angles from open to closed (the mimic joints at
# their coupled values); tests/test_robot.py regenerates both tables from the compiled model.
OPENING_TABLE_JOINT = np.linspace(0.0, GRIPPER_JOINT_CLOSED, 17)  # [rad]
# the pad gap [m]: the pads' inner faces apart, nothing between
OPENING_TABLE_GAP = np.array([
    0.086012, 0.081619, 0.077050, 0.072315, 0.067427, 0.062397, 0.057238, 0.051963, 0.046585,
    0.041118, 0.035575, 0.029970, 0.024317, 0.018631, 0.012925, 0.007214, 0.001511,
])  # fmt: skip
# the pads' centre along the TCP's z (approach) axis [m]: the 2F-85's fingers swing on an arc, so opening from a
# 35 mm grip moves the pads back towards the wrist
OPENING_TABLE_PAD_Z = np.array([
    -0.012180, -0.010350, -0.008640, -0.007040, -0.005560, -0.004210, -0.002980, -0.001890, -0.000930,
    -0.000100, 0.000590, 0.001140, 0.001540, 0.001810, 0.001930, 0.001920, 0.001750,
])  # fmt: skip
