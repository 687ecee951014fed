"""Tasks: ``<name>.toml`` files read into frozen :class:`TaskSpec`\\ s, and the registry of tasks by name.

A task file declares its family and the family's shape-parameter ranges, the train/test split of
shape seeds, the initial-pose ranges and the success tolerances (docs/guides/own_objects.md, "Task files").
The folder is ``$SIMASSEMBLY_TASKS_DIR`` if set, else the task files shipped in the package; a
new ``<name>.toml`` there is a new task. :func:`get_task` validates the file completely and
reads it once per process (an edit mid-run does not change the run; a run hands its spec, not
its name, to worker processes).
"""

from __future__ import annotations

import os
from pathlib import Path

from ..data import tasks_dir as shipped_tasks_dir
from ..errors import ConfigError, UnknownNameError
from .loader import load_task_file, parse_task
from .spec import MOUNTS, InitialPoseSpec, InsertionSpec, PhysicsSpec, Range, SuccessSpec, TaskSpec

TASKS_DIR_ENV = "SIMASSEMBLY_TASKS_DIR"

__all__ = ["MOUNTS", "TASKS_DIR_ENV", "InitialPoseSpec", "InsertionSpec", "PhysicsSpec", "Range", "SuccessSpec", "TaskSpec",
           "get_task", "load_task_file", "parse_task", "task_names", "tasks_dir"]

_LOADED: dict[tuple[str, str], TaskSpec] = {}


def tasks_dir() -> Path:
    """Folder of task files: ``$SIMASSEMBLY_TASKS_DIR`` or the shipped ones."""
    env = os.environ.get(TASKS_DIR_ENV)
    return Path(env) if env else shipped_tasks_dir()


def _task_files() -> dict[str, Path]:
    folder = tasks_dir()
    if not folder.is_dir():
        why = f"${TASKS_DIR_ENV} = {os.environ[TASKS_DIR_ENV]!r}" if os.environ.get(TASKS_DIR_ENV) else "the shipped task folder"
        raise ConfigError(f"tasks folder {str(folder)!r} ({why}) does not exist or is not a folder")
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def task_names() -> list[str]:
    """Every task in the tasks folder (file stems)."""
    return sorted(_task_files())


def get_task(name: str) -> TaskSpec:
    """The task registered under ``name`` (its file stem), validated and probed; lists the valid names otherwise."""
    files = _task_files()
    if name not in files:
        raise UnknownNameError("task", name, files)
    key = (str(files[name].resolve()), name)
    if key not in _LOADED:
        _LOADED[key] = load_task_file(files[name])
    return _LOADED[key]
