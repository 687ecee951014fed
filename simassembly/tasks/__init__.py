"""Tasks: ``<name>.toml`` files read into frozen :class:`TaskSpec`\\ s, and the registry of tasks by name.

A task file declares its family and the family's shape-parameter ranges, the train/test split of
shape seeds, the initial-pose ranges and the success tolerances (docs/guides/own_objects.md, "Task files").
The registered tasks are the files of the folder ``$SIMASSEMBLY_TASKS_DIR`` if set, else the task
files shipped in the package, plus those of installed plugins; a new ``<name>.toml`` there is a new
task. :func:`get_task` validates the file completely and reads it once per process (an edit mid-run
does not change the run; a run hands its spec, not its name, to worker processes).

A plugin distribution ships task files (for its own family, say) in one of its packages and names
that package in the entry-point group ``simassembly.tasks`` (:data:`ENTRY_POINT_GROUP`); the entry
point's name only labels it::

    [project.entry-points."simassembly.tasks"]
    widget = "widget_pkg.tasks"              # widget_pkg/tasks/__init__.py beside widget.toml, ...

Every ``*.toml`` directly in that package's folder is a task named by its stem. A task name that two
sources define (the tasks folder and a plugin, or two plugins) is a :class:`ConfigError` naming both.

``get_task("some/where/widget.toml")``: a name ending in ``.toml`` is a path to a task file anywhere,
read and validated as a registered one is. Its name is its stem (the loader holds the file's ``name``
to it), which must not be a registered task's unless the path is that task's own file; once read, the
task answers to its name for the rest of the process, so a command may pass ``spec.name`` around.
"""

from __future__ import annotations

import os
from importlib.resources import files as package_files
from pathlib import Path
from types import ModuleType

from .. import plugins
from ..data import tasks_dir as shipped_tasks_dir
from ..errors import ConfigError, UnknownNameError
from .loader import load_task_file, parse_task
from .spec import MOUNTS, InitialPoseSpec, InsertionSpec, PhysicsSpec, Range, SuccessSpec, TaskSpec

TASKS_DIR_ENV = "SIMASSEMBLY_TASKS_DIR"
ENTRY_POINT_GROUP = plugins.TASKS_GROUP
TASK_FILE_SUFFIX = ".toml"  # a --task value ending in this is a path, not a name
PATH_CHOICE = "PATH.toml (a task file)"  # how a path is listed among the valid names

__all__ = ["ENTRY_POINT_GROUP", "MOUNTS", "TASKS_DIR_ENV", "InitialPoseSpec", "InsertionSpec", "PhysicsSpec", "Range",
           "SuccessSpec", "TaskSpec", "get_task", "is_task_path", "known_task_names", "load_task_file", "parse_task",
           "task_choices", "task_names", "tasks_dir"]

_LOADED: dict[tuple[str, str], TaskSpec] = {}
_BY_PATH: dict[str, TaskSpec] = {}  # tasks read from a path (not registered), by name, for the rest of the process


def tasks_dir() -> Path:
    """Folder of task files: ``$SIMASSEMBLY_TASKS_DIR`` or the shipped ones."""
    env = os.environ.get(TASKS_DIR_ENV)
    return Path(env) if env else shipped_tasks_dir()


def _plugin_folder(ep) -> Path:
    """The folder of the package a ``simassembly.tasks`` entry point names."""

    def check(obj: object) -> str | None:
        if not isinstance(obj, ModuleType) or not hasattr(obj, "__path__"):
            return f"names a {type(obj).__name__}, not a package (expected the package that holds the *.toml task files)"
        folder = package_files(obj)
        if not isinstance(folder, Path) or not folder.is_dir():
            return f"names the package {obj.__name__}, which is not a folder of files (a regular package installed as files)"
        if not any(folder.glob(f"*{TASK_FILE_SUFFIX}")):
            return f"names the package {obj.__name__}, whose folder {str(folder)!r} holds no *{TASK_FILE_SUFFIX} task file"
        return None

    return package_files(plugins.load("task folder", ep, check))  # type: ignore[arg-type, return-value]


