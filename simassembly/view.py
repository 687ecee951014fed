"""See a trial in MuJoCo's viewer: its scene at the start, or the whole trial as it runs.

    python -m simassembly.view --task bread --seed 3                    # the trial's start; explore it
    python -m simassembly.view --task bread --seed 3 --play oracle      # run the trial, shown as it goes

``--play POLICY`` runs the trial as ``run`` would (``--sensor`` as there) and shows every control tick, paced to
real time (``--speed`` scales it); the outcome is printed when it ends and the window stays open until closed. The
viewer needs a display (``DISPLAY`` or ``WAYLAND_DISPLAY``): without one the command exits 2 before any work. To
look elsewhere, ``python -m simassembly.scene --task T --seed S --out DIR`` writes the scene with its start as
the keyframe ``trial_start``, and ``run --video DIR`` records trials offline.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

from .errors import ConfigError, SimAssemblyError
from .sim.sensor import DEFAULT_SENSOR, sensor_names


def has_display() -> bool:
    """True when a window can open: an X or Wayland display is named."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m simassembly.view", description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True, help="the task (one)")
    p.add_argument("--seed", type=int, default=0, help="trial seed (shape and initial pose), >= 0 [0]")
    p.add_argument("--split", default="test", help="the shape split of the trial: test or train [test]")
    p.add_argument("--play", default=None, metavar="POLICY", help="run the trial with this policy and show it [off]")
    p.add_argument("--sensor", default=None, help=f"--play: the depth cameras' model, one of {', '.join(sensor_names())} "
                                                   f"[{DEFAULT_SENSOR}]")
    p.add_argument("--speed", type=float, default=None, help="--play: real-time factor of the replay, > 0 [1]")
    a = p.parse_args(argv)
    if "," in a.task:
        p.error(f"--task {a.task!r}: takes one task; run the command once per task")
    try:
        if a.seed < 0:
            raise ConfigError(f"--seed {a.seed}: must be an integer >= 0")
        if a.play is None and (a.sensor is not None or a.speed is not None):
            raise ConfigError("--sensor / --speed set up a played trial, so they need --play POLICY")
        speed = 1.0 if a.speed is None else a.speed
        if not (math.isfinite(speed) and 0 < speed <= 100):
            raise ConfigError(f"--speed {a.speed}: must be a number in (0, 100]")
        from .eval.spec import RunSpec

        spec = RunSpec(task=a.task, policy=a.play or "oracle", sensor=a.sensor or DEFAULT_SENSOR, split=a.split, seed=a.seed)
        from .tasks import get_task

        task = get_task(spec.task)
        if not has_display():
            raise ConfigError("the viewer needs a display (DISPLAY or WAYLAND_DISPLAY is unset); export the scene with "
                              "`python -m simassembly.scene --task ... --seed ... --out DIR`, or record the trial with "
                              "`run --video DIR`")
        policy = None
        if a.play is not None:
            from .policies import make_policy

            policy = make_policy(spec.policy, task=task.name, options=spec.policy_options)
    except SimAssemblyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    import mujoco.viewer

    if policy is None:
        from .eval.trial import setup_trial

        scene = setup_trial(task, spec.seed, spec.split).scene
        mujoco.viewer.launch(scene.model, scene.data)  # blocks until the window is closed
        return 0
    return _play(task, spec, policy, speed, mujoco.viewer)


def _play(task, spec, policy, speed: float, viewer_module) -> int:
    """Run the trial, syncing a passive viewer on every tick at ``speed`` x real time."""
    from .eval.trial import run_trial

    state: dict = {}

    def on_tick(scene) -> None:
        if "viewer" not in state:
            state["viewer"] = viewer_module.launch_passive(scene.model, scene.data)
            state["wall0"], state["sim0"] = time.perf_counter(), float(scene.data.time)
        v = state["viewer"]
        if not v.is_running():  # the user closed the window: the trial goes on unseen
            return
        v.sync()
        ahead = (float(scene.data.time) - state["sim0"]) / speed - (time.perf_counter() - state["wall0"])
        if ahead > 0:
            time.sleep(ahead)

    try:
        result = run_trial(task, policy, spec.seed, split=spec.split, on_tick=on_tick, policy_name=spec.policy,
                           sensor=spec.sensor_model(), refinement_config=spec.refinement())
    finally:
        policy.close()
    print(f"{task.name} / {spec.policy} / seed {spec.seed}: {'success' if result.success else result.failure}"
          f"{': ' + result.detail if result.detail and not result.success else ''}")
    v = state.get("viewer")
    if v is not None:
        while v.is_running():  # the last state stays on screen until the window is closed
            time.sleep(0.05)
        v.close()
    return 0 if result.success else 1


if __name__ == "__main__":
    sys.exit(main())
