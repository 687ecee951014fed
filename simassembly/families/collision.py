"""Collision geometry of a part: its exact convex pieces, or a CoACD decomposition cached on disk.

MuJoCo collides each mesh geom as its convex hull, so a concave part (cup,
vase, toaster, socket) must be given as several convex pieces.
:func:`collision_parts` returns the generator's exact pieces
(``Part.collision``) when it has them, else :func:`convex_parts` of the mesh.

:func:`convex_parts` runs CoACD (imported only here, on first use) and caches
the hulls in ``$SIMASSEMBLY_CACHE/coacd/`` (default
``~/.cache/simassembly/coacd/``), one ``.npz`` per key: a SHA-256 of the
mesh's float64 vertices, int64 faces, the CoACD parameters and version. The
file is written to a temporary name and renamed into place (atomic), so
concurrent runs never read a half-written file; an unreadable cache file is
recomputed.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from .base import Part

CACHE_VERSION = 1


def cache_dir() -> Path:
    """The CoACD cache folder: ``$SIMASSEMBLY_CACHE/coacd`` or ``~/.cache/simassembly/coacd``."""
    root = os.environ.get("SIMASSEMBLY_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "simassembly")
    return Path(root) / "coacd"


def mesh_key(mesh: trimesh.Trimesh, **params: object) -> str:
    """SHA-256 hex of the mesh's vertices and faces and the decomposition parameters."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(json.dumps({"v": CACHE_VERSION, **params}, sort_keys=True).encode())
    return h.hexdigest()


def _save(path: Path, parts: list[trimesh.Trimesh]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    verts = [np.asarray(p.vertices, np.float64) for p in parts]
    faces = [np.asarray(p.faces, np.int64) for p in parts]
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(
                f,
                vertices=np.concatenate(verts) if verts else np.zeros((0, 3)),
                faces=np.concatenate(faces) if faces else np.zeros((0, 3), np.int64),
                n_vertices=np.array([len(v) for v in verts], np.int64),
                n_faces=np.array([len(fc) for fc in faces], np.int64),
            )
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _load(path: Path) -> list[trimesh.Trimesh] | None:
    try:
        with np.load(path) as z:
            v, f, nv, nf = z["vertices"], z["faces"], z["n_vertices"], z["n_faces"]
    except (OSError, ValueError, KeyError, EOFError):
        return None
    parts, vo, fo = [], 0, 0
    for a, b in zip(nv, nf, strict=False):
        parts.append(trimesh.Trimesh(v[vo : vo + a], f[fo : fo + b], process=False))
        vo, fo = vo + a, fo + b
    return parts


def convex_parts(
    mesh: trimesh.Trimesh, threshold: float = 0.05, max_hulls: int = -1, max_hull_vertices: int = 64, seed: int = 0
) -> list[trimesh.Trimesh]:
    """CoACD convex decomposition of ``mesh`` (cached on disk), each hull a watertight trimesh.

    ``threshold``: CoACD's concavity threshold (lower = more, finer hulls);
    ``max_hulls``: cap on the number of hulls (-1 = none);
    ``max_hull_vertices``: hulls are decimated to at most this many vertices.
    Deterministic for a fixed ``seed``.
    """
    params = {
        "threshold": float(threshold),
        "max_hulls": int(max_hulls),
        "max_hull_vertices": int(max_hull_vertices),
        "seed": int(seed),
    }
    path = cache_dir() / f"{mesh_key(mesh, **params)}.npz"
    if path.exists():
        parts = _load(path)
        if parts is not None:
            return parts
    import coacd  # heavy: only when a decomposition is actually computed

    coacd.set_log_level("error")
    result = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)),
        threshold=threshold,
        max_convex_hull=max_hulls,
        decimate=True,
        max_ch_vertex=max_hull_vertices,
        seed=seed,
    )
    parts = []
    for v, _f in result:
        p = trimesh.convex.convex_hull(np.asarray(v, np.float64))
        parts.append(trimesh.Trimesh(p.vertices, p.faces, process=False))
    _save(path, parts)
    return parts


def collision_parts(part: Part) -> list[trimesh.Trimesh]:
    """A part's convex collision pieces: the generator's exact ones, else CoACD of its mesh."""
    if part.collision is not None:
        return list(part.collision)
    return convex_parts(part.mesh)
