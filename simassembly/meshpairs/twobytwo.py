"""The 2BY2 dataset's layout read as pair folders (``python -m simassembly.pairs import-2by2``).

2BY2 (the paper's dataset) keeps each pair as ``ROOT/<family>/<id>/partA_new.obj`` and ``partB_new.obj`` (both in
the assembled pose), with optional point clouds ``partA-pc.csv`` / ``partB-pc.csv`` (1024 x 3, no header) and the
split lists ``ROOT/stats/Train_All_List.txt`` and ``Test_All_List.txt`` (one pair per line: ``<family>/<id>``, or
``<id> <family>``). Its preprocessing moved both parts of a pair by one translation (a joint re-centring: the
assembled pose is intact, and the loader re-frames every pair anyway) and scaled the pair so that it is
:data:`~.units.TWOBYTWO_EXTENT` = 3.0 units across. :func:`import_twobytwo` copies each pair's meshes into a
pair folder with a ``pair.toml`` whose ``scale`` undoes that 3.0 and sizes the pair to ``size`` metres across (the
dataset keeps no real size: scale = size / 3.0; scale = 1/3 would make every pair 1 m across), and writes the
split into the output's ``pairs.toml``. Every pair is checked before anything is written.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..outputs import output_subdir, write_text_atomic
from .config import toml_string
from .units import MAX_PAIR_EXTENT, MIN_PAIR_EXTENT, TWOBYTWO_EXTENT

SPLIT_FILES = {"train": Path("stats") / "Train_All_List.txt", "test": Path("stats") / "Test_All_List.txt"}
MESH_NAMES = {"a": "partA_new.obj", "b": "partB_new.obj"}
CLOUD_NAMES = {"a": "partA-pc.csv", "b": "partB-pc.csv"}
CLOUD_POINTS = 1024


@dataclass(frozen=True)
class TwoByTwoPair:
    """One pair of the dataset: ``name`` = ``<family>/<id>`` and its files."""

    name: str
    folder: Path
    clouds: dict[str, Path]


def read_split_list(path: Path) -> list[str]:
    """The pair names (``<family>/<id>``) of a 2BY2 split list; blank lines and ``#`` comments skipped."""
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) == 1:
            name = "/".join(Path(parts[0]).parts[-2:])
        elif len(parts) == 2:
            name = f"{parts[1]}/{parts[0]}"
        else:
            raise ConfigError(f"{path}:{n}: {line!r}: expected <family>/<id> or <id> <family>")
        if name.count("/") != 1:
            raise ConfigError(f"{path}:{n}: {line!r}: expected <family>/<id> or <id> <family>")
        if name in out:  # one pair counted twice would weigh its trials double
            raise ConfigError(f"{path}:{n}: {name!r} is listed more than once")
        out.append(name)
    return out


def find_pairs(root: Path) -> list[TwoByTwoPair]:
    """Every ``<family>/<id>`` folder under ``root`` holding both meshes (sorted); ConfigError for a half pair."""
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"2BY2 root {str(root)!r} does not exist or is not a folder")
    out = []
    for family in sorted(p for p in root.iterdir() if p.is_dir() and p.name != "stats" and not p.name.startswith(".")):
        for folder in sorted(p for p in family.iterdir() if p.is_dir()):
            have = {k: (folder / v).is_file() for k, v in MESH_NAMES.items()}
            if not any(have.values()):
                continue
            if not all(have.values()):
                missing = [MESH_NAMES[k] for k, ok in have.items() if not ok]
                raise ConfigError(f"2BY2 pair {family.name}/{folder.name}: {', '.join(missing)} is missing (a pair needs both parts)")
            clouds = {k: folder / v for k, v in CLOUD_NAMES.items() if (folder / v).is_file()}
            out.append(TwoByTwoPair(f"{family.name}/{folder.name}", folder, clouds))
    if not out:
        raise ConfigError(f"2BY2 root {str(root)!r} holds no <family>/<id>/{MESH_NAMES['a']} + {MESH_NAMES['b']}")
    return out


def read_cloud(path: Path) -> np.ndarray:
    """A 2BY2 point cloud: 1024 rows of x,y,z, no header; ConfigError names a malformed file."""
    try:
        pts = np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError as exc:
        raise ConfigError(f"{path}: not a comma-separated table of numbers: {exc}") from exc
    if pts.shape != (CLOUD_POINTS, 3) or not np.all(np.isfinite(pts)):
        raise ConfigError(f"{path}: expected {CLOUD_POINTS} x 3 finite numbers, got {pts.shape[0]} x {pts.shape[1] if pts.ndim == 2 else 0}")
    return pts


