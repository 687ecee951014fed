"""The registry of task families: the modules of this package, and the families installed packages add.

:func:`register_family` is the decorator a family class wears where it is defined (ManiSkill's
``register_env`` pattern); :func:`get_family` imports this package's modules once, so a new
``families/<name>.py`` is found with no edit anywhere else (docs/guides/own_objects.md, "Adding a family").
Registration checks the class: a name, unique shape keys, ``Features`` and ``Criteria``
dataclasses, and both methods implemented.

A family from outside the package is an entry point of the group ``simassembly.families``
(:data:`ENTRY_POINT_GROUP`) whose name is the family's name and whose value is its :class:`Family`
subclass, ``module:Class``::

    [project.entry-points."simassembly.families"]
    widget = "widget_pkg.family:Widget"     # Widget.name == "widget"

It is imported when its name is first looked up and registered as a built-in is (decorating the class
with :func:`register_family` as well does no harm). A plugin that does not import, names something
other than a Family subclass of that name, fails registration's checks or takes a built-in's name is a
:class:`ConfigError` naming its entry point and distribution, at every lookup of its name; the family
it would have replaced is not used meanwhile. Its task files come through ``simassembly.tasks``
(:mod:`simassembly.tasks`).
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from collections.abc import Mapping, Sequence

import numpy as np

from .. import plugins
from ..errors import ConfigError, UnknownNameError
from ..hardware import GRIPPER_MAX_OPENING
from .base import Family, ObjectPair

ENTRY_POINT_GROUP = plugins.FAMILIES_GROUP
_FAMILIES: dict[str, Family] = {}
_HELPER_MODULES = frozenset({"base", "collision", "primitives", "registry"})  # modules that define no family
_discovered = False


def register_family(cls: type[Family]) -> type[Family]:
    """Class decorator: validate a :class:`Family` subclass and register one instance under ``cls.name``."""
    where = f"{cls.__module__}.{cls.__qualname__}"
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        raise ConfigError(f"family {where}: `name` must be an identifier string, got {name!r}")
    keys = getattr(cls, "shape_keys", None)
    if not isinstance(keys, tuple) or not all(isinstance(k, str) for k in keys) or len(set(keys)) != len(keys):
        raise ConfigError(f"family {name!r}: `shape_keys` must be a tuple of distinct names, got {keys!r}")
    for attr in ("Features", "Criteria"):
        if not dataclasses.is_dataclass(getattr(cls, attr, None)):
            raise ConfigError(f"family {name!r}: `{attr}` must be a dataclass")
    missing = sorted(getattr(cls, "__abstractmethods__", ()))
    if missing:
        raise ConfigError(f"family {name!r} ({where}) does not implement {', '.join(missing)}: "
                          "every family needs its generator and its physical success predicate")
    if name in _FAMILIES and type(_FAMILIES[name]) is not cls:
        raise ConfigError(f"family {name!r} is defined twice: {type(_FAMILIES[name]).__module__} and {cls.__module__}")
    _FAMILIES[name] = cls()
    return cls


def _discover() -> None:
    global _discovered
    if _discovered:
        return
    package = __name__.rsplit(".", 1)[0]
    for info in pkgutil.iter_modules(importlib.import_module(package).__path__):
        if info.name not in _HELPER_MODULES and not info.name.startswith("_"):
            importlib.import_module(f"{package}.{info.name}")
    _discovered = True


def _is_builtin(name: str) -> bool:
    return name in _FAMILIES and type(_FAMILIES[name]).__module__.startswith(__name__.rsplit(".", 1)[0] + ".")


def _load_plugin(name: str) -> Family:
    """The family of the installed entry point ``name``, imported and registered on first use."""
    ep = plugins.single("family", name, plugins.entry_points(ENTRY_POINT_GROUP)[name])
    if _is_builtin(name):
        raise ConfigError(f"family {name!r}: {plugins.describe(ep)} takes the name of the built-in family of "
                          f"{type(_FAMILIES[name]).__module__}; the plugin must name its family otherwise")
    if name in _FAMILIES and _FAMILIES[name].__class__.__module__ == ep.module:
        return _FAMILIES[name]

    def check(obj: object) -> str | None:
        if not (isinstance(obj, type) and issubclass(obj, Family)):
            return f"names a {type(obj).__name__}, not a simassembly.families.Family subclass (expected module:Class)"
        if getattr(obj, "name", None) != name:
            return f"names {obj.__qualname__}, whose name is {getattr(obj, 'name', None)!r}: the entry point's name must be the family's"
        return None

    cls = plugins.load("family", ep, check)
    try:
        register_family(cls)  # type: ignore[arg-type]
    except ConfigError as exc:
        raise ConfigError(f"family {name!r}: {plugins.describe(ep)} does not register: {exc}") from None
    return _FAMILIES[name]


def family_names() -> list[str]:
    """Every family: the package's and the installed plugins' (these by their entry points' names, not imported)."""
    _discover()
    return sorted(set(_FAMILIES) | set(plugins.entry_points(ENTRY_POINT_GROUP)))


def get_family(name: str) -> Family:
    """The family registered as ``name`` (a plugin's is imported now); an unknown name lists the valid ones."""
    _discover()
    if name in plugins.entry_points(ENTRY_POINT_GROUP):
        return _load_plugin(name)
    if name not in _FAMILIES:
        raise UnknownNameError("family", name, family_names())
    return _FAMILIES[name]


MAX_SHAPE_VALUE = 5.0  # a shape key's largest value: metres (a part the 85 mm gripper holds) or a ratio


def check_shape_ranges(family: Family, ranges: Mapping[str, Sequence[float]]) -> dict[str, tuple[float, float]]:
    """``ranges`` validated against ``family.shape_keys``: every key given, none unknown, finite, 0 <= lo <= hi.

    Returns the ranges in ``shape_keys`` order; :class:`ConfigError` names the key and lists the valid ones.
    """
    valid = ", ".join(family.shape_keys)
    unknown = sorted(set(ranges) - set(family.shape_keys))
    if unknown:
        raise ConfigError(f"family {family.name!r}: unknown shape key {unknown[0]!r}; valid keys: {valid}")
    missing = [k for k in family.shape_keys if k not in ranges]
    if missing:
        raise ConfigError(f"family {family.name!r}: shape key {missing[0]!r} has no range; "
                          f"the task file's [shape] must give all of: {valid}")
    out = {}
    for key in family.shape_keys:
        rng = ranges[key]
        try:
            lo, hi = (float(v) for v in rng)  # type: ignore[union-attr]
            if any(isinstance(v, bool) for v in rng):  # type: ignore[union-attr]
                raise TypeError
        except (TypeError, ValueError):
            raise ConfigError(f"family {family.name!r}: shape range {key!r} must be [lo, hi] numbers, got {rng!r}") from None
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi or lo < 0.0 or hi > MAX_SHAPE_VALUE:
            raise ConfigError(f"family {family.name!r}: shape range {key!r} must be finite with 0 <= lo <= hi <= "
                              f"{MAX_SHAPE_VALUE:g}, got {[lo, hi]}")
        out[key] = (lo, hi)
    return out


def sample_shape_params(family: Family, ranges: Mapping[str, Sequence[float]], shape_seed: int) -> dict[str, float]:
    """One value per shape key, uniform in its range, from ``default_rng(shape_seed)``.

    Keys are drawn in ``family.shape_keys`` order and each takes exactly one uniform, so narrowing
    one range never changes another key's value.
    """
    checked = check_shape_ranges(family, ranges)
    u = np.random.default_rng(shape_seed).random(len(checked))
    return {k: lo + (hi - lo) * float(ui) for (k, (lo, hi)), ui in zip(checked.items(), u, strict=True)}


def check_pair(pair: ObjectPair) -> None:
    """Raise :class:`ConfigError` unless ``pair`` is one a scene can be built from: finite, watertight parts of
    positive volume and mass, convex collision pieces, a grasp within the 2F-85's stroke, a rest pose, a unit
    insertion axis, and A and B not overlapping when assembled."""
    from .primitives import intersection_volume

    where = f"family pair {pair.task!r} (shape seed {pair.shape_seed})"
    for part in (pair.a, pair.b, *(r.stand for r in pair.rest_poses if r.stand is not None)):
        m = part.mesh
        if not np.all(np.isfinite(m.vertices)) or not m.is_watertight or not m.volume > 0:
            raise ConfigError(f"{where}: part {part.name!r} is not a finite watertight solid of positive volume")
        if not part.mass > 0:
            raise ConfigError(f"{where}: part {part.name!r} has mass {part.mass!r}; expected > 0 kg")
        pieces = part.collision or ()
        for piece in pieces:
            if not (piece.is_watertight and piece.is_convex and piece.volume > 0):
                raise ConfigError(f"{where}: a collision piece of {part.name!r} is not a convex solid")
        # exact pieces partition the part; decomposed hulls overlap a little: a factor of 2 either way is garbage
        if pieces and not 0.5 <= sum(pc.volume for pc in pieces) / m.volume <= 2.0:
            raise ConfigError(f"{where}: the collision pieces of {part.name!r} hold {sum(pc.volume for pc in pieces) * 1e6:.1f} cm^3, "
                              f"its mesh {m.volume * 1e6:.1f} cm^3: the shape parameters do not make this part")
    if not pair.grasps or not all(0 < g.width <= GRIPPER_MAX_OPENING for g in pair.grasps):
        raise ConfigError(f"{where}: needs a grasp of width in (0, {GRIPPER_MAX_OPENING * 1000:.0f} mm], "
                          f"got {[round(g.width * 1000, 1) for g in pair.grasps]} mm")
    if not pair.rest_poses:
        raise ConfigError(f"{where}: has no rest pose for A")
    if abs(float(np.linalg.norm(pair.insertion_axis)) - 1.0) > 1e-6:
        raise ConfigError(f"{where}: insertion axis {pair.insertion_axis} is not a unit vector")
    overlap = intersection_volume(pair.a.mesh, pair.b.mesh)
    if overlap > 1e-7:  # 100 mm^3: assembled parts touch, they do not interpenetrate
        raise ConfigError(f"{where}: A and B overlap by {overlap * 1e9:.0f} mm^3 in the assembled pose")


def generate_pair(family: str, shape_seed: int, ranges: Mapping[str, Sequence[float]], task: str | None = None) -> ObjectPair:
    """The pair of ``family`` for ``shape_seed`` with its shape drawn from ``ranges``, labelled ``task``."""
    if isinstance(shape_seed, bool) or not isinstance(shape_seed, (int, np.integer)) or shape_seed < 0:
        raise ConfigError(f"shape_seed must be a non-negative int, got {shape_seed!r}")
    fam = get_family(family)
    pair = fam.generate(sample_shape_params(fam, ranges, int(shape_seed)), int(shape_seed))
    if not isinstance(pair.features, fam.Features):
        raise ConfigError(f"family {family!r}: generate() must set features to a {fam.Features.__name__}, "
                          f"got {type(pair.features).__name__}")
    return dataclasses.replace(pair, task=task or family, shape_seed=int(shape_seed))
