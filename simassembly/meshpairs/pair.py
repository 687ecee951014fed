"""A pair folder read into an :class:`~simassembly.families.base.ObjectPair`, every annotation not given derived.

:func:`load_pair` runs, in order (docs/guides/own_objects.md, "Mesh pairs"): find and read the part files
(``meshio``), read ``pair.toml`` (``config``), scale to metres and check the size (``units``), repair
each mesh into a closed solid (``repair``), refuse parts that interpenetrate, mass properties
(``massprops``), convex collision pieces (``decompose``), each part's symmetry (``symmetry``), the
insertion axis (``insertion``), B's mount and the canonical frame (``frame``), A's rest poses, stand and
grasps (``rest``, ``grasps``), then the suite's own plausibility checks (``families.registry.check_pair``).

Derivations are cached in ``$SIMASSEMBLY_CACHE/meshpairs/`` (default ``~/.cache/simassembly/meshpairs/``),
one ``.npz`` per pair keyed by a SHA-256 of the part files' and ``pair.toml``'s bytes and
:data:`DERIVATION_VERSION`, written atomically; an entry that cannot be read is derived again. A process
also keeps the pairs it has loaded.

:class:`PairSource` is a folder of pair folders as a task sees it: shape seed ``i`` is the ``i``-th pair
folder in sorted order of their paths relative to the root (a root that is itself a pair folder is the
one pair, ``"."``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ..errors import ConfigError
from ..families.base import Grasp, ObjectPair, Part, RestPose
from ..families.collision import cache_dir as coacd_cache_dir
from ..families.mesh import MeshFeatures
from ..families.registry import check_pair
from ..geometry import Symmetry, transform_points
from ..hardware import GRIPPER_MAX_OPENING, PAD_LENGTH, PAD_WIDTH
from .config import CONFIG_NAME, PairConfig, read_pair_config, symmetry_generators
from .decompose import collision_pieces
from .frame import canonical_frame, check_placement, choose_mount, transform_mesh
from .grasps import Plane
from .insertion import find_insertion
from .massprops import MAX_CARRIED_MASS, mass_properties
from .meshio import is_pair_folder, part_files, read_mesh
from .repair import repair_mesh
from .rest import choose_start
from .surface import sample_surface
from .symmetry import DetectedSymmetry, detect_symmetry, given_symmetry, symmetry_about
from .units import check_pair_extent, unit_scale

DERIVATION_VERSION = 4  # bump when a derivation changes: cached pairs of an older version are derived again
MAX_OVERLAP = 1e-7  # [m^3] assembled parts may overlap this much (as check_pair allows), no more
FIT_TOLERANCE = 0.0003  # [m] collision pieces may reach this far into the partner's surface
SWEEP = (0.0, 0.01, 0.02, 0.04, 0.07)  # [m] A drawn back along its withdrawal while the gripper must clear B
DEFAULT_FRICTION = 0.8
DEFAULT_COLORS = {"a": (0.20, 0.45, 0.85, 1.0), "b": (0.80, 0.80, 0.78, 1.0)}
_LOADED: dict[str, LoadedPair] = {}


@dataclass(frozen=True)
class Derivation:
    """What was given and what was derived for one pair (for ``python -m simassembly.pairs inspect``)."""

    folder: str
    files: dict[str, str]
    given: dict[str, object]
    derived: dict[str, str]
    notes: tuple[str, ...]
    insertion_file: tuple[float, float, float]  # the insertion direction in the files' frame (before re-framing)
    T_canon_file: tuple[tuple[float, ...], ...]
    mount: str
    seconds: float = 0.0
    cached: bool = False


@dataclass(frozen=True)
class LoadedPair:
    pair: ObjectPair
    report: Derivation


def cache_dir() -> Path:
    """``$SIMASSEMBLY_CACHE/meshpairs`` (the CoACD cache's sibling)."""
    return coacd_cache_dir().parent / "meshpairs"


def pair_key(folder: Path) -> str:
    """SHA-256 of what decides a derivation: the part files' and pair.toml's bytes, the version and the gripper."""
    files = part_files(folder)
    h = hashlib.sha256()
    h.update(json.dumps({"v": DERIVATION_VERSION, "gripper": [GRIPPER_MAX_OPENING, PAD_LENGTH, PAD_WIDTH]}).encode())
    for key in ("a", "b"):
        h.update(files[key].suffix.lower().encode())
        h.update(files[key].read_bytes())
    cfg = Path(folder) / CONFIG_NAME
    h.update(cfg.read_bytes() if cfg.exists() else b"")
    return h.hexdigest()


def load_pair(folder: Path, task: str = "mesh", shape_seed: int = 0, use_cache: bool = True) -> LoadedPair:
    """The pair in ``folder``, labelled ``task`` and ``shape_seed``; ConfigError names what is wrong with it."""
    folder = Path(folder)
    key = pair_key(folder)
    loaded = _LOADED.get(key)
    if loaded is None and use_cache:
        loaded = _read_cache(cache_dir() / f"{key}.npz", folder)
    if loaded is None:
        loaded = derive_pair(folder)
        if use_cache:
            _write_cache(cache_dir() / f"{key}.npz", loaded)
    _LOADED[key] = loaded
    return LoadedPair(dataclasses.replace(loaded.pair, task=task, shape_seed=int(shape_seed)), loaded.report)


# ----------------------------------------------------------------------------- the derivation
def _scaled(mesh: trimesh.Trimesh, factor: float) -> trimesh.Trimesh:
    return trimesh.Trimesh(np.asarray(mesh.vertices, float) * factor, mesh.faces, process=False)


def _overlap(a: trimesh.Trimesh, b: trimesh.Trimesh) -> tuple[float, float]:
    """(volume [m^3], depth [m]: the overlap's smallest bounding-box side) of two closed meshes' intersection."""
    if not np.all(a.bounds[0] <= b.bounds[1]) or not np.all(b.bounds[0] <= a.bounds[1]):
        return 0.0, 0.0
    m = trimesh.boolean.intersection([a, b], engine="manifold")
    if len(m.faces) == 0:
        return 0.0, 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        return float(abs(m.volume)), float((m.bounds[1] - m.bounds[0]).min())


def _symmetry_of(mesh: trimesh.Trimesh, given, what: str) -> tuple[DetectedSymmetry, str]:
    if given is None:
        return detect_symmetry(mesh), "derived"
    return given_symmetry(mesh, symmetry_generators(given), what), "given"


def _read_parts(files: dict[str, Path], cfg: PairConfig, where: str, derived: dict[str, str]) -> dict[str, trimesh.Trimesh]:
    """A's and B's meshes in metres, repaired, in the files' frame; refused when out of size or interpenetrating."""
    factor = unit_scale(cfg.unit, cfg.scale, where)
    meshes: dict[str, trimesh.Trimesh] = {}
    for key in ("a", "b"):
        rep = repair_mesh(_scaled(read_mesh(files[key]), factor), f"{where}: part {key.upper()} ({files[key].name})")
        meshes[key] = rep.mesh
        derived[f"repair {key.upper()}"] = "; ".join(rep.notes) or "none needed"
    both = np.vstack([meshes["a"].bounds, meshes["b"].bounds])
    check_pair_extent(np.array([both.min(0), both.max(0)]), factor, where)
    how = f"unit = {cfg.unit!r}" if cfg.unit else "scale" if cfg.scale else "the files are in metres"
    derived["unit"] = f"x{factor:g} to metres ({how})"
    volume, depth = _overlap(meshes["a"], meshes["b"])
    if volume > MAX_OVERLAP:
        raise ConfigError(f"{where}: A and B interpenetrate by up to {depth * 1000:.1f} mm ({volume * 1e6:.2f} cm^3) in the "
                          "assembled pose; assembled parts must only touch (are both meshes in the same frame and unit?)")
    return meshes


def _masses(meshes: dict[str, trimesh.Trimesh], cfg: PairConfig, where: str, derived: dict[str, str]) -> dict:
    """Each part's mass properties (kg, m, kg m^2); A must be light enough for the gripper to carry."""
    parts_cfg = {"a": cfg.a, "b": cfg.b}
    props = {k: mass_properties(meshes[k], parts_cfg[k].density, parts_cfg[k].mass, f"{where}: part {k.upper()}") for k in "ab"}
    if props["a"].mass > MAX_CARRIED_MASS:
        raise ConfigError(f"{where}: A weighs {props['a'].mass:.2f} kg (density {props['a'].density:.0f} kg/m^3), more than the "
                          f"{MAX_CARRIED_MASS:g} kg the gripper carries; give a.mass or a.density in pair.toml")
    for k in "ab":
        how = "given" if parts_cfg[k].mass is not None else f"from density {props[k].density:.0f} kg/m^3"
        moments = ", ".join(f"{v:.3g}" for v in np.linalg.eigvalsh(props[k].inertia))
        derived[f"mass {k.upper()}"] = f"{props[k].mass:.3f} kg ({how}); principal moments of inertia {moments} kg m^2"
    return props


def _collision(meshes: dict[str, trimesh.Trimesh], derived: dict[str, str], notes: list[str]) -> dict:
    """Each part's convex collision pieces, fitted so they reach at most :data:`FIT_TOLERANCE` into the partner."""
    pieces = {"a": collision_pieces(meshes["a"], meshes["b"], FIT_TOLERANCE), "b": collision_pieces(meshes["b"], meshes["a"], FIT_TOLERANCE)}
    for k in "ab":
        pc = pieces[k]
        derived[f"collision {k.upper()}"] = f"{len(pc.pieces)} convex pieces ({pc.method}), reach into the partner {pc.intrusion * 1000:.2f} mm"
        if pc.intrusion > FIT_TOLERANCE:
            notes.append(f"part {k.upper()}'s CoACD pieces reach {pc.intrusion * 1000:.2f} mm into its partner: the fit may bind")
    return pieces


def _insertion_of(pieces: dict, meshes: dict[str, trimesh.Trimesh], axis_a: np.ndarray | None, cfg: PairConfig, where: str,
                  derived: dict[str, str]):
    """The insertion (files' frame): the given axis checked, else the free direction found (A's symmetry axis
    ``axis_a`` among those tried)."""
    extra = [axis_a] if axis_a is not None else []
    given_axis = None if cfg.insertion_axis is None else np.asarray(cfg.insertion_axis, float)
    ins = find_insertion(pieces["a"].pieces, pieces["b"].pieces, meshes["a"], meshes["b"], extra, given=given_axis, where=where)
    how = "given, checked" if given_axis is not None else "derived"
    derived["insertion"] = (f"{np.round(ins.insertion, 4).tolist()} in the files' frame ({how}; "
                            f"{ins.free} of {ins.tried} directions free), travel {ins.travel * 1000:.1f} mm, clearance "
                            f"{'none' if not math.isfinite(ins.clearance) else f'{ins.clearance * 1000:.2f} mm'}")
    return ins


def _start_of(canon: dict[str, trimesh.Trimesh], com_a: np.ndarray, sym_a: Symmetry, friction_a: float,
              withdrawal: np.ndarray, cfg: PairConfig, where: str):
    """A's rest poses (or stand) and grasps in the canonical frame: each grasp clear of B swept along the insertion
    and of the table or wall beside B, and held near the line of the loads A meets in the hand."""
    b_points = sample_surface(canon["b"], 4000, 1).points
    obstacles = np.vstack([b_points - s * withdrawal for s in SWEEP])
    planes = [Plane(withdrawal.copy(), 0.0)]  # the table (z >= 0) beside B, or the wall (y >= 0) behind it
    try:
        # the loads A meets in the hand: the insertion's push and gravity (canonical z is up at the place for both mounts)
        loads = [-withdrawal, np.array([0.0, 0.0, -1.0])]
        start = choose_start(canon["a"], com_a, sym_a, friction_a, obstacles, planes, force_stand=cfg.start == "stand",
                             loads=loads)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if cfg.start == "table" and any(r.stand is not None for r in start.rest_poses):
        raise ConfigError(f"{where}: start = \"table\", but no stable pose on the table leaves a grasp from above clear of the "
                          "table; remove the key to let A start on a stand")
    return start


def derive_pair(folder: Path) -> LoadedPair:
    """Derive every annotation of the pair in ``folder`` (no cache)."""
    t0 = time.perf_counter()
    folder = Path(folder)
    where = f"pair folder {str(folder)!r}"
    files = part_files(folder)
    cfg: PairConfig = read_pair_config(folder)
    derived: dict[str, str] = {}  # what was derived, in words, for the report (in derivation order)
    notes: list[str] = []
    meshes = _read_parts(files, cfg, where, derived)
    parts_cfg = {"a": cfg.a, "b": cfg.b}
    props = _masses(meshes, cfg, where, derived)
    pieces = _collision(meshes, derived, notes)
    detected = {}
    for k in "ab":
        detected[k], how = _symmetry_of(meshes[k], parts_cfg[k].symmetry, f"{where}: part {k.upper()}")
        derived[f"symmetry {k.upper()}"] = f"{detected[k].describe()} ({how}, tolerance {detected[k].tolerance * 1000:.2f} mm)"
    ins = _insertion_of(pieces, meshes, detected["a"].axis, cfg, where, derived)
    mount = choose_mount(ins.withdrawal, cfg.mount)
    derived["mount"] = f"{mount} ({'given' if cfg.mount else 'derived from the insertion axis'})"
    frame = canonical_frame(meshes["a"], meshes["b"], ins.withdrawal, mount, detected["a"].axis, detected["a"].centre)
    T = frame.T_canon_file
    derived["frame"] = f"origin on {frame.origin_rule}"
    canon = {k: transform_mesh(meshes[k], T) for k in "ab"}
    com = {k: transform_points(T, props[k].com[None])[0] for k in "ab"}
    check_placement(canon["a"], canon["b"], com["b"], mount, where)
    origin_file = transform_points(np.linalg.inv(T), np.zeros((1, 3)))[0]
    syms: dict[str, Symmetry] = {}
    for k in "ab":
        syms[k], dropped = symmetry_about(detected[k], origin_file, T[:3, :3])
        notes += [f"part {k.upper()}: {d}" for d in dropped]
    withdrawal = np.array([0.0, 0.0, 1.0]) if mount == "table" else np.array([0.0, 1.0, 0.0])
    friction = {k: parts_cfg[k].friction if parts_cfg[k].friction is not None else DEFAULT_FRICTION for k in "ab"}
    start = _start_of(canon, com["a"], syms["a"], friction["a"], withdrawal, cfg, where)
    notes += list(start.notes)
    derived["rest poses"] = f"{len(start.rest_poses)} ({'on a stand' if start.rest_poses[0].stand is not None else 'on the table'})"
    derived["grasps"] = (f"{len(start.grasps)} antipodal, widths {min(g.width for g in start.grasps) * 1000:.1f}-"
                         f"{max(g.width for g in start.grasps) * 1000:.1f} mm")
    names = {k: parts_cfg[k].name or ("part_a" if k == "a" else "part_b") for k in "ab"}
    part = {k: Part(names[k], canon[k], props[k].mass, friction[k], parts_cfg[k].color or DEFAULT_COLORS[k],
                    tuple(transform_mesh(p, T) for p in pieces[k].pieces)) for k in "ab"}
    features = MeshFeatures(withdrawal=tuple(withdrawal.tolist()), travel=ins.travel, clearance=ins.clearance,
                            centre_a=tuple(canon["a"].bounds.mean(axis=0).tolist()), seat_tolerance=cfg.seat_tolerance,
                            max_translation=cfg.max_translation, max_rotation=cfg.max_rotation)
    pair = ObjectPair(task="mesh", shape_seed=0, a=part["a"], b=part["b"], symmetry_a=syms["a"], symmetry_b=syms["b"],
                      grasps=tuple(Grasp(g.T_a_tcp, g.width) for g in start.grasps), rest_poses=start.rest_poses,
                      insertion_axis=-withdrawal, features=features, params={})
    try:
        check_pair(pair)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    report = Derivation(folder=str(folder), files={k: v.name for k, v in files.items()}, given=cfg.given(), derived=derived,
                        notes=tuple(notes), insertion_file=tuple(float(v) for v in ins.insertion),
                        T_canon_file=tuple(tuple(float(x) for x in row) for row in T), mount=mount,
                        seconds=time.perf_counter() - t0)
    return LoadedPair(pair, report)


# ----------------------------------------------------------------------------- cache
def _pack_meshes(prefix: str, meshes: list[trimesh.Trimesh], out: dict[str, np.ndarray]) -> None:
    out[f"{prefix}_v"] = np.concatenate([m.vertices for m in meshes]) if meshes else np.zeros((0, 3))
    out[f"{prefix}_f"] = np.concatenate([m.faces for m in meshes]) if meshes else np.zeros((0, 3), np.int64)
    out[f"{prefix}_nv"] = np.array([len(m.vertices) for m in meshes], np.int64)
    out[f"{prefix}_nf"] = np.array([len(m.faces) for m in meshes], np.int64)


def _unpack_meshes(prefix: str, z) -> list[trimesh.Trimesh]:
    v, f, nv, nf = (np.asarray(z[f"{prefix}_{k}"]) for k in ("v", "f", "nv", "nf"))
    out, vo, fo = [], 0, 0
    for a, b in zip(nv.tolist(), nf.tolist(), strict=True):
        out.append(trimesh.Trimesh(v[vo : vo + a], f[fo : fo + b], process=False))
        vo, fo = vo + a, fo + b
    return out


def _part_meta(p: Part) -> dict:
    return {"name": p.name, "mass": p.mass, "friction": p.friction, "rgba": list(p.rgba)}


def _write_cache(path: Path, loaded: LoadedPair) -> None:
    pair = loaded.pair
    arrays: dict[str, np.ndarray] = {}
    stand = next((r.stand for r in pair.rest_poses if r.stand is not None), None)
    parts = {"a": pair.a, "b": pair.b, **({"s": stand} if stand is not None else {})}
    for k, p in parts.items():
        _pack_meshes(f"{k}_mesh", [p.mesh], arrays)
        _pack_meshes(f"{k}_col", list(p.collision or ()), arrays)
    arrays["grasps"] = np.array([g.T_a_tcp for g in pair.grasps])
    arrays["widths"] = np.array([g.width for g in pair.grasps])
    arrays["rest"] = np.array([r.T_support_a for r in pair.rest_poses])
    for k, s in (("a", pair.symmetry_a), ("b", pair.symmetry_b)):
        arrays[f"sym_{k}_axis"] = np.zeros(0) if s.continuous_axis is None else np.asarray(s.continuous_axis, float)
        arrays[f"sym_{k}_disc"] = np.asarray(s.discrete, float)
    arrays["insertion"] = np.asarray(pair.insertion_axis, float)
    meta = {"parts": {k: _part_meta(p) for k, p in parts.items()}, "rest_stand": [r.stand is not None for r in pair.rest_poses],
            "features": dataclasses.asdict(pair.features), "report": dataclasses.asdict(loaded.report)}
    arrays["meta"] = np.array(json.dumps(meta, default=_json_default))
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        with os.fdopen(fd, "wb") as f:
            f.write(buf.getvalue())
        os.replace(tmp, path)
    except OSError:  # a cache that cannot be written costs time, never the run
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def _json_default(v: object) -> object:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, (tuple, np.ndarray)):
        return list(v)
    return str(v)


