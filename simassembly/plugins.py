"""Entry points of installed packages: read once per group, loaded by name, every failure a named :class:`ConfigError`.

The groups an installed distribution may declare in its ``pyproject.toml`` (each registry's module says what the
value must be):

* ``simassembly.policies``: a policy factory (:mod:`simassembly.policies.registry`);
* ``simassembly.families``: a :class:`~simassembly.families.Family` subclass (:mod:`simassembly.families.registry`);
* ``simassembly.sensors``: a :class:`~simassembly.sim.sensor.SensorPreset` (:mod:`simassembly.sim.sensor`);
* ``simassembly.tasks``: a package holding ``*.toml`` task files (:mod:`simassembly.tasks`).

A plugin is named in every message as ``entry point 'NAME = VALUE' of distribution DIST``, so a user knows which
package to fix or uninstall. Reading a group's metadata imports nothing; a plugin's code runs only when one of its
names is looked up.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable

from .errors import ConfigError

FAMILIES_GROUP = "simassembly.families"
SENSORS_GROUP = "simassembly.sensors"
TASKS_GROUP = "simassembly.tasks"

_CACHE: dict[str, dict[str, tuple[importlib.metadata.EntryPoint, ...]]] = {}


def describe(ep: importlib.metadata.EntryPoint) -> str:
    """``entry point 'NAME = VALUE' of distribution DIST`` (the group is the reader's context)."""
    dist = getattr(ep, "dist", None)  # None for an entry point made by hand
    return f"entry point '{ep.name} = {ep.value}' ({ep.group}) of distribution {getattr(dist, 'name', None) or '(unknown)'}"


def entry_points(group: str) -> dict[str, tuple[importlib.metadata.EntryPoint, ...]]:
    """The group's entry points by name, read from the installed metadata once per process (a name that several
    distributions declare keeps all of them: :func:`single` refuses it where it is used)."""
    if group not in _CACHE:
        by_name: dict[str, list[importlib.metadata.EntryPoint]] = {}
        seen = set()
        for ep in importlib.metadata.entry_points(group=group):
            key = (getattr(getattr(ep, "dist", None), "name", None), ep.name, ep.value)
            if key not in seen:  # one distribution found twice (on two sys.path entries) is one plugin
                seen.add(key)
                by_name.setdefault(ep.name, []).append(ep)
        _CACHE[group] = {n: tuple(eps) for n, eps in sorted(by_name.items())}
    return _CACHE[group]


def forget(group: str | None = None) -> None:
    """Read ``group`` (every group: None) again at its next lookup: for tests, and after installing a package."""
    if group is None:
        _CACHE.clear()
    else:
        _CACHE.pop(group, None)


def single(kind: str, name: str, eps: tuple[importlib.metadata.EntryPoint, ...]) -> importlib.metadata.EntryPoint:
    """The one entry point that defines ``name``; two distributions defining it is an error naming both."""
    if len(eps) > 1:
        raise ConfigError(f"{kind} {name!r}: {len(eps)} installed plugins define it: {'; '.join(describe(ep) for ep in eps)}; "
                          "uninstall all but one")
    return eps[0]


def load(kind: str, ep: importlib.metadata.EntryPoint, check: Callable[[object], str | None]) -> object:
    """The object ``ep`` names, imported; ``check(obj)`` returns what is wrong with it, or None. A plugin that fails
    to import or names the wrong thing is a :class:`ConfigError` naming the entry point, its distribution and why."""
    try:
        obj = ep.load()
    except Exception as exc:  # a broken plugin names itself; it must not crash the run with its own traceback
        raise ConfigError(f"{kind} {ep.name!r}: {describe(ep)} does not load: {type(exc).__name__}: {exc}") from None
    problem = check(obj)
    if problem:
        raise ConfigError(f"{kind} {ep.name!r}: {describe(ep)} {problem}")
    return obj
