"""Task specs: ``tasks/*.toml`` read into frozen dataclasses, and the registry of tasks by name.

A task file declares the generator and its shape-parameter ranges, the
train/test split of shape seeds, the initial-pose ranges and the success
tolerances. Units: metres and degrees in the file (``*_deg`` keys), radians in
the spec.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

from ..data import tasks_dir as shipped_tasks_dir
from ..errors import ConfigError, UnknownNameError

MOUNTS = ("table", "wall")
TASKS_DIR_ENV = "SIMASSEMBLY_TASKS_DIR"


def tasks_dir() -> Path:
    """Folder of task files: ``$SIMASSEMBLY_TASKS_DIR`` or the shipped ones."""
    env = os.environ.get(TASKS_DIR_ENV)
    return Path(env) if env else shipped_tasks_dir()


Range = tuple[float, float]


@dataclass(frozen=True)
class InitialPoseSpec:
    """Ranges of a trial's random initial pose (world frame, [m] and [rad]).

    Table mount: B at (b_x, b_y) with yaw b_yaw. Wall mount: the wall plane is
    x = wall_x, B at (b_y, b_z) on it, turned by b_roll about the wall normal.
    A's support (table or stand) at (a_x, a_y) with yaw a_yaw.
    """

    b_x: Range = (0.5, 0.6)
    b_y: Range = (-0.3, -0.12)
    b_z: Range = (0.0, 0.0)
    b_yaw: Range = (0.0, 0.0)
    b_roll: Range = (0.0, 0.0)
    wall_x: float = 0.72
    a_x: Range = (0.38, 0.52)
    a_y: Range = (0.1, 0.28)
    a_yaw: Range = (0.0, 0.0)


@dataclass(frozen=True)
class SuccessSpec:
    """Success tolerances: A's pose relative to B against assembled, modulo A's symmetry."""

    max_translation: float = 0.01  # [m]
    max_rotation: float = math.radians(10.0)  # [rad]
    settle_time: float = 1.0  # [s] of settling after release before the check


@dataclass(frozen=True)
class PhysicsSpec:
    """Per-task solver settings on top of the robot model's options."""

    noslip_iterations: int = 0  # > 0 stops held/inserted parts from creeping (costs step time)


@dataclass(frozen=True)
class InsertionSpec:
    """How A goes in. ``search_radius`` 0: the planned straight line, stiff. > 0: a compliant, guarded
    insertion that, when A meets B's face short of the estimated seat, spirals in the plane normal to
    the insertion axis (pitch ``search_pitch``, out to ``search_radius``, [m]) pressing lightly until A
    drops in: the peg-in-hole search a real arm runs when the holes are tighter than its pose estimate."""

    search_radius: float = 0.0  # [m]
    search_pitch: float = 0.001  # [m]


@dataclass(frozen=True)
class TaskSpec:
    name: str
    description: str
    generator: str
    mount: str
    shape_ranges: Mapping[str, tuple[float, ...]]
    train_seeds: range
    test_seeds: range
    initial_pose: InitialPoseSpec = field(default_factory=InitialPoseSpec)
    success: SuccessSpec = field(default_factory=SuccessSpec)
    physics: PhysicsSpec = field(default_factory=PhysicsSpec)
    insertion: InsertionSpec = field(default_factory=InsertionSpec)
    path: Path | None = None


def _range(value: object, key: str, where: str) -> Range:
    if isinstance(value, (int, float)):
        return (float(value), float(value))
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value):
        lo, hi = float(value[0]), float(value[1])
        if lo > hi:
            raise ConfigError(f"{where}: {key} = {value}: lower bound above upper bound")
        return (lo, hi)
    raise ConfigError(f"{where}: {key} = {value!r}: expected a number or [lo, hi]")


def _seed_range(value: object, key: str, where: str) -> range:
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) for v in value) and value[0] < value[1]:
        return range(value[0], value[1])
    raise ConfigError(f"{where}: split.{key} = {value!r}: expected [start, stop) integers with start < stop")


