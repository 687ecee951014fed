"""Pair folders written from pairs in memory: a procedural pair's meshes and a minimal ``pair.toml``.

:func:`export_pair` writes what a mesh pair's user would have: both parts' meshes in the assembled pose (OBJ,
metres) and their names, masses, friction and colours. Nothing the generator annotated goes with them (no
grasps, rest poses, features, symmetry or insertion axis): reading the folder back derives them, which is
what ``python -m simassembly.pairs roundtrip`` compares with the generator's (and ``tests/test_meshpairs_trials.py``
on one shape per task).
"""

from __future__ import annotations

from pathlib import Path

import trimesh

from ..families.base import ObjectPair, Part
from ..outputs import replace_atomically, write_text_atomic
from .config import CONFIG_NAME


def _part_table(key: str, part: Part) -> str:
    color = ", ".join(f"{c:.3g}" for c in part.rgba)
    return (f"[{key}]\nname = \"{part.name}\"\nmass = {part.mass:.6g}\nfriction = {part.friction:.6g}\n"
            f"color = [{color}]\n")


def pair_toml(pair: ObjectPair, comment: str = "") -> str:
    """The minimal pair.toml of ``pair``: its parts' names, masses, friction and colours."""
    head = f"# {comment}\n" if comment else ""
    return head + _part_table("a", pair.a) + "\n" + _part_table("b", pair.b)


def write_mesh(mesh: trimesh.Trimesh, path: Path) -> None:
    """``mesh`` as a file whose format its suffix names (OBJ, STL, PLY, GLB)."""
    plain = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    path = Path(path)
    replace_atomically(path, lambda f: plain.export(file_obj=f, file_type=path.suffix.lstrip(".").lower()), binary=True)


def export_pair(pair: ObjectPair, folder: Path, comment: str = "") -> Path:
    """Write ``folder/partA.obj``, ``partB.obj`` (the canonical assembled meshes, metres) and ``pair.toml``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_mesh(pair.a.mesh, folder / "partA.obj")
    write_mesh(pair.b.mesh, folder / "partB.obj")
    write_text_atomic(folder / CONFIG_NAME, pair_toml(pair, comment))
    return folder
