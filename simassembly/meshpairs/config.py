"""A pair folder's optional ``pair.toml``: what the user gives instead of letting it be derived, validated completely.

Every key is optional (docs/guides/own_objects.md, "Mesh pairs")::

    unit = "mm"                  # m | cm | mm | in: the mesh files' unit (default m), or
    scale = 0.001                # the factor from file units to metres (not both)
    mount = "table"              # table: B stands free on the table; wall: B is fixed on a wall (default: derived)
    start = "table"              # how A starts: table | stand (default: derived)
    insertion_axis = [0, 0, -1]  # the direction A moves to assemble, file frame (default: derived)

    [a]                          # and [b]: each part
    name = "lid"
    mass = 0.06                  # [kg], or
    density = 800.0              # [kg/m^3] (default 500)
    friction = 0.8
    color = [0.2, 0.4, 0.8, 1.0] # RGBA in 0..1
    symmetry = "none"            # or {axis = [0, 0, 1], order = 0} (0: continuous, n >= 2: n-fold), or a list of
                                 # them; axes in the file frame, through the part's centre of mass (default: derived)

    [tolerances]                 # tighten the task's success tolerances for this pair
    seat_mm = 3.0                # A at most this far out of its seat along the insertion axis
    max_translation_mm = 5.0
    max_rotation_deg = 5.0

:func:`read_pair_config` checks types, ranges and keys and reports every problem at once (unknown keys with the
valid ones, bad values by name) in one :class:`~simassembly.errors.ConfigError`.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .units import UNITS


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string, every quote, backslash and control character escaped (by ``tomli_w``): the
    one way the tools write a name a user chose (a folder, a task) into a TOML file they make."""
    import tomli_w

    return tomli_w.dumps({"v": str(text)})[len("v = "):].rstrip("\n")


CONFIG_NAME = "pair.toml"
MOUNTS = ("table", "wall")  # as tasks.spec.MOUNTS
STARTS = ("table", "stand")
TOP_KEYS = ("unit", "scale", "mount", "start", "insertion_axis", "a", "b", "tolerances")
PART_KEYS = ("name", "mass", "density", "friction", "color", "symmetry")
TOLERANCE_KEYS = ("seat_mm", "max_translation_mm", "max_rotation_deg")


@dataclass(frozen=True)
class SymmetrySpec:
    """A given symmetry: generators (unit axis in the file frame through the part's centre of mass, order: 0 for
    continuous, n >= 2 for n-fold); no generators means none."""

    generators: tuple[tuple[tuple[float, float, float], int], ...] = ()


@dataclass(frozen=True)
class PartConfig:
    """What ``[a]`` or ``[b]`` gives; None = derive (or the default)."""

    name: str | None = None
    mass: float | None = None  # [kg]
    density: float | None = None  # [kg/m^3]
    friction: float | None = None
    color: tuple[float, float, float, float] | None = None
    symmetry: SymmetrySpec | None = None