def load_task_file(path: Path) -> TaskSpec:
    """Parse and validate one task file; every problem names the file and the key."""
    where = str(path)
    try:
        raw = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read task file: {exc}") from exc
    allowed = {"name", "description", "generator", "mount", "shape", "split", "initial_pose", "success", "physics", "insertion"}
    extra = set(raw) - allowed
    if extra:
        raise ConfigError(f"{where}: unknown key {sorted(extra)[0]!r}; valid keys: {', '.join(sorted(allowed))}")
    for key in ("name", "generator", "mount", "split"):
        if key not in raw:
            raise ConfigError(f"{where}: missing required key {key!r}")
    if raw["mount"] not in MOUNTS:
        raise ConfigError(f"{where}: mount = {raw['mount']!r}; valid choices: {', '.join(MOUNTS)}")

    shape = {k: _range(v, f"shape.{k}", where) for k, v in dict(raw.get("shape", {})).items()}
    split = dict(raw["split"])
    if set(split) - {"train", "test"}:
        raise ConfigError(f"{where}: split.{sorted(set(split) - {'train', 'test'})[0]} is not a valid key; valid: test, train")
    train = _seed_range(split.get("train"), "train", where)
    test = _seed_range(split.get("test"), "test", where)
    if set(train) & set(test):
        raise ConfigError(f"{where}: split.train {list(split['train'])} overlaps split.test {list(split['test'])}")

    pose_kwargs: dict[str, object] = {}
    fields = set(InitialPoseSpec.__dataclass_fields__)
    for k, v in dict(raw.get("initial_pose", {})).items():
        name = k[:-4] if k.endswith("_deg") else k
        if name not in fields:
            raise ConfigError(f"{where}: initial_pose.{k} is not a valid key; valid: {', '.join(sorted(fields))}")
        if name == "wall_x":
            pose_kwargs[name] = float(v)
            continue
        lo, hi = _range(v, f"initial_pose.{k}", where)
        if k.endswith("_deg"):
            lo, hi = math.radians(lo), math.radians(hi)
        pose_kwargs[name] = (lo, hi)

    succ = dict(raw.get("success", {}))
    known = {"max_translation_mm", "max_rotation_deg", "settle_s"}
    bad = set(succ) - known
    if bad:
        raise ConfigError(f"{where}: success.{sorted(bad)[0]} is not a valid key; valid: {', '.join(sorted(known))}")
    for k, v in succ.items():
        if not isinstance(v, (int, float)) or v <= 0:
            raise ConfigError(f"{where}: success.{k} = {v!r}: expected a positive number")
    success = SuccessSpec(
        max_translation=float(succ.get("max_translation_mm", 10.0)) / 1000.0,
        max_rotation=math.radians(float(succ.get("max_rotation_deg", 10.0))),
        settle_time=float(succ.get("settle_s", 1.0)),
    )
    phys = dict(raw.get("physics", {}))
    if set(phys) - {"noslip_iterations"}:
        raise ConfigError(f"{where}: physics.{sorted(set(phys) - {'noslip_iterations'})[0]} is not a valid key; valid: noslip_iterations")
    noslip = phys.get("noslip_iterations", 0)
    if not isinstance(noslip, int) or not 0 <= noslip <= 100:
        raise ConfigError(f"{where}: physics.noslip_iterations = {noslip!r}: expected an integer in 0..100")
    ins = dict(raw.get("insertion", {}))
    known_ins = {"search_radius_mm", "search_pitch_mm"}
    if set(ins) - known_ins:
        raise ConfigError(f"{where}: insertion.{sorted(set(ins) - known_ins)[0]} is not a valid key; valid: {', '.join(sorted(known_ins))}")
    for k, v in ins.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not 0 <= v <= 50 or (k == "search_pitch_mm" and v <= 0):
            raise ConfigError(f"{where}: insertion.{k} = {v!r}: expected a number of mm in 0..50 (pitch > 0)")
    insertion = InsertionSpec(search_radius=float(ins.get("search_radius_mm", 0.0)) / 1000.0,
                              search_pitch=float(ins.get("search_pitch_mm", 1.0)) / 1000.0)
    return TaskSpec(
        name=str(raw["name"]),
        description=str(raw.get("description", "")),
        generator=str(raw["generator"]),
        mount=str(raw["mount"]),
        shape_ranges=shape,
        train_seeds=train,
        test_seeds=test,
        initial_pose=InitialPoseSpec(**pose_kwargs),  # type: ignore[arg-type]
        success=success,
        physics=PhysicsSpec(noslip_iterations=noslip),
        insertion=insertion,
        path=Path(path),
    )


@cache
def _registry(folder: str) -> dict[str, Path]:
    return {p.stem: p for p in sorted(Path(folder).glob("*.toml"))}


def task_names() -> list[str]:
    return sorted(_registry(str(tasks_dir())))


def get_task(name: str) -> TaskSpec:
    """The task spec registered under ``name`` (its file stem); lists the valid names otherwise."""
    reg = _registry(str(tasks_dir()))
    if name not in reg:
        raise UnknownNameError("task", name, reg)
    spec = load_task_file(reg[name])
    if spec.name != name:
        raise ConfigError(f"{reg[name]}: name = {spec.name!r} does not match the file name {name!r}")
    return spec