def _float(v: object) -> float:
    """A cached float: inf and nan were written as strings (JSON has no number for them)."""
    return float(v)  # float("inf") reads them back


def _read_cache(path: Path, folder: Path) -> LoadedPair | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            parts = {}
            for k, m in meta["parts"].items():
                mesh = _unpack_meshes(f"{k}_mesh", z)[0]
                parts[k] = Part(m["name"], mesh, float(m["mass"]), float(m["friction"]), tuple(m["rgba"]),
                                tuple(_unpack_meshes(f"{k}_col", z)))
            sym = {}
            for k in "ab":
                axis = np.asarray(z[f"sym_{k}_axis"], float)
                sym[k] = Symmetry(continuous_axis=axis if axis.size else None,
                                  discrete=tuple(np.asarray(d, float) for d in z[f"sym_{k}_disc"]))
            grasps = tuple(Grasp(np.asarray(T, float), float(w)) for T, w in zip(z["grasps"], z["widths"], strict=True))
            rest = tuple(RestPose(np.asarray(T, float), parts.get("s") if s else None)
                         for T, s in zip(z["rest"], meta["rest_stand"], strict=True))
            feat = dict(meta["features"])
            for k in ("travel", "clearance"):
                feat[k] = _float(feat[k])
            feat["withdrawal"], feat["centre_a"] = tuple(feat["withdrawal"]), tuple(feat["centre_a"])
            features = MeshFeatures(**feat)
            insertion = np.asarray(z["insertion"], float)
        rep = dict(meta["report"])
        rep["insertion_file"] = tuple(rep["insertion_file"])
        rep["T_canon_file"] = tuple(tuple(r) for r in rep["T_canon_file"])
        rep["notes"] = tuple(rep["notes"])
        rep["folder"], rep["cached"] = str(folder), True
        report = Derivation(**rep)
        pair = ObjectPair(task="mesh", shape_seed=0, a=parts["a"], b=parts["b"], symmetry_a=sym["a"], symmetry_b=sym["b"],
                          grasps=grasps, rest_poses=rest, insertion_axis=insertion, features=features, params={})
    except Exception:  # zipfile, json, key and shape errors alike: a bad entry is derived again
        return None
    return LoadedPair(pair, report)


