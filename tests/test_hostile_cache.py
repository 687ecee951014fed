"""The CoACD cache never fails a run: bad entries are recomputed, a read-only folder is used read-only."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from simassembly.families import collision
from simassembly.families.collision import cache_dir, convex_parts
from simassembly.families.primitives import box, union


@pytest.fixture
def fake_coacd(monkeypatch, tmp_path):
    """CoACD replaced by a counter returning two boxes' hulls (the cache logic is under test, not CoACD)."""
    import coacd

    monkeypatch.setenv("SIMASSEMBLY_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(collision, "_WARNED_READ_ONLY", False)
    pieces = [box([0, 0, 0], [0.04, 0.01, 0.01]), box([0, 0, 0], [0.01, 0.04, 0.01])]
    runs = []

    def run(*args, **kwargs):
        runs.append(1)
        return [(np.asarray(p.vertices), np.asarray(p.faces)) for p in pieces]

    monkeypatch.setattr(coacd, "run_coacd", run)
    return runs


MESH = union([box([0, 0, 0], [0.04, 0.01, 0.01]), box([0, 0, 0], [0.01, 0.04, 0.01])])  # an L


def _entry() -> Path:
    files = list(cache_dir().glob("*.npz"))
    assert len(files) == 1
    return files[0]


def _same(a: list[trimesh.Trimesh], b: list[trimesh.Trimesh]) -> bool:
    return len(a) == len(b) and all(np.array_equal(u.vertices, w.vertices) and np.array_equal(u.faces, w.faces)
                                    for u, w in zip(a, b, strict=True))


def _write_npz(path: Path, **arrays) -> None:
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _corruptions(good: bytes, parts: list[trimesh.Trimesh]):
    v = np.concatenate([p.vertices for p in parts])
    f = np.concatenate([p.faces for p in parts])
    nv = np.array([len(p.vertices) for p in parts])
    nf = np.array([len(p.faces) for p in parts])
    yield "garbage", lambda p: p.write_bytes(b"garbage, not an npz")
    yield "truncated", lambda p: p.write_bytes(good[: len(good) // 2])
    yield "empty", lambda p: p.write_bytes(b"")
    yield "counts", lambda p: _write_npz(p, vertices=v, faces=f, n_vertices=nv + 1, n_faces=nf)
    yield "lengths", lambda p: _write_npz(p, vertices=v, faces=f, n_vertices=nv[:1], n_faces=nf)
    yield "indices", lambda p: _write_npz(p, vertices=v, faces=f + 100, n_vertices=nv, n_faces=nf)
    yield "nan", lambda p: _write_npz(p, vertices=np.full_like(v, np.nan), faces=f, n_vertices=nv, n_faces=nf)
    yield "keys", lambda p: _write_npz(p, vertices=v)
    yield "folder", lambda p: (p.unlink(), p.mkdir())


def test_bad_entries_are_recomputed_and_replaced(fake_coacd, capsys):
    first = convex_parts(MESH)
    assert len(fake_coacd) == 1
    path = _entry()
    good = path.read_bytes()
    with zipfile.ZipFile(path) as z:  # a real npz: the truncation below cuts its central directory
        assert z.testzip() is None
    for name, corrupt in _corruptions(good, first):
        corrupt(path)
        runs = len(fake_coacd)
        again = convex_parts(MESH)
        assert len(fake_coacd) == runs + 1, f"{name}: not recomputed"
        assert _same(again, first), name
        if name != "folder":  # a folder in the entry's place cannot be replaced: computed, not stored
            assert path.read_bytes() == good, f"{name}: the entry was not rewritten"
            convex_parts(MESH)
            assert len(fake_coacd) == runs + 1, f"{name}: the rewritten entry is not a hit"
    assert "Is a directory" in capsys.readouterr().err


def _make_read_only(folder: Path, monkeypatch) -> None:
    folder.chmod(0o555)
    try:
        probe = folder / ".probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return  # the permission bits hold
    # root ignores permission bits: refuse writes into this folder as a read-only mount would
    real_mkstemp = collision.tempfile.mkstemp

    def mkstemp(*args, dir=None, **kwargs):
        if dir is not None and Path(dir) == folder:
            raise PermissionError(13, "Permission denied", str(folder))
        return real_mkstemp(*args, dir=dir, **kwargs)

    monkeypatch.setattr(collision.tempfile, "mkstemp", mkstemp)


def test_a_read_only_folder_is_used_read_only(fake_coacd, monkeypatch, capsys):
    first = convex_parts(MESH)
    folder = cache_dir()
    _make_read_only(folder, monkeypatch)
    try:
        assert _same(convex_parts(MESH), first) and len(fake_coacd) == 1  # a hit still loads
        other = MESH.copy().apply_translation([0.1, 0, 0])  # another key: two misses
        for _ in range(2):
            assert len(convex_parts(other)) == 2
        assert len(fake_coacd) == 3 and len(list(folder.iterdir())) == 1  # computed, nothing written
        err = capsys.readouterr().err
        assert err.count("warning: CoACD cache") == 1 and "cannot be written" in err
    finally:
        folder.chmod(0o755)


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux procfs")
def test_a_cache_root_that_cannot_be_created_only_warns(fake_coacd, monkeypatch, capsys):
    monkeypatch.setenv("SIMASSEMBLY_CACHE", "/proc/self/simassembly")  # no folder can be made there, not even by root
    assert len(convex_parts(MESH)) == 2 and len(fake_coacd) == 1
    assert "warning: CoACD cache /proc/self/simassembly/coacd cannot be written" in capsys.readouterr().err
    assert not os.path.exists("/proc/self/simassembly")
