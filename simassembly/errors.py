"""The project's exceptions: one root, a subclass per kind of bad input or failure."""

from __future__ import annotations

from collections.abc import Iterable


class SimAssemblyError(Exception):
    """Root of every error simassembly raises on purpose."""


class ConfigError(SimAssemblyError):
    """A task file, a flag or a config value is malformed or out of range."""


class UnknownNameError(ConfigError):
    """A name (task, policy, joint, site...) is not one of the valid choices."""

    def __init__(self, kind: str, name: str, choices: Iterable[str]):
        self.kind, self.name, self.choices = kind, name, sorted(choices)
        super().__init__(f"unknown {kind} {name!r}; valid choices: {', '.join(self.choices)}")


class CheckpointError(SimAssemblyError):
    """A policy checkpoint is missing or corrupt."""


class PlanningError(SimAssemblyError):
    """No feasible grasp or waypoint (IK failed, unreachable pose). ``reason`` names it."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


class PolicyError(SimAssemblyError):
    """A policy failed at run time: it raised, returned a pose that is not a finite rigid transform, or its
    server did not answer. A trial it ends is recorded as ``policy_error``, an infrastructure failure that
    success rates exclude and ``--resume`` runs again."""


class InfrastructureError(SimAssemblyError):
    """The machine, not the input or the trial, failed: no OpenGL renderer, a disk or encoder fault.

    Such a fault says nothing about a policy, so it must never be recorded as a trial's result."""


class ActionError(SimAssemblyError, ValueError):
    """A gymnasium action is malformed (shape, dtype, NaN/Inf, out of the action space's bounds)."""
