"""simassembly: the 2BY2 robot-assembly experiment in MuJoCo (UR5e + Robotiq 2F-85)."""

import os as _os

# Offscreen rendering (perception, video) on a headless machine: EGL unless the user chose a backend.
# MuJoCo reads MUJOCO_GL when it is first imported, so this runs before any module imports mujoco.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
