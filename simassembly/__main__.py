"""One command for everything: ``simassembly <command> [flags]`` (or ``python -m simassembly <command>``).

    simassembly --help                 the commands
    simassembly run --task bread       = python -m simassembly.run --task bread
    simassembly <command> --help       that command's flags

Each command is its module's ``main`` (``python -m simassembly.<module>`` keeps working): this only picks it.
"""

from __future__ import annotations

import importlib
import sys

#: command -> (module, what it does). The module's ``main(argv)`` returns the exit code.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("run", "N seeded robot trials of one task and policy: table, success rate, 95% lower bound"),
    "compare": ("compare", "every policy through the robot trials and the pose benchmark: the paper's two tables"),
    "regress": ("regress", "the success-rate gate: fixed-seed trials against the checked-in baseline"),
    "sweep": ("sweep", "success against a known pose error, or against the sensor's noise"),
    "serve": ("serve", "serve a policy over a websocket for remote://HOST:PORT"),
    "train": ("train", "train the two-step network or a baseline on a task's dataset"),
    "train-baselines": ("train_baselines", "train the comparison set of checkpoints"),
    "dataset": ("dataset", "build a task's training or test dataset (camera or surface clouds)"),
    "scene": ("scene", "export a trial's scene as MJCF with its meshes"),
    "pairs": ("pairs", "mesh pairs: inspect a folder, export a family's pairs, import the 2BY2 layout"),
    "bench-trial": ("bench_trial", "time the phases of a trial"),
    "bench-pose": ("bench_pose", "the pose benchmark of one policy on one task"),
    "bench-pool": ("bench_pool", "throughput of a pool of workers against one process"),
    "bench-soak": ("bench_soak", "memory and file handles over many trials in one process"),
    "bench-scan-accuracy": ("bench_scan_accuracy", "how far the camera clouds lie from the true surfaces"),
    "view": ("view", "MuJoCo's viewer at a trial's start, or a trial played as it runs"),
    "bench-serve": ("bench_serve", "what strangers cost a policy server: memory for a large frame, idle connections"),
}
EXIT_BAD_INPUT = 2


def usage() -> str:
    width = max(map(len, COMMANDS))
    rows = "\n".join(f"  {name:<{width}}  {what}" for name, (_, what) in COMMANDS.items())
    return (f"usage: simassembly <command> [flags]   (simassembly <command> --help for its flags)\n\ncommands:\n{rows}\n\n"
            "From Python: simassembly.evaluate(policy, tasks=[...], trials=10) (docs/guides/evaluation.md).")


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(usage())
        return 0 if args else EXIT_BAD_INPUT
    if args[0] in ("-V", "--version"):
        from . import __version__

        print(f"simassembly {__version__}")
        return 0
    name = args[0]
    if name not in COMMANDS:
        print(f"error: unknown command {name!r}; valid choices: {', '.join(COMMANDS)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    module = importlib.import_module(f"simassembly.{COMMANDS[name][0]}")
    code = module.main(args[1:])
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
