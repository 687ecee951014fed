"""Read and validate one task file, completely, before anything runs (docs/guides/own_objects.md, "Task files").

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
from ..outputs import path_component
from .initial_pose import sample_initial_pose
from .spec import MOUNTS, InitialPoseSpec, InsertionSpec, PhysicsSpec, Range, SuccessSpec, TaskSpec

TOP_KEYS = ("name", "description", "family", "mount", "shape", "split", "initial_pose", "success", "physics", "insertion",
            "pairs")
REQUIRED_KEYS = ("name", "family", "mount", "shape", "split", "success")
GENERIC_SUCCESS_KEYS = ("max_translation_mm", "max_rotation_deg", "settle_s")
CONTACT_SUCCESS_KEYS = ("rests_on_b", "max_penetration_mm")  # optional, any task: A rests on B (eval/checks.py)
INSERTION_KEYS = ("search_radius_mm", "search_pitch_mm", "search_pattern", "seek_depth_mm")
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


CRITERIA_MAX = {"mm": 50.0, "deg": 45.0, "": 1.0}  # a family threshold's largest value as the file writes it (unitless: a fraction)


def criteria_unit(cls: type, name: str) -> str:
    """The unit (``mm``, ``deg`` or ``""``) of the criteria field ``name``."""
    return next(f.metadata.get("unit", "") for f in dataclasses.fields(cls) if f.name == name)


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


def _success(raw: dict, criteria_cls: type, family: str, where: str, defaults: dict | None = None) -> SuccessSpec:
    succ = {**(defaults or {}), **_table(raw, "success", where)}
    crit_keys = unit_keys(criteria_cls)
    valid = list(GENERIC_SUCCESS_KEYS) + list(crit_keys)
    _unknown("success", succ, valid + list(CONTACT_SUCCESS_KEYS), where)
    missing = [k for k in valid if k not in succ]
    if missing:
        raise ConfigError(f"{where}: success.{missing[0]} is missing; family {family!r} needs: {', '.join(valid)}")
    rests_on_b = succ.pop("rests_on_b", False)
    if not isinstance(rests_on_b, bool):
        raise ConfigError(f"{where}: success.rests_on_b = {rests_on_b!r}: expected true or false")
    penetration = _number(succ.pop("max_penetration_mm", 3.0), "success.max_penetration_mm", where, positive=True)
    vals = {k: _number(v, f"success.{k}", where, positive=k != "settle_s", non_negative=True) for k, v in succ.items()}
    for key, (name, _) in crit_keys.items():  # a family threshold past its physical range makes its check vacuous
        hi = CRITERIA_MAX[criteria_unit(criteria_cls, name)]
        if vals[key] > hi:
            raise ConfigError(f"{where}: success.{key} = {vals[key]:g}: must be in (0, {hi:g}]")
    criteria = criteria_cls(**{name: vals[key] * scale for key, (name, scale) in crit_keys.items()})
    try:
        return SuccessSpec(max_translation=vals["max_translation_mm"] / 1000.0, max_rotation=math.radians(vals["max_rotation_deg"]),
                           settle_time=vals["settle_s"], criteria=criteria, rests_on_b=rests_on_b,
                           max_penetration=penetration / 1000.0)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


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
    try:
        return InitialPoseSpec(**kwargs)  # type: ignore[arg-type]
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _physics(raw: dict, where: str) -> PhysicsSpec:
    phys = _table(raw, "physics", where)
    _unknown("physics", phys, ("noslip_iterations",), where)
    try:
        return PhysicsSpec(noslip_iterations=phys.get("noslip_iterations", 0))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _insertion(raw: dict, where: str) -> InsertionSpec:
    ins = _table(raw, "insertion", where)
    _unknown("insertion", ins, INSERTION_KEYS, where)
    for k, v in ins.items():
        if k != "search_pattern" and (not _is_number(v) or not 0 <= v <= 50 or (k == "search_pitch_mm" and v <= 0)):
            raise ConfigError(f"{where}: insertion.{k} = {v!r}: expected a number of mm in 0..50 (pitch > 0)")
    try:  # InsertionSpec validates search_pattern
        return InsertionSpec(search_radius=float(ins.get("search_radius_mm", 0.0)) / 1000.0,
                             search_pitch=float(ins.get("search_pitch_mm", 1.0)) / 1000.0,
                             search_pattern=ins.get("search_pattern", "spiral"),
                             seek_depth=float(ins.get("seek_depth_mm", 0.0)) / 1000.0)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _task_spec(where: str, **fields) -> TaskSpec:
    """``TaskSpec(**fields)``; its own refusals (the name) name the file."""
    try:
        return TaskSpec(**fields)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def parse_task(text: str, path: Path) -> TaskSpec:
    """The spec of a task file's text (no probe); every problem names the file and the key."""
    where = str(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: cannot read task file: {exc}") from exc
    _unknown("(top level)", raw, TOP_KEYS, where)
    if "pairs" in raw:  # a mesh task: its pairs come from folders, not a generator
        return parse_mesh_task(raw, path, text)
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
    return _task_spec(where,
        name=raw["name"], description=raw.get("description", ""), family=family.name, mount=raw["mount"],
        shape_ranges=shape, train_seeds=train, test_seeds=test, success=_success(raw, family.Criteria, family.name, where),
        initial_pose=_initial_pose(raw, where), physics=_physics(raw, where), insertion=_insertion(raw, where),
        path=Path(path), sha256=hashlib.sha256(text.encode()).hexdigest(),
    )


# ----------------------------------------------------------------------------- mesh tasks (docs/guides/own_objects.md, "Mesh pairs")
MESH_TOP_KEYS = ("name", "description", "family", "mount", "pairs", "split", "initial_pose", "success", "physics", "insertion")
PAIRS_FILE = "pairs.toml"  # a folder of pair folders' own task settings (every key of a mesh task file but pairs, family)
DEFAULT_MESH_SUCCESS = {"max_translation_mm": 10.0, "max_rotation_deg": 10.0, "settle_s": 1.0, "seat_tolerance_mm": 4.0,
                        "rests_on_b": True, "max_penetration_mm": 3.0}
DEFAULT_MESH_INITIAL_POSE = {  # as the procedural table (cup) and wall (plug) tasks
    "table": {"b_x": [0.50, 0.60], "b_y": [-0.30, -0.12], "b_yaw_deg": [-30, 30], "a_x": [0.38, 0.52], "a_y": [0.10, 0.28],
              "a_yaw_deg": [-60, 60]},
    "wall": {"wall_x": 0.72, "b_y": [-0.15, 0.05], "b_z": [0.12, 0.25], "b_roll_deg": [-20, 20], "a_x": [0.35, 0.50],
             "a_y": [0.12, 0.28], "a_yaw_deg": [-60, 60]},
}
TIGHT_FIT = 0.001  # [m] a probe pair with less sideways clearance gets the guarded search insertion and noslip, as plug
DEFAULT_TIGHT_FIT = ({"noslip_iterations": 10}, {"search_radius_mm": 9.0, "search_pitch_mm": 0.8})


def _mesh_split(split: dict, source, where: str) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(train, test) shape seeds of a mesh task: each a list of pair folder names, or [start, stop) indices into the
    sorted names; without test, every pair folder not in train."""
    _unknown("split", split, ("train", "test"), where)
    out = {}
    for key in ("train", "test"):
        v = split.get(key)
        if v is None:
            out[key] = None
        elif isinstance(v, list) and all(isinstance(x, str) for x in v):
            twice = sorted({x for x in v if v.count(x) > 1})
            if twice:  # one pair counted twice would weigh its trials double
                raise ConfigError(f"{where}: split.{key} lists {', '.join(map(repr, twice[:5]))} more than once")
            out[key] = tuple(source.index(x) for x in v)
        elif isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v) \
                and 0 <= v[0] < v[1] <= len(source.names):
            out[key] = tuple(range(v[0], v[1]))
        else:
            raise ConfigError(f"{where}: split.{key} = {v!r}: expected a list of pair folder names or [start, stop) with "
                              f"0 <= start < stop <= {len(source.names)}")
    train = out["train"] or ()
    test = out["test"] if out["test"] is not None else tuple(i for i in range(len(source.names)) if i not in set(train))
    if set(train) & set(test):
        raise ConfigError(f"{where}: split.train and split.test share {sorted(source.names[i] for i in set(train) & set(test))[:5]}")
    if not test:
        raise ConfigError(f"{where}: split.test holds no pair")
    return tuple(train), tuple(test)


def parse_mesh_task(raw: dict, path: Path, text: str, root: Path | None = None) -> TaskSpec:
    """A mesh task: ``pairs`` (the folder of pair folders, relative to the task file) instead of ``[shape]``; the split
    names pair folders (or the folder's own pairs.toml does); ``mount`` is derived from the first test pair when not
    given. ``root``: the folder itself (``python -m simassembly.run --pairs DIR``)."""
    from ..meshpairs.pair import discover_pairs, load_pair

    where = str(path)
    _unknown("(top level)", raw, MESH_TOP_KEYS, where)
    for key in ("name", "family", "pairs", "success"):
        if key not in raw:
            raise ConfigError(f"{where}: missing required key {key!r}")
    for key in ("name", "family", "mount", "description", "pairs"):
        if key in raw and not isinstance(raw[key], str):
            raise ConfigError(f"{where}: {key} = {raw[key]!r}: expected a string")
    if root is None and raw["name"] != path.stem:
        raise ConfigError(f"{where}: name = {raw['name']!r} does not match the file name {path.stem!r}")
    family = get_family(raw["family"])
    if family.shape_keys:
        raise ConfigError(f"{where}: pairs = {raw['pairs']!r} needs family = \"mesh\" (pairs read from folders), "
                          f"not {family.name!r}, whose pairs are generated")
    folder = root if root is not None else (Path(raw["pairs"]) if Path(raw["pairs"]).is_absolute() else path.parent / raw["pairs"])
    source = discover_pairs(folder)
    train, test = _mesh_split(_table(raw, "split", where), source, where)
    first = load_pair(source.folder(test[0]), task=raw["name"], shape_seed=test[0])
    mount = raw.get("mount", first.report.mount)
    if mount not in MOUNTS:
        raise ConfigError(f"{where}: mount = {mount!r}; valid choices: {', '.join(MOUNTS)}")
    if mount != first.report.mount:
        raise ConfigError(f"{where}: mount = {mount!r}, but pair {source.names[test[0]]!r} mounts B on the {first.report.mount}")
    pose = {**DEFAULT_MESH_INITIAL_POSE[mount], **_table(raw, "initial_pose", where)}
    tight = first.pair.features.clearance < TIGHT_FIT
    physics = {**(DEFAULT_TIGHT_FIT[0] if tight else {}), **_table(raw, "physics", where)}
    insertion = {**(DEFAULT_TIGHT_FIT[1] if tight else {}), **_table(raw, "insertion", where)}
    return _task_spec(where,
        name=raw["name"], description=raw.get("description", f"mesh pairs in {folder}"), family=family.name, mount=mount,
        shape_ranges={}, train_seeds=train, test_seeds=test,
        success=_success(raw, family.Criteria, family.name, where, defaults=DEFAULT_MESH_SUCCESS),
        initial_pose=_initial_pose({"initial_pose": pose}, where), physics=_physics({"physics": physics}, where),
        insertion=_insertion({"insertion": insertion}, where), path=Path(path),
        sha256=hashlib.sha256(text.encode() + source.digest().encode()).hexdigest(), pairs=source,
    )


def pairs_task(folder: Path, probe: bool = True) -> TaskSpec:
    """The task of a folder of pair folders (``run --pairs DIR``): its ``pairs.toml`` if any (every key of a mesh task
    file but ``pairs`` and ``family``; ``name`` defaults to the folder's name), defaults for the rest."""
    folder = Path(folder)
    settings = folder / PAIRS_FILE
    text = ""
    if settings.exists():
        try:
            text = settings.read_bytes().decode()
            raw = tomllib.loads(text)
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"{settings}: cannot read: {exc}") from exc
        for key in ("pairs", "family"):
            if key in raw:
                raise ConfigError(f"{settings}: {key} is not a key of a pairs folder's settings (the folder is the pairs, its "
                                  "family is mesh)")
    else:
        raw = {}
    raw = {"name": path_component(folder.resolve().name), "success": {}, **raw, "family": "mesh", "pairs": str(folder)}
    spec = parse_mesh_task(raw, settings, text, root=folder)
    if probe:
        probe_task(spec)
    return spec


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
