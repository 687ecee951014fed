"""simassembly: the 2BY2 robot-assembly experiment in MuJoCo (UR5e + Robotiq 2F-85).

``simassembly.evaluate(policy, tasks=[...], trials=10)`` runs trials from Python (``api.py``); the commands are
``python -m simassembly.<command>`` (``python -m simassembly.run --help``).
"""

import os as _os

# Offscreen rendering (perception, video) on a headless machine: EGL unless the user chose a backend.
# MuJoCo reads MUJOCO_GL when it is first imported, so this runs before any module imports mujoco.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

#: A MUJOCO_GL value MuJoCo would refuse at import (it raises before any front end could say why).
#: It is set aside here and refused by every command's preflight (``sim/renderer.check_gl_env``), which
#: names it and the valid choices; nothing renders with the stand-in.
MUJOCO_GL_REJECTED: str | None = None
if _os.environ.get("MUJOCO_GL", "").strip().lower() not in ("", "egl", "osmesa", "glfw", "glx", "disable", "disabled",
                                                           "off", "false", "0"):
    MUJOCO_GL_REJECTED = _os.environ["MUJOCO_GL"]
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"

__all__ = ["Evaluation", "evaluate", "__version__"]


def __getattr__(name: str):
    # the API (api.py) imports the simulator: loaded on first use, so `import simassembly` stays cheap
    if name in ("evaluate", "Evaluation"):
        import importlib

        # by name: every submodule imports this package first, so the API is reached only once they are loaded
        return getattr(importlib.import_module("simassembly.api"), name)
    raise AttributeError(f"module 'simassembly' has no attribute {name!r}")
