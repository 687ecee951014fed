"""Export one trial's scene for MuJoCo's viewer.

    python -m simassembly.scene --task bread --seed 3 --out DIR

writes ``DIR/scene.xml`` with its meshes beside it; it loads on its own
(``python -m mujoco.viewer --mjcf DIR/scene.xml``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco

from .errors import SimAssemblyError
from .eval.trial import trial_shape_seed
from .seeding import trial_rng
from .sim.scene import build_trial_scene, export_scene
from .tasks import get_task


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m simassembly.scene", description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--seed", type=int, default=0, help="trial seed (shape and initial pose) [default 0]")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    args = parser.parse_args(argv)
    try:
        task = get_task(args.task)
        scene = build_trial_scene(task, trial_shape_seed(task, args.seed), trial_rng(args.seed))
        path = export_scene(scene, args.out)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    mujoco.MjModel.from_xml_path(str(path))  # proves it loads on its own
    print(f"wrote {path} (loads with mujoco.MjModel.from_xml_path)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