def _sources() -> dict[str, tuple[Path, str]]:
    """Every registered task: name -> (its file, where it comes from)."""
    folder = tasks_dir()
    if not folder.is_dir():
        why = f"${TASKS_DIR_ENV} = {os.environ[TASKS_DIR_ENV]!r}" if os.environ.get(TASKS_DIR_ENV) else "the shipped task folder"
        raise ConfigError(f"tasks folder {str(folder)!r} ({why}) does not exist or is not a folder")
    out = {p.stem: (p, f"the tasks folder {str(folder)!r}") for p in sorted(folder.glob(f"*{TASK_FILE_SUFFIX}"))}
    for eps in plugins.entry_points(ENTRY_POINT_GROUP).values():
        for ep in eps:
            for p in sorted(_plugin_folder(ep).glob(f"*{TASK_FILE_SUFFIX}")):
                if p.stem in out:
                    raise ConfigError(f"task {p.stem!r} is defined twice: {out[p.stem][0]} ({out[p.stem][1]}) and {p} "
                                      f"({plugins.describe(ep)}); a plugin must name its task files otherwise")
                out[p.stem] = (p, plugins.describe(ep))
    return out


def _task_files() -> dict[str, Path]:
    return {name: path for name, (path, _) in _sources().items()}


def task_names() -> list[str]:
    """Every registered task (file stems): the tasks folder's and the installed plugins'."""
    return sorted(_task_files())


def task_choices() -> str:
    """The registered tasks as a ``--help`` text; a broken task source is named here and raised by the lookup itself,
    so building a command's help never fails."""
    try:
        return ", ".join(task_names())
    except ConfigError as exc:
        return f"(cannot list them: {exc})"


def known_task_names() -> list[str]:
    """The registered tasks and the task files this process has read by path: every name :func:`get_task` accepts."""
    return sorted({*_task_files(), *_BY_PATH})


def is_task_path(name: object) -> bool:
    """True when ``name`` (a ``--task`` value) is a path to a task file rather than a task's name."""
    return isinstance(name, str) and name.endswith(TASK_FILE_SUFFIX)


def _cached(path: Path, name: str) -> TaskSpec:
    key = (str(path.resolve()), name)
    if key not in _LOADED:
        _LOADED[key] = load_task_file(path)
    return _LOADED[key]


def _get_task_file(path: Path, files: dict[str, Path]) -> TaskSpec:
    if not path.is_file():
        raise ConfigError(f"task file {str(path)!r}: {'is not a file' if path.exists() else 'no such file'} "
                          f"(a --task ending in {TASK_FILE_SUFFIX} is a path; the registered tasks: {', '.join(sorted(files))})")
    name = path.stem
    for other in (files.get(name), _BY_PATH[name].path if name in _BY_PATH else None):
        if other is not None and other.resolve() != path.resolve():
            raise ConfigError(f"task file {str(path)!r}: its name {name!r} (the file's stem) is already the task of {other}; "
                              "rename the file")
    spec = _cached(path, name)
    if name not in files:
        _BY_PATH[name] = spec
    return spec


def get_task(name: str) -> TaskSpec:
    """The task registered under ``name`` (its file stem), or of the task file at ``name`` if it ends in ``.toml``;
    validated and probed; an unknown name lists the valid ones."""
    files = _task_files()
    if is_task_path(name):
        return _get_task_file(Path(name), files)
    if name in files:
        return _cached(files[name], name)
    if name in _BY_PATH:
        return _BY_PATH[name]
    if not files:
        why = f"${TASKS_DIR_ENV} = {os.environ[TASKS_DIR_ENV]!r}" if os.environ.get(TASKS_DIR_ENV) else "the shipped task folder"
        raise ConfigError(f"unknown task {name!r}: the tasks folder {str(tasks_dir())!r} ({why}) holds no *{TASK_FILE_SUFFIX} "
                          f"task file and no installed plugin adds one; give the path of a task file (--task PATH.toml)")
    raise UnknownNameError("task", name, [*files, *_BY_PATH, PATH_CHOICE])
