"""The files that ship inside the installed package: task files, the robot model, checkpoints, the CI baseline.

In the repository they live at the top level (``tasks/``, ``assets/``, ``policies/``), their one
source; ``simassembly/data/`` links to them, so an editable checkout and a built wheel (which copies
them in as package data) resolve them the same way, from whatever folder a command runs in
(docs/design.md, "Packaging"). Only file-system installs are supported (no zip imports).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def data_path(*parts: str) -> Path:
    """Path of a shipped file or folder, e.g. ``data_path("tasks")``."""
    return Path(str(files(__name__).joinpath(*parts)))


def tasks_dir() -> Path:
    """The shipped task files (``tasks/*.toml`` in the repository)."""
    return data_path("tasks")


def policies_dir() -> Path:
    """The shipped checkpoints and model cards (``policies/`` in the repository)."""
    return data_path("policies")


def robot_xml() -> Path:
    """The UR5e + 2F-85 MJCF (``assets/ur5e_robotiq/ur5e_robotiq.xml`` in the repository)."""
    return data_path("assets", "ur5e_robotiq", "ur5e_robotiq.xml")


def success_baseline() -> Path:
    """The success-rate gate's baseline (``python -m simassembly.regress``)."""
    return data_path("success_baseline.json")
