"""Control: plan the pick-and-insert and run it on the arm.

Modules, each importing only those above it (and ``sim``, never the reverse):

* ``arm``: the :class:`~.arm.Arm` protocol steps run on (tick, joint and TCP sensing, compliance);
* ``trajectory``: :class:`~.trajectory.Phase`, min-jerk timing, the joint-space :class:`~.trajectory.Segment` step;
* ``ik``: :class:`~.ik.IKConfig` and the mink :class:`~.ik.IKSolver` on the robot + arena model;
* ``insertion``: the :class:`~.insertion.GuardedInsertion` step (compliant spiral search, release, retreat);
* ``planner``: grasp choice and :func:`~.planner.plan_assembly`, a :class:`~.planner.Plan` of steps;
* ``executor``: the :class:`~.executor.Executor`, the Arm of a MuJoCo scene, which runs steps and
  judges each phase (missed grasp, drop, instability).
"""