def _check_cloud(pair: TwoByTwoPair, key: str, mesh) -> None:
    """A part's cloud must lie on its mesh (the same frame and scale): median distance within 1% of the pair's size."""
    from .surface import SurfaceDistance

    pts = read_cloud(pair.clouds[key])
    size = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    d = SurfaceDistance(mesh)(pts[::8])
    if float(np.median(d)) > 0.01 * size:
        raise ConfigError(f"2BY2 pair {pair.name}: {pair.clouds[key].name} lies {np.median(d):.3g} units from {MESH_NAMES[key]} "
                          "(median): the cloud and the mesh are not in one frame")


def import_twobytwo(root: Path, out: Path, size: float = 0.2) -> dict[str, list[str]]:
    """Write every pair under ``root`` as ``out/<family>/<id>/`` (meshes copied, pair.toml with the scale) and
    ``out/pairs.toml`` (the split); returns the split. Every pair is read and checked (meshes closed or repairable,
    clouds on their meshes, the scaled size) first: a bad one raises ConfigError and nothing is written."""
    from .meshio import read_mesh
    from .repair import repair_mesh

    if not (np.isfinite(size) and MIN_PAIR_EXTENT <= size <= MAX_PAIR_EXTENT):
        raise ConfigError(f"--size {size}: the pair's size across [m] must be in {MIN_PAIR_EXTENT:g}..{MAX_PAIR_EXTENT:g}")
    root, out = Path(root), Path(out)
    pairs = find_pairs(root)
    names = {p.name for p in pairs}
    split: dict[str, list[str]] = {}
    for key, rel in SPLIT_FILES.items():
        path = root / rel
        if path.is_file():
            listed = read_split_list(path)
            absent = [n for n in listed if n not in names]
            if absent:
                raise ConfigError(f"{path}: lists pairs that are not under {root}: {', '.join(absent[:5])}"
                                  f"{' ...' if len(absent) > 5 else ''}")
            split[key] = listed
    if set(split.get("train", ())) & set(split.get("test", ())):
        raise ConfigError(f"{root}: the train and test lists share pairs")
    for p in pairs:  # check every pair before writing anything
        meshes = {k: repair_mesh(read_mesh(p.folder / v), f"2BY2 pair {p.name}: {v}").mesh for k, v in MESH_NAMES.items()}
        bounds = np.vstack([m.bounds for m in meshes.values()])
        extent = float((bounds.max(0) - bounds.min(0)).max())
        if not np.isclose(extent, TWOBYTWO_EXTENT, rtol=0.05):
            raise ConfigError(f"2BY2 pair {p.name}: it is {extent:.4g} units across, not the dataset's {TWOBYTWO_EXTENT:g}: "
                              "is this the preprocessed 2BY2 layout (partA_new.obj, partB_new.obj)?")
        for k in p.clouds:
            _check_cloud(p, k, meshes[k])
    scale = size / TWOBYTWO_EXTENT
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".import-", dir=out.parent))  # the same file system: one rename at the end
    try:
        for p in pairs:
            dst = staging / p.name
            dst.mkdir(parents=True)
            for v in MESH_NAMES.values():
                shutil.copyfile(p.folder / v, dst / v)
            write_text_atomic(dst / "pair.toml",
                f"# 2BY2 {p.name}: the dataset scales each pair to {TWOBYTWO_EXTENT:g} units across; scale = {size:g} / "
                f"{TWOBYTWO_EXTENT:g} sizes it to {size:g} m\nscale = {scale:.9g}\n")
        lines = ["# imported from the 2BY2 dataset (python -m simassembly.pairs import-2by2)", "name = \"twobytwo\"", "", "[split]"]
        for key in ("train", "test"):
            if key in split:
                lines.append(f"{key} = [{', '.join(toml_string(n) for n in split[key])}]")
        write_text_atomic(staging / "pairs.toml", "\n".join(lines) + "\n")
        if out.exists():  # --fresh into an earlier import: each pair folder replaces its own, nothing is merged into it
            for p in pairs:
                family, _, ident = p.name.rpartition("/")
                target = output_subdir(out, *family.split("/")) / ident if family else out / ident
                if target.is_symlink() or target.is_file():
                    target.unlink()
                elif target.exists():
                    shutil.rmtree(target)
                os.rename(staging / p.name, target)
            os.replace(staging / "pairs.toml", out / "pairs.toml")
            shutil.rmtree(staging)
        else:
            staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return split
