"""Read and validate one task file, completely, before anything runs (docs/design.md, "Task files").

Every value is checked for its type (no booleans for numbers), finiteness, sign and ``lo <= hi``;
every key must be known (the message lists the valid ones); the family must be registered and the
``[shape]`` table must give exactly its parameters; ``[success]`` must give the generic tolerances
and every threshold of the family's ``Criteria``. Then one pair (the first test shape) is generated
and one initial pose drawn, so a task that cannot produce a scene fails here, naming the file.
Units in the file: metres, with ``*_mm`` and ``*_deg`` keys in millimetres and degrees.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SimAssemblyError
from ..families import get_family
from ..families.registry import check_pair, check_shape_ranges
from .initial_pose import sample_initial_pose
from .spec import MOUNTS, InitialPoseSpec, InsertionSpec, PhysicsSpec, Range, SuccessSpec, TaskSpec

TOP_KEYS = ("name", "description", "family", "mount", "shape", "split", "initial_pose", "success", "physics", "insertion")
REQUIRED_KEYS = ("name", "family", "mount", "shape", "split", "success")
GENERIC_SUCCESS_KEYS = ("max_translation_mm", "max_rotation_deg", "settle_s")
INSERTION_KEYS = ("search_radius_mm", "search_pitch_mm")
_UNIT_SCALE = {"mm": 1e-3, "deg": math.pi / 180.0, "": 1.0}


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(v: object, key: str, where: str, *, positive: bool = False, non_negative: bool = False) -> float:
    if not _is_number(v) or not math.isfinite(v):  # type: ignore[arg-type]
        raise ConfigError(f"{where}: {key} = {v!r}: expected a finite number")
    x = float(v)  # type: ignore[arg-type]
    if positive and x <= 0:
        raise ConfigError(f"{where}: {key} = {v!r}: expected a positive number")
    if non_negative and x < 0:
        raise ConfigError(f"{where}: {key} = {v!r}: expected a number >= 0")
    return x


def _range(value: object, key: str, where: str) -> Range:
    if _is_number(value):
        x = _number(value, key, where)
        return (x, x)
    if isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value):
        lo, hi = (_number(v, key, where) for v in value)
        if lo > hi:
            raise ConfigError(f"{where}: {key} = {value}: lower bound above upper bound")
        return (lo, hi)
    raise ConfigError(f"{where}: {key} = {value!r}: expected a number or [lo, hi]")


def _table(raw: dict, key: str, where: str) -> dict:
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: [{key}] must be a table, got {value!r}")
    return dict(value)


def _unknown(section: str, given: dict, valid: tuple[str, ...] | list[str], where: str) -> None:
    extra = sorted(set(given) - set(valid))
    if extra:
        raise ConfigError(f"{where}: {section}.{extra[0]} is not a valid key; valid: {', '.join(sorted(valid)) or '(none)'}")


def _seed_range(value: object, key: str, where: str) -> range:
    if (isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            and 0 <= value[0] < value[1]):
        return range(value[0], value[1])
    raise ConfigError(f"{where}: split.{key} = {value!r}: expected [start, stop) integers with 0 <= start < stop")


def unit_keys(cls: type) -> dict[str, tuple[str, float]]:
    """A criteria dataclass's task-file keys -> (field name, scale to SI): ``seat_tolerance`` with
    ``metadata["unit"] == "mm"`` is written ``seat_tolerance_mm``."""
    out = {}
    for f in dataclasses.fields(cls):
        unit = f.metadata.get("unit", "")
        if unit not in _UNIT_SCALE:
            raise ConfigError(f"{cls.__name__}.{f.name}: unit {unit!r}; valid: mm, deg or none")
        out[f"{f.name}_{unit}" if unit else f.name] = (f.name, _UNIT_SCALE[unit])
    return out


def _success(raw: dict, criteria_cls: type, family: str, where: str) -> SuccessSpec:
    succ = _table(raw, "success", where)
    crit_keys = unit_keys(criteria_cls)
    valid = list(GENERIC_SUCCESS_KEYS) + list(crit_keys)
    _unknown("success", succ, valid, where)
    missing = [k for k in valid if k not in succ]
    if missing:
        raise ConfigError(f"{where}: success.{missing[0]} is missing; family {family!r} needs: {', '.join(valid)}")
    vals = {k: _number(v, f"success.{k}", where, positive=k != "settle_s", non_negative=True) for k, v in succ.items()}
    for k, v in vals.items():
        if k.endswith("fraction") and v > 1.0:
            raise ConfigError(f"{where}: success.{k} = {v!r}: a fraction must be in (0, 1]")
    criteria = criteria_cls(**{name: vals[key] * scale for key, (name, scale) in crit_keys.items()})
    return SuccessSpec(max_translation=vals["max_translation_mm"] / 1000.0, max_rotation=math.radians(vals["max_rotation_deg"]),
                       settle_time=vals["settle_s"], criteria=criteria)


def _initial_pose(raw: dict, where: str) -> InitialPoseSpec:
    fields = {f.name for f in dataclasses.fields(InitialPoseSpec)}
    kwargs: dict[str, object] = {}
    for k, v in _table(raw, "initial_pose", where).items():
        name = k[:-4] if k.endswith("_deg") else k
        if name not in fields or (name == "wall_x") != (k == "wall_x"):
            raise ConfigError(f"{where}: initial_pose.{k} is not a valid key; valid: {', '.join(sorted(fields))} "
                              "(angles as <name>_deg)")
        if name == "wall_x":
            kwargs[name] = _number(v, f"initial_pose.{k}", where)
            continue
        lo, hi = _range(v, f"initial_pose.{k}", where)
        kwargs[name] = (math.radians(lo), math.radians(hi)) if k.endswith("_deg") else (lo, hi)
    return InitialPoseSpec(**kwargs)  # type: ignore[arg-type]


def _physics(raw: dict, where: str) -> PhysicsSpec:
    phys = _table(raw, "physics", where)
    _unknown("physics", phys, ("noslip_iterations",), where)
    noslip = phys.get("noslip_iterations", 0)
    if not isinstance(noslip, int) or isinstance(noslip, bool) or not 0 <= noslip <= 100:
        raise ConfigError(f"{where}: physics.noslip_iterations = {noslip!r}: expected an integer in 0..100")
    return PhysicsSpec(noslip_iterations=noslip)


def _insertion(raw: dict, where: str) -> InsertionSpec:
    ins = _table(raw, "insertion", where)
    _unknown("insertion", ins, INSERTION_KEYS, where)
    for k, v in ins.items():
        if not _is_number(v) or not 0 <= v <= 50 or (k == "search_pitch_mm" and v <= 0):
            raise ConfigError(f"{where}: insertion.{k} = {v!r}: expected a number of mm in 0..50 (pitch > 0)")
    return InsertionSpec(search_radius=float(ins.get("search_radius_mm", 0.0)) / 1000.0,
                         search_pitch=float(ins.get("search_pitch_mm", 1.0)) / 1000.0)


def parse_task(text: str, path: Path) -> TaskSpec:
    """The spec of a task file's text (no probe); every problem names the file and the key."""
    where = str(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: cannot read task file: {exc}") from exc
    _unknown("(top level)", raw, TOP_KEYS, where)
    for key in REQUIRED_KEYS:
        if key not in raw:
            raise ConfigError(f"{where}: missing required key {key!r}")
    for key in ("name", "family", "mount", "description"):
        if key in raw and not isinstance(raw[key], str):
            raise ConfigError(f"{where}: {key} = {raw[key]!r}: expected a string")
    if raw["name"] != path.stem:
        raise ConfigError(f"{where}: name = {raw['name']!r} does not match the file name {path.stem!r}")
    if raw["mount"] not in MOUNTS:
        raise ConfigError(f"{where}: mount = {raw['mount']!r}; valid choices: {', '.join(MOUNTS)}")
    try:
        family = get_family(raw["family"])
        shape = check_shape_ranges(family, _table(raw, "shape", where))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None

    split = _table(raw, "split", where)
    _unknown("split", split, ("train", "test"), where)
    train = _seed_range(split.get("train"), "train", where)
    test = _seed_range(split.get("test"), "test", where)
    if train.start < test.stop and test.start < train.stop:
        raise ConfigError(f"{where}: split.train {list(split['train'])} overlaps split.test {list(split['test'])}")
    return TaskSpec(
        name=raw["name"], description=raw.get("description", ""), family=family.name, mount=raw["mount"],
        shape_ranges=shape, train_seeds=train, test_seeds=test, success=_success(raw, family.Criteria, family.name, where),
        initial_pose=_initial_pose(raw, where), physics=_physics(raw, where), insertion=_insertion(raw, where),
        path=Path(path), sha256=hashlib.sha256(text.encode()).hexdigest(),
    )


def probe_task(spec: TaskSpec) -> None:
    """Generate the first test shape, check it (``families.registry.check_pair``) and draw one initial pose;
    ConfigError names the file if any of it fails."""
    try:
        pair = spec.make_pair(spec.test_seeds[0])
        check_pair(pair)
        sample_initial_pose(spec, pair, np.random.default_rng(0))
    except ConfigError as exc:
        raise ConfigError(f"{spec.path}: {exc}") from None
    except (SimAssemblyError, ValueError, ArithmeticError, IndexError) as exc:  # geometry that cannot be built
        raise ConfigError(f"{spec.path}: family {spec.family!r} cannot build a pair from this [shape] "
                          f"(shape seed {spec.test_seeds[0]}): {type(exc).__name__}: {exc}") from None


def load_task_file(path: Path, probe: bool = True) -> TaskSpec:
    """Read, validate and (``probe``) try out one task file."""
    path = Path(path)
    try:
        text = path.read_bytes().decode()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read task file: {exc}") from exc
    spec = parse_task(text, path)
    if probe:
        probe_task(spec)
    return spec
