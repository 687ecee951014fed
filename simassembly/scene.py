"""Export one trial's scene for MuJoCo's viewer.

    python -m simassembly.scene --task bread --seed 3 --out DIR

writes ``DIR/scene.xml`` with its meshes beside it and the keyframe ``trial_start`` (the arm, the gripper and the
objects as the trial starts); it loads on its own (``python -m mujoco.viewer --mjcf DIR/scene.xml``, then load
the key). ``DIR`` must be absent or empty, or
``--fresh`` is needed: nothing is overwritten by accident.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .cli import add_fresh_argument
from .errors import ConfigError, SimAssemblyError
from .outputs import check_output_dir, check_output_file
from .sim.renderer import check_gl_env


def check_export_dir(out: Path, fresh: bool) -> Path:
    """The folder to export into (symlinks resolved): absent or empty, or non-empty with ``fresh``; the files the
    export replaces (``scene.xml``, ``meshes/``) must be of the right kind."""
    out = check_output_dir(out, "--out", force=fresh)
    check_output_file(out / "scene.xml", "--out")
    check_output_dir(out / "meshes", "--out", force=True)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m simassembly.scene", description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True, help="the task (one)")
    parser.add_argument("--seed", type=int, default=0, help="trial seed (shape and initial pose), >= 0 [default 0]")
    parser.add_argument("--out", type=Path, required=True, help="output folder (absent or empty unless --fresh)")
    add_fresh_argument(parser, "export into a non-empty folder, replacing scene.xml and the meshes it names", old=("--force",))
    args = parser.parse_args(argv)
    if "," in args.task:  # one scene per command
        parser.error(f"--task {args.task!r}: takes one task; run the command once per task")
    try:
        if args.seed < 0:
            raise ConfigError(f"--seed {args.seed}: must be an integer >= 0")
        out = check_export_dir(args.out, args.fresh)
        check_gl_env(rendering=False)  # mujoco's own import refuses an unknown MUJOCO_GL: check it first
        from .eval.trial import trial_shape_seed
        from .seeding import trial_rng
        from .sim.scene import build_trial_scene, export_scene
        from .tasks import get_task

        task = get_task(args.task)
        scene = build_trial_scene(task, trial_shape_seed(task, args.seed), trial_rng(args.seed))
        path = export_scene(scene, out)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a disk fault mid-export, after the checks
        print(f"error: cannot write the scene to {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    try:
        import mujoco

        mujoco.MjModel.from_xml_path(str(path))  # proves it loads on its own
    except Exception as exc:  # mujoco raises ValueError; anything here is a bug of the export, not of the input
        print(f"error: the exported {path} does not load: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path} (loads with mujoco.MjModel.from_xml_path)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