@dataclass(frozen=True)
class PairConfig:
    """A validated ``pair.toml`` (all None/empty when the folder has none); ``sha256`` of its bytes (or of nothing)."""

    unit: str | None = None
    scale: float | None = None
    mount: str | None = None
    start: str | None = None
    insertion_axis: tuple[float, float, float] | None = None
    a: PartConfig = PartConfig()
    b: PartConfig = PartConfig()
    seat_tolerance: float | None = None  # [m]
    max_translation: float | None = None  # [m]
    max_rotation: float | None = None  # [rad]
    sha256: str = hashlib.sha256(b"").hexdigest()

    def given(self) -> dict[str, object]:
        """The keys the file set (for a report of given vs derived), flattened as ``a.mass``."""
        out: dict[str, object] = {}
        for key in ("unit", "scale", "mount", "start", "insertion_axis", "seat_tolerance", "max_translation", "max_rotation"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        for part in ("a", "b"):
            pc: PartConfig = getattr(self, part)
            for key in PART_KEYS:
                if getattr(pc, key) is not None:
                    out[f"{part}.{key}"] = getattr(pc, key)
        return out


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _vector(v: object) -> tuple[float, float, float] | None:
    if isinstance(v, list) and len(v) == 3 and all(_is_number(x) for x in v):
        n = math.sqrt(sum(float(x) ** 2 for x in v))
        if n > 0:
            return (float(v[0]) / n, float(v[1]) / n, float(v[2]) / n)
    return None


def _symmetry(v: object, key: str, errors: list[str]) -> SymmetrySpec | None:
    if v == "none":
        return SymmetrySpec(())
    items = v if isinstance(v, list) else [v]
    gens = []
    for item in items:
        if not isinstance(item, dict):
            errors.append(f"{key} = {v!r}: expected \"none\", {{axis = [x, y, z], order = n}} or a list of those")
            return None
        extra = sorted(set(item) - {"axis", "order"})
        if extra:
            errors.append(f"{key}.{extra[0]} is not a valid key; valid: axis, order")
        axis = _vector(item.get("axis"))
        order = item.get("order")
        if axis is None:
            errors.append(f"{key}.axis = {item.get('axis')!r}: expected a non-zero [x, y, z]")
        if not (isinstance(order, int) and not isinstance(order, bool) and (order == 0 or 2 <= order <= 64)):
            errors.append(f"{key}.order = {order!r}: expected 0 (continuous) or an integer 2..64")
        elif axis is not None:
            gens.append((axis, int(order)))
    if sum(1 for _, n in gens if n == 0) > 1:
        errors.append(f"{key}: at most one continuous axis (order = 0)")
    return SymmetrySpec(tuple(gens))


def _part(raw: object, key: str, errors: list[str]) -> PartConfig:
    if not isinstance(raw, dict):
        errors.append(f"[{key}] must be a table, got {raw!r}")
        return PartConfig()
    extra = sorted(set(raw) - set(PART_KEYS))
    if extra:
        errors.append(f"{key}.{', '.join(extra)}: not valid keys; valid: {', '.join(PART_KEYS)}")
    out: dict[str, object] = {}
    if "name" in raw:
        if isinstance(raw["name"], str) and raw["name"].isidentifier():
            out["name"] = raw["name"]
        else:
            errors.append(f"{key}.name = {raw['name']!r}: expected an identifier (letters, digits, _)")
    for k, lo, hi, unit in (("mass", 0.0, 50.0, "kg"), ("density", 0.0, 25000.0, "kg/m^3"), ("friction", 0.0, 5.0, "")):
        if k in raw:
            v = raw[k]
            if _is_number(v) and lo < float(v) <= hi:
                out[k] = float(v)
            else:
                errors.append(f"{key}.{k} = {v!r}: expected a number in ({lo:g}, {hi:g}]{' ' + unit if unit else ''}")
    if "mass" in out and "density" in out:
        errors.append(f"{key}: give mass or density, not both")
    if "color" in raw:
        c = raw["color"]
        if isinstance(c, list) and len(c) in (3, 4) and all(_is_number(x) and 0 <= float(x) <= 1 for x in c):
            out["color"] = tuple(float(x) for x in c) + ((1.0,) if len(c) == 3 else ())
        else:
            errors.append(f"{key}.color = {c!r}: expected [r, g, b] or [r, g, b, a] in 0..1")
    if "symmetry" in raw:
        out["symmetry"] = _symmetry(raw["symmetry"], f"{key}.symmetry", errors)
    return PartConfig(**out)  # type: ignore[arg-type]


def parse_pair_config(text: str, where: str) -> PairConfig:
    """The config of a ``pair.toml`` text; ConfigError lists every problem found, naming ``where``."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: cannot read: {exc}") from exc
    errors: list[str] = []
    extra = sorted(set(raw) - set(TOP_KEYS))
    if extra:
        errors.append(f"{', '.join(extra)}: not valid keys; valid: {', '.join(TOP_KEYS)}")
    out: dict[str, object] = {}
    if "unit" in raw:
        if raw["unit"] in UNITS:
            out["unit"] = raw["unit"]
        else:
            errors.append(f"unit = {raw['unit']!r}; valid: {', '.join(UNITS)}")
    if "scale" in raw:
        if _is_number(raw["scale"]) and 1e-6 <= float(raw["scale"]) <= 1e3:  # micrometres to kilometres per unit
            out["scale"] = float(raw["scale"])
        else:
            errors.append(f"scale = {raw['scale']!r}: expected a number in 1e-06..1000 (file units -> metres)")
    if "unit" in raw and "scale" in raw:
        errors.append("give unit or scale, not both")
    for k, choices in (("mount", MOUNTS), ("start", STARTS)):
        if k in raw:
            if raw[k] in choices:
                out[k] = raw[k]
            else:
                errors.append(f"{k} = {raw[k]!r}; valid: {', '.join(choices)}")
    if "insertion_axis" in raw:
        axis = _vector(raw["insertion_axis"])
        if axis is None:
            errors.append(f"insertion_axis = {raw['insertion_axis']!r}: expected a non-zero [x, y, z]")
        out["insertion_axis"] = axis
    for part in ("a", "b"):
        if part in raw:
            out[part] = _part(raw[part], part, errors)
    if "tolerances" in raw:
        tol = raw["tolerances"]
        if not isinstance(tol, dict):
            errors.append(f"[tolerances] must be a table, got {tol!r}")
        else:
            extra = sorted(set(tol) - set(TOLERANCE_KEYS))
            if extra:
                errors.append(f"tolerances.{', '.join(extra)}: not valid keys; valid: {', '.join(TOLERANCE_KEYS)}")
            for k, field, scale, hi in (("seat_mm", "seat_tolerance", 1e-3, 50.0), ("max_translation_mm", "max_translation", 1e-3, 100.0),
                                        ("max_rotation_deg", "max_rotation", math.pi / 180, 90.0)):
                if k in tol:
                    v = tol[k]
                    if _is_number(v) and 0 < float(v) <= hi:
                        out[field] = float(v) * scale
                    else:
                        errors.append(f"tolerances.{k} = {v!r}: expected a number in (0, {hi:g}]")
    if errors:
        raise ConfigError(f"{where}: {len(errors)} problem{'s' if len(errors) > 1 else ''}: " + "; ".join(errors))
    return PairConfig(**out, sha256=hashlib.sha256(text.encode()).hexdigest())  # type: ignore[arg-type]


def read_pair_config(folder: Path) -> PairConfig:
    """``folder/pair.toml`` validated, or the empty config when there is none."""
    path = Path(folder) / CONFIG_NAME
    if not path.exists():
        return PairConfig()
    try:
        text = path.read_bytes().decode()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from exc
    return parse_pair_config(text, str(path))


def symmetry_generators(spec: SymmetrySpec) -> list[tuple[np.ndarray, int]]:
    """A given symmetry's generators as (unit axis array, order)."""
    return [(np.asarray(a, float), n) for a, n in spec.generators]
