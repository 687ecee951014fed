"""Object pairs built in the tests from trimesh primitives and manifold3d booleans, not from the suite's generators.

Each builder returns (A, B) in metres, assembled, in an arbitrary frame (as a user's files would be), and
:func:`write_pair` writes them as a pair folder. Used by the ``test_meshpairs_*`` files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh


def _cyl(r: float, z0: float, z1: float, sections: int = 48) -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(radius=r, height=z1 - z0, sections=sections)
    m.apply_translation([0, 0, 0.5 * (z0 + z1)])
    return m


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(bounds=np.array([lo, hi]))


def _union(ms):
    return trimesh.boolean.union(ms, engine="manifold")


def _diff(a, bs):
    return trimesh.boolean.difference([a, *bs], engine="manifold")


def jar_and_lid() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A lid (disc on the rim, a lip 1.5 mm inside the bore, a knob on top) and an open jar; the lid lifts off along +z."""
    jar = _diff(_cyl(0.040, 0.0, 0.080), [_cyl(0.034, 0.006, 0.090)])
    lid = _union([_cyl(0.042, 0.080, 0.086), _diff(_cyl(0.0325, 0.072, 0.0805), [_cyl(0.0295, 0.070, 0.082)]),
                  _cyl(0.011, 0.0855, 0.108, 32)])
    return lid, jar


def ring_and_post() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A ring (2 mm clearance) slid down a post onto the post's pedestal; it comes off along +z. The ring is gripped from
    the side to be placed (the post fills it), so it sits high enough on its pedestal for the gripper's body."""
    post = _union([_box([-0.045, -0.045, 0.0], [0.045, 0.045, 0.030]), _cyl(0.0085, 0.0295, 0.095, 32)])
    ring = _diff(_cyl(0.020, 0.030, 0.054), [_cyl(0.0105, 0.0, 0.060, 32)])
    return ring, post


def tile_and_recess() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A block ('tile') standing in a 10 mm recess of a base (1 mm clearance a side); it comes out along +z."""
    base = _diff(_box([-0.05, -0.04, 0.0], [0.05, 0.04, 0.025]), [_box([-0.026, -0.016, 0.015], [0.026, 0.016, 0.03])])
    tile = _box([-0.025, -0.015, 0.015], [0.025, 0.015, 0.050])
    return tile, base


def moved(mesh: trimesh.Trimesh, T: np.ndarray) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(T)
    return out


def write_pair(folder: Path, a: trimesh.Trimesh, b: trimesh.Trimesh, toml: str = "", names=("partA.obj", "partB.obj"),
               scale: float = 1.0) -> Path:
    """``folder`` with A and B written in the formats their names say (scaled by ``scale``) and ``pair.toml``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for mesh, name in zip((a, b), names, strict=True):
        m = mesh.copy()
        m.apply_scale(scale)
        m.export(str(folder / name))
    if toml:
        (folder / "pair.toml").write_text(toml)
    return folder


def _prism(r: float, z0: float, z1: float, sides: int) -> trimesh.Trimesh:
    """A regular ``sides``-gon prism of circumradius ``r`` between heights z0 and z1, a corner on +x."""
    return _cyl(r, z0, z1, sections=sides)


def square_peg_and_block() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A square peg (20 mm a side, 50 mm tall) standing 20 mm deep in a square hole of a block (1 mm clearance a side);
    both turned 20 degrees about z and moved off the origin (a user's frame); it comes out along +z."""
    block = _diff(_box([-0.04, -0.04, 0.0], [0.04, 0.04, 0.030]), [_box([-0.011, -0.011, 0.010], [0.011, 0.011, 0.04])])
    peg = _box([-0.010, -0.010, 0.010], [0.010, 0.010, 0.060])
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.rotation_matrix(np.radians(20.0), [0, 0, 1])[:3, :3]
    T[:3, 3] = [0.3, -0.1, 0.05]
    return moved(peg, T), moved(block, T)


def hex_nut_and_bolt() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A hex nut (across flats 29 mm, 16 mm tall, bore 19 mm) down a bolt's thread (16 mm) onto its shoulder (22 mm,
    narrower than the nut's flats: the fingers pass beside it), the thread 5 mm proud of the nut (the gripper's palm
    clears it); it comes off along +z. Its grasps must hold it across its flats: across its corners it turns in the
    hand."""
    bolt = _union([_box([-0.035, -0.035, 0.0], [0.035, 0.035, 0.010]), _cyl(0.011, 0.0095, 0.040, 32),
                   _cyl(0.008, 0.0395, 0.061, 32)])
    nut = _diff(_prism(0.017, 0.040, 0.056, 6), [_cyl(0.0095, 0.030, 0.070, 32)])
    return nut, bolt


def l_block_and_pocket() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """An L-shaped block (arms 40 and 15 mm long, 20 mm wide, 35 mm tall: no symmetry) 12 mm deep in a matching pocket
    off the centre of a plate (1 mm clearance); it comes out along +z. Not in the trial tests: an asymmetric part with
    few grasps may find no IK path to the place from some start yaws (docs/guides/own_objects.md, "Limits")."""
    def ell(lo: float, hi: float, grow: float) -> trimesh.Trimesh:
        return _union([_box([0.010 - grow, -0.005 - grow, lo], [0.050 + grow, 0.015 + grow, hi]),
                       _box([0.010 - grow, 0.014, lo], [0.030 + grow, 0.030 + grow, hi])])
    plate = _diff(_box([-0.045, -0.040, 0.0], [0.070, 0.050, 0.022]), [ell(0.010, 0.03, 0.001)])
    block = ell(0.010, 0.045, 0.0)
    return block, plate


def small_cap_and_pin() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A small cap (20 mm across, 14 mm tall, a blind bore of 7.6 mm) on a pin (6 mm) atop a thin stem that stands on a
    base plate (the fingers reach down beside the stem); it comes off along +z."""
    pin = _union([_box([-0.025, -0.025, 0.0], [0.025, 0.025, 0.008]), _cyl(0.005, 0.0075, 0.050, 32),
                  _cyl(0.003, 0.0495, 0.058, 32)])
    cap = _diff(_cyl(0.010, 0.050, 0.064, 48), [_cyl(0.0038, 0.040, 0.060, 32)])
    return cap, pin


def tall_pin_and_block() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A tall thin pin (10 mm across, 110 mm tall) 30 mm deep in a block (1 mm clearance); standing, it would topple, so
    it starts lying down; it comes out along +z."""
    block = _diff(_box([-0.03, -0.03, 0.0], [0.03, 0.03, 0.040]), [_cyl(0.006, 0.010, 0.05, 32)])
    pin = _cyl(0.005, 0.010, 0.120, 32)
    return pin, block