# ----------------------------------------------------------------------------- a folder of pairs
@dataclass(frozen=True)
class PairSource:
    """The pair folders under ``root`` as a task's shapes: shape seed ``i`` is ``root / names[i]``."""

    root: Path
    names: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not self.names:
            raise ConfigError(f"pairs folder {str(self.root)!r} holds no pair folder (a folder with partA*/partB* or "
                              "a.*/b.* meshes)")

    def folder(self, shape_seed: int) -> Path:
        if not 0 <= int(shape_seed) < len(self.names):
            raise ConfigError(f"pairs folder {str(self.root)!r}: shape seed {shape_seed} names no pair; it holds "
                              f"{len(self.names)} (seeds 0..{len(self.names) - 1})")
        name = self.names[int(shape_seed)]
        return self.root if name == "." else self.root / name

    def index(self, name: str) -> int:
        """The shape seed of the pair folder ``name`` (relative to the root)."""
        if name not in self.names:
            raise ConfigError(f"pairs folder {str(self.root)!r} has no pair folder {name!r}; it has: "
                              f"{', '.join(self.names[:20])}{' ...' if len(self.names) > 20 else ''}")
        return self.names.index(name)

    def load(self, shape_seed: int, task: str, mount: str | None = None) -> ObjectPair:
        """The pair of ``shape_seed``, labelled ``task``; ConfigError when its mount is not ``mount`` (a task has one)."""
        loaded = load_pair(self.folder(shape_seed), task=task, shape_seed=shape_seed)
        if mount is not None and loaded.report.mount != mount:
            raise ConfigError(f"pairs folder {str(self.root)!r}: pair {self.names[int(shape_seed)]!r} mounts B on the "
                              f"{loaded.report.mount}, the task's other pairs on the {mount}; keep table and wall pairs "
                              "in separate folders")
        return loaded.pair

    def digest(self) -> str:
        """SHA-256 over every pair's derivation key (part files and pair.toml): a resumed run checks it."""
        h = hashlib.sha256()
        for i, name in enumerate(self.names):
            h.update(name.encode())
            h.update(pair_key(self.folder(i)).encode())
        return h.hexdigest()


def discover_pairs(root: Path) -> PairSource:
    """The pair folders under ``root`` (recursively, hidden folders skipped), sorted by relative path."""
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"pairs folder {str(root)!r} does not exist or is not a folder")
    if is_pair_folder(root):
        return PairSource(root, (".",))
    names = []
    for dirpath, dirnames, _ in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        p = Path(dirpath)
        if p != root and is_pair_folder(p):
            names.append(p.relative_to(root).as_posix())
            dirnames[:] = []  # a pair folder's subfolders are not pairs
    return PairSource(root, tuple(sorted(names)))

