"""A pair folder's files: which mesh is A and which is B, and reading a mesh file into one triangle mesh.

Part files (docs/guides/own_objects.md, "Mesh pairs"): A's mesh is named ``partA*`` or ``a.*`` and B's ``partB*``
or ``b.*`` (case-insensitive), with one of :data:`MESH_SUFFIXES`; both are in the assembled pose and
the same units. ``partA_new.obj`` (the 2BY2 dataset's name) matches ``partA*``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import trimesh

from ..errors import ConfigError

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb")
_PART_PATTERNS = {"a": re.compile(r"^(part_?a.*|a)$", re.IGNORECASE), "b": re.compile(r"^(part_?b.*|b)$", re.IGNORECASE)}


def part_files(folder: Path) -> dict[str, Path]:
    """``{"a": path, "b": path}``: the one mesh file of each part in ``folder``; ConfigError names what is missing or doubled."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError(f"pair folder {str(folder)!r} does not exist or is not a folder")
    found: dict[str, list[Path]] = {"a": [], "b": []}
    for p in sorted(folder.iterdir()):
        if not p.is_file() or p.suffix.lower() not in MESH_SUFFIXES:
            continue
        for key, pattern in _PART_PATTERNS.items():
            if pattern.match(p.stem):
                found[key].append(p)
    for key in ("a", "b"):
        if not found[key]:
            other = "A" if key == "b" else "B"
            raise ConfigError(f"pair folder {str(folder)!r} has no mesh of part {key.upper()} "
                              f"(expected part{key.upper()}*.{{obj,stl,ply,glb}} or {key}.*"
                              f"{'; found only part ' + other if found['a' if key == 'b' else 'b'] else ''})")
        if len(found[key]) > 1:
            raise ConfigError(f"pair folder {str(folder)!r} has several meshes of part {key.upper()}: "
                              f"{', '.join(p.name for p in found[key])}; keep one")
    return {k: v[0] for k, v in found.items()}


def is_pair_folder(folder: Path) -> bool:
    """True when ``folder`` holds at least one part mesh (so it is meant as a pair folder, complete or not)."""
    folder = Path(folder)
    return folder.is_dir() and any(
        p.is_file() and p.suffix.lower() in MESH_SUFFIXES and any(pt.match(p.stem) for pt in _PART_PATTERNS.values())
        for p in folder.iterdir())


def read_mesh(path: Path) -> trimesh.Trimesh:
    """One triangle mesh from an OBJ, STL, PLY or GLB file (every object in the file, concatenated), unprocessed.

    ConfigError for a file that cannot be read, has no triangles or has non-finite vertices.
    """
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ConfigError(f"{path}: unsupported mesh format {path.suffix!r}; valid: {', '.join(MESH_SUFFIXES)}")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds on a malformed file
        raise ConfigError(f"{path}: cannot read mesh: {type(exc).__name__}: {exc}") from exc
    if isinstance(loaded, trimesh.Scene):  # force="mesh" on an empty scene
        loaded = loaded.to_geometry() if loaded.geometry else trimesh.Trimesh()
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        size = path.stat().st_size
        what = "the file is empty" if size == 0 else (f"no triangles could be read from its {size} bytes (is it a valid "
                                                      f"{path.suffix.lstrip('.').upper()} file?)")
        raise ConfigError(f"{path}: the mesh is empty: {what}")
    if not np.all(np.isfinite(loaded.vertices)):
        raise ConfigError(f"{path}: the mesh has non-finite vertex coordinates")
    return trimesh.Trimesh(np.asarray(loaded.vertices, float), np.asarray(loaded.faces, np.int64), process=False)
