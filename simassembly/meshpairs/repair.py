"""Make a part's mesh a closed solid, or refuse it with the reason (docs/guides/own_objects.md, "Mesh pairs").

Small defects are repaired, in this order, each noted: duplicate vertices merged (STL files store
every triangle's own corners), degenerate and duplicate triangles dropped, small holes filled,
winding made consistent and normals turned outward. What cannot be repaired is refused with a
:class:`~simassembly.errors.ConfigError` that says what is wrong: an empty mesh, edges shared by
more than two triangles (non-manifold), holes that remain open, or no enclosed volume.
Overlapping closed components (a part modelled as several touching solids) are united.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..errors import ConfigError

MERGE_DIGITS = 9  # vertices closer than ~1e-9 m (after scaling to metres) are one vertex
MAX_HOLE_EDGES = 32  # a hole bounded by more boundary edges than this is not "small": refuse
MIN_THICKNESS = 1e-6  # [m] a mesh whose vertices all lie this close to one plane is a sheet, not a solid


@dataclass(frozen=True)
class Repaired:
    """A closed, outward-oriented mesh and what was done to it (one short line per repair)."""

    mesh: trimesh.Trimesh
    notes: tuple[str, ...]


def _edge_counts(mesh: trimesh.Trimesh) -> tuple[int, int]:
    """(boundary edges: used by one triangle, non-manifold edges: used by more than two)."""
    if not len(mesh.faces):
        return 0, 0
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return int((counts == 1).sum()), int((counts > 2).sum())


def repair_mesh(mesh: trimesh.Trimesh, what: str) -> Repaired:
    """``mesh`` as a closed solid with outward normals; ``what`` names it in messages (e.g. "part A (a.stl)")."""
    if mesh is None or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ConfigError(f"{what}: the mesh is empty (no triangles)")
    notes: list[str] = []
    m = trimesh.Trimesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64), process=False)
    used = np.asarray(m.vertices, float)[np.unique(np.asarray(m.faces))]
    centred = used - used.mean(axis=0)
    thickness = float(np.ptp(centred @ np.linalg.svd(centred, full_matrices=False)[2][-1])) if len(used) >= 3 else 0.0
    if thickness < MIN_THICKNESS:  # (before the repairs, whose messages would name a symptom: holes, no volume)
        raise ConfigError(f"{what}: the mesh is flat: its vertices lie within {thickness * 1000:.2g} mm of one plane, so it "
                          "encloses no volume (a sheet or a single face, not a solid); export the part as a closed solid")
    n_vertices = len(m.vertices)
    m.merge_vertices(digits_vertex=MERGE_DIGITS)
    if len(m.vertices) < n_vertices:
        notes.append(f"merged {n_vertices - len(m.vertices)} duplicate vertices")
    n_faces = len(m.faces)
    m.update_faces(m.nondegenerate_faces(height=1e-12))
    m.update_faces(m.unique_faces())
    m.remove_unreferenced_vertices()
    if len(m.faces) < n_faces:
        notes.append(f"dropped {n_faces - len(m.faces)} degenerate or duplicate triangles")
    if len(m.faces) == 0:
        raise ConfigError(f"{what}: the mesh has no triangle of non-zero area")
    boundary, nonmanifold = _edge_counts(m)
    if nonmanifold:
        raise ConfigError(f"{what}: the mesh is non-manifold: {nonmanifold} edges are shared by more than two "
                          "triangles (e.g. two solids touching along an edge); export it as one closed solid")
    if boundary:
        if boundary > MAX_HOLE_EDGES:
            raise ConfigError(f"{what}: the mesh is open: {boundary} boundary edges (holes or a surface that is not a "
                              f"solid; more than the {MAX_HOLE_EDGES} a small repair fills); export it as a closed solid")
        trimesh.repair.fill_holes(m)
        left, _ = _edge_counts(m)
        if left:
            raise ConfigError(f"{what}: the mesh is open: {left} boundary edges remain after filling small holes; "
                              "export it as a closed solid")
        notes.append(f"filled holes bounded by {boundary} edges")
    if not m.is_winding_consistent:
        trimesh.repair.fix_winding(m)
        notes.append("made the triangle winding consistent")
    if not m.is_watertight:
        raise ConfigError(f"{what}: the mesh is not a closed solid (its edges do not pair up) even after repair")
    if m.volume < 0:
        m.invert()
        notes.append("turned inward-facing normals outward")
    components = m.split(only_watertight=False)
    if len(components) > 1 and all(c.volume > 0 for c in components):  # (an inner shell facing in is a cavity: kept)
        m, note = _unite(components, what)
        if note:
            notes.append(note)
    if not m.volume > 0:
        raise ConfigError(f"{what}: the mesh encloses no volume ({m.volume:.3g} m^3)")
    return Repaired(m, tuple(notes))


def _unite(components: list[trimesh.Trimesh], what: str) -> tuple[trimesh.Trimesh, str]:
    """Several closed components as one solid: overlapping ones united (manifold3d), disjoint ones kept together."""
    vol = sum(abs(c.volume) for c in components)
    try:
        united = trimesh.boolean.union(components, engine="manifold")
    except Exception as exc:  # manifold3d refuses a component it cannot read as a solid
        raise ConfigError(f"{what}: its {len(components)} components cannot be united into one solid: {exc}") from exc
    if not united.is_watertight or not united.volume > 0:
        raise ConfigError(f"{what}: its {len(components)} components do not unite into one closed solid")
    if united.volume < vol * (1 - 1e-6):
        return united, f"united {len(components)} overlapping components"
    return united, ""
