"""Mesh pairs from the command line: export procedural pairs as pair folders, inspect a pair, import 2BY2.

    python -m simassembly.pairs export --task cup --split test --out DIR [--shapes N] [--fresh]
    python -m simassembly.pairs inspect DIR [--picture PATH | --no-picture]
    python -m simassembly.pairs import-2by2 ROOT --out DIR [--size METRES] [--fresh]
    python -m simassembly.pairs roundtrip --task cup [--split test] [--shapes N]

``export`` writes one pair folder per shape seed of the split (``DIR/<task>_<seed>/``: both meshes and a minimal
``pair.toml``: names, masses, friction, colours; nothing the generator annotated) and ``DIR/pairs.toml`` with the
task's run settings (initial-pose ranges, generic tolerances, physics, insertion; every exported pair is in its test
split), so ``python -m simassembly.run --pairs DIR`` runs them. ``inspect`` reads a pair folder (or every pair of a
folder of pairs), prints what was given and what was derived, and draws it (``<pair folder>/inspect.png`` unless
``--picture``). ``import-2by2`` reads the dataset's layout (``meshpairs/twobytwo.py``). ``roundtrip`` exports a
split's pairs into a temporary folder, derives each back and compares the derived symmetry of A and B and the
insertion axis with what the generator declared (one line per shape; exit 1 when any differs). See docs/guides/own_objects.md,
"Mesh pairs". Bad input exits 2 with nothing written.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .cli import add_fresh_argument
from .errors import ConfigError, SimAssemblyError
from .meshpairs.config import toml_string
from .outputs import check_output_dir, check_output_file, write_text_atomic

EXIT_BAD_INPUT = 2


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return toml_string(v)
    return f"{float(v):.6g}" if isinstance(v, float) else str(v)


def task_settings(task, names: list[str]) -> str:
    """A folder of exported pairs' pairs.toml: the task's run settings (not its family's criteria) and the split."""
    ip, su, ph, ins = task.initial_pose, task.success, task.physics, task.insertion
    deg = math.degrees
    pose: dict[str, object] = {"a_x": ip.a_x, "a_y": ip.a_y, "a_yaw_deg": tuple(deg(v) for v in ip.a_yaw)}
    if task.mount == "wall":
        pose.update(wall_x=ip.wall_x, b_y=ip.b_y, b_z=ip.b_z, b_roll_deg=tuple(deg(v) for v in ip.b_roll))
    else:
        pose.update(b_x=ip.b_x, b_y=ip.b_y, b_yaw_deg=tuple(deg(v) for v in ip.b_yaw))
    lines = [f"# exported from task {toml_string(task.name)} (python -m simassembly.pairs export): its run settings, not its annotations",
             f"name = {_toml_value(task.name)}", f"description = {_toml_value(task.description)}", "", "[initial_pose]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in pose.items()]
    lines += ["", "[success]", f"max_translation_mm = {su.max_translation * 1000:.6g}", f"max_rotation_deg = {deg(su.max_rotation):.6g}",
              f"settle_s = {su.settle_time:.6g}", "", "[physics]", f"noslip_iterations = {ph.noslip_iterations}", "", "[insertion]",
              f"search_radius_mm = {ins.search_radius * 1000:.6g}", f"search_pitch_mm = {ins.search_pitch * 1000:.6g}",
              f"search_pattern = {_toml_value(ins.search_pattern)}", f"seek_depth_mm = {ins.seek_depth * 1000:.6g}", "",
              "[split]", f"test = {_toml_value(names)}"]
    return "\n".join(lines) + "\n"


def split_seeds(task, split: str, shapes: int | None) -> list[int]:
    """The shape seeds of ``task``'s ``split`` (test or train), the first ``shapes`` of them when given."""
    if split not in ("test", "train"):
        raise ConfigError(f"--split {split!r}; valid choices: test, train")
    seeds = list(task.test_seeds if split == "test" else task.train_seeds)
    if shapes is not None:
        if shapes < 1:
            raise ConfigError(f"--shapes {shapes}: must be >= 1")
        seeds = seeds[:shapes]
    return seeds


def export(task_name: str, split: str, out: Path, shapes: int | None, fresh: bool) -> list[Path]:
    from .meshpairs.export import export_pair
    from .tasks import get_task

    task = get_task(task_name)
    seeds = split_seeds(task, split, shapes)
    out = check_output_dir(out, "--out", force=fresh)
    check_output_file(out / "pairs.toml", "--out")
    pairs = [(f"{task.name}_{s}", task.make_pair(s)) for s in seeds]  # every pair made before anything is written
    written = [export_pair(pair, out / name, comment=f"task {task.name}, shape seed {pair.shape_seed}") for name, pair in pairs]
    write_text_atomic(out / "pairs.toml", task_settings(task, [name for name, _ in pairs]))
    return written


ROUNDTRIP_MAX_AXIS_DEG = 5.0  # a derived insertion axis this close to the generator's counts as the same


def roundtrip(task_name: str, split: str, shapes: int | None) -> int:
    """Export ``split``'s shapes of ``task_name`` (into a temporary folder), derive each back, and print, per shape, whether
    the derived symmetry of A and of B equals the generator's and the angle [deg] between the derived and the declared
    insertion axis; 0 when every shape agrees, 1 otherwise."""
    import tempfile

    import numpy as np

    from .geometry import Symmetry
    from .meshpairs.export import export_pair
    from .meshpairs.pair import load_pair
    from .meshpairs.symmetry import same_symmetry
    from .tasks import get_task

    task = get_task(task_name)
    seeds = split_seeds(task, split, shapes)

    def in_file_frame(sym: Symmetry, R_canon_file: np.ndarray) -> Symmetry:
        # the derived group lives in the canonical frame; the generator's in the files' (the exported meshes' own)
        axis = None if sym.continuous_axis is None else R_canon_file.T @ np.asarray(sym.continuous_axis, float)
        return Symmetry(axis, tuple(R_canon_file.T @ S @ R_canon_file for S in sym.discrete))

    counts = {"symmetry A": 0, "symmetry B": 0, "insertion axis": 0}
    worst = 0.0
    with tempfile.TemporaryDirectory(prefix="roundtrip-") as tmp:
        for s in seeds:
            gen = task.make_pair(s)
            folder = export_pair(gen, Path(tmp) / f"{task.name}_{s}", comment=f"task {task.name}, shape seed {s}")
            lp = load_pair(folder, task=task.name, shape_seed=s)
            R = np.asarray(lp.report.T_canon_file, float)[:3, :3]
            ok_a = same_symmetry(in_file_frame(lp.pair.symmetry_a, R), gen.symmetry_a)
            ok_b = same_symmetry(in_file_frame(lp.pair.symmetry_b, R), gen.symmetry_b)
            cos = float(np.clip(np.dot(lp.report.insertion_file, np.asarray(gen.insertion_axis, float)), -1.0, 1.0))
            angle = math.degrees(math.acos(cos))
            worst = max(worst, angle)
            ok_axis = angle <= ROUNDTRIP_MAX_AXIS_DEG
            counts["symmetry A"] += ok_a
            counts["symmetry B"] += ok_b
            counts["insertion axis"] += ok_axis
            mark = lambda ok: "ok" if ok else "DIFFERS"  # noqa: E731
            print(f"{task.name} {s}: symmetry A {mark(ok_a)} ({lp.report.derived['symmetry A']}), symmetry B {mark(ok_b)} "
                  f"({lp.report.derived['symmetry B']}), insertion axis {angle:.2f} deg {mark(ok_axis)}; "
                  f"{lp.report.seconds:.1f} s{' (cached)' if lp.report.cached else ''}", flush=True)
    n = len(seeds)
    print(f"{task.name} {split}: " + ", ".join(f"{k} {v}/{n}" for k, v in counts.items())
          + f" (largest axis error {worst:.2f} deg, allowed {ROUNDTRIP_MAX_AXIS_DEG:g})")
    return 0 if all(v == n for v in counts.values()) else 1


def inspect(folder: Path, picture: Path | None, draw_picture: bool) -> int:
    from .meshpairs.pair import discover_pairs, load_pair
    from .meshpairs.report import draw, format_report

    source = discover_pairs(folder)
    if picture is not None and len(source.names) > 1:
        raise ConfigError(f"--picture: {folder} holds {len(source.names)} pairs; give one pair folder, or let each picture "
                          "go into its pair folder")
    loaded = [load_pair(source.folder(i), task=Path(folder).name, shape_seed=i) for i in range(len(source.names))]
    targets = []
    if draw_picture:  # check every picture's path before drawing the first
        for i in range(len(loaded)):
            targets.append(check_output_file(picture if picture is not None else source.folder(i) / "inspect.png", "--picture"))
    for i, lp in enumerate(loaded):
        print(format_report(lp.pair, lp.report))
        if draw_picture:
            print(f"  picture: {draw(lp.pair, lp.report, targets[i])}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.pairs", description="Mesh pairs: export, inspect, import 2BY2.")
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("export", help="write a task's procedural pairs as pair folders (meshes and a minimal pair.toml)")
    e.add_argument("--task", required=True, help="the task (one)")
    e.add_argument("--split", default="test", help="test or train [test]")
    e.add_argument("--shapes", type=int, default=None, help="only the first N shape seeds of the split")
    e.add_argument("--out", type=Path, required=True, help="output folder (absent or empty unless --fresh)")
    add_fresh_argument(e, "write into a non-empty folder (pair folders of the same name are replaced)", old=("--force",))
    i = sub.add_parser("inspect", help="print what a pair folder gives and what is derived, and draw it")
    i.add_argument("folder", type=Path)
    i.add_argument("--picture", type=Path, default=None, help="where the picture goes [<pair folder>/inspect.png]")
    i.add_argument("--no-picture", dest="draw", action="store_false", help="print only")
    t = sub.add_parser("import-2by2", help="the 2BY2 dataset's <family>/<id>/partA_new.obj, partB_new.obj as pair folders")
    t.add_argument("root", type=Path)
    t.add_argument("--out", type=Path, required=True, help="output folder (absent or empty unless --fresh)")
    t.add_argument("--size", type=float, default=0.2, help="each pair's size across [m]: 2BY2 keeps none (its pairs are 3.0 "
                   "units across) [0.2]")
    add_fresh_argument(t, "write into a non-empty folder (pair folders of the same name are replaced)", old=("--force",))
    r = sub.add_parser("roundtrip", help="export a split, derive it back, compare symmetry and insertion axis with the "
                       "generator's")
    r.add_argument("--task", required=True, help="the task (one)")
    r.add_argument("--split", default="test", help="test or train [test]")
    r.add_argument("--shapes", type=int, default=None, help="only the first N shape seeds of the split")
    a = p.parse_args(argv)
    if "," in getattr(a, "task", ""):  # one task per command: the pair folders are named by it
        p.error(f"--task {a.task!r}: takes one task; run the command once per task")
    try:
        if a.command == "export":
            written = export(a.task, a.split, a.out, a.shapes, a.fresh)
            print(f"wrote {len(written)} pair folders and pairs.toml to {a.out}; run them with: "
                  f"python -m simassembly.run --pairs {a.out} --policy oracle --trials {len(written)}")
            return 0
        if a.command == "inspect":
            return inspect(a.folder, a.picture, a.draw)
        if a.command == "roundtrip":
            return roundtrip(a.task, a.split, a.shapes)
        from .meshpairs.twobytwo import import_twobytwo

        out = check_output_dir(a.out, "--out", force=a.fresh)
        split = import_twobytwo(a.root, out, a.size)
        print(f"imported {sum(1 for _ in out.glob('*/*/pair.toml'))} pairs into {out} (split: "
              + ", ".join(f"{k} {len(v)}" for k, v in split.items()) + f"); run them with: python -m simassembly.run --pairs {out}")
        return 0
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
