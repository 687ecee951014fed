"""The run spec: what a batch of trials asks for, the one thing that travels from a command line to a worker.

A :class:`RunSpec` is frozen, typed and validated when made. Three things are built from its fields and
nothing else, so a new run option is a field (with its help text) and its use in the trial:

* the command-line flags of every command that runs trials (:func:`add_spec_arguments`, :func:`spec_from_args`);
* the worker's job (``eval/runner.py``, ``TrialJob``: the task as read, this spec, a seed);
* every resume and cache key (:func:`run_identity` -> :func:`identity_sha256`, the one hash).

The identity of a run is what its trials' outcomes depend on: every field marked ``identity`` (all but the seed
range), the task file's digest, the sensor preset's digest, the policy's fingerprint, and the versions of
perception, refinement, planner and control. A store of trials (``eval/store.py``) is keyed by it.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields

from ..control.executor import CONTROL_VERSION
from ..control.planner import PLANNER_VERSION
from ..errors import ConfigError, UnknownNameError
from ..policies import PolicyOptions, check_policy_spec, options_tuple, parse_policy_options, policy_choices
from ..sim.sensor import DEFAULT_SENSOR, SensorModel, get_sensor, perception_tag, sensor_names
from ..tasks import TaskSpec
from ..tasks.refinement import RefinementConfig
from .trial import SPLITS

#: Version of the identity's layout; a store keyed with another is read through ``eval/store.py``'s migration.
IDENTITY_VERSION = 2


def _on_off(text: str) -> bool:
    if text not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"{text!r}: expected one of on, off")
    return text == "on"


def option(default, help: str | Callable[[], str], *, identity: bool = True, parse: Callable[[str], object] | None = None,
           show: Callable[[object], str] | None = None, metavar: str | None = None, repeat: bool = False,
           cli: bool = True, flag: str | None = None):
    """A :class:`RunSpec` field. ``help`` is its flag's help (or a function that words it); ``identity``: part of every resume and cache key;
    ``parse``: flag text -> value (default: the default's type); ``repeat``: the flag may be given many times
    (the field is a tuple of the texts); ``cli=False``: no flag (a front end sets it); ``flag``: its spelling when
    not the field's name (:func:`flag_of`)."""
    meta = dict(help=help, identity=identity, parse=parse, show=show, metavar=metavar, repeat=repeat, cli=cli, flag=flag)
    return field(default=default, metadata=meta)


def flag_of(name: str, cls: type | None = None) -> str:
    """The command-line flag of the field ``name``: ``sensor_noise_scale`` -> ``--sensor-noise-scale``."""
    f = {f.name: f for f in fields(cls or RunSpec)}.get(name)
    return (f.metadata.get("flag") if f is not None else None) or "--" + name.replace("_", "-")


@dataclass(frozen=True)
class RunSpec:
    """What a batch of trials asks for; every problem is a :class:`ConfigError` that names the flag and the value."""

    task: str = option("", "one of the tasks (python -m simassembly.run --help lists them), or PATH.toml", cli=False)
    policy: str = option("twobytwo", lambda: f"the pose policy, one of: {', '.join(policy_choices())}; or "
                         "package.module:Factory, or remote://HOST:PORT")
    policy_options: PolicyOptions = option((), "a policy option KEY=VALUE", metavar="KEY=VALUE", repeat=True,
                                     flag="--policy-opt")
    sensor: str = option(DEFAULT_SENSOR, lambda: f"the depth cameras' model (sim/sensor.py), one of: {', '.join(sensor_names())}")
    sensor_noise_scale: float = option(1.0, "factor on every noise magnitude of the sensor, >= 0; 0 is the ideal sensor",
                                       metavar="K")
    outline_refinement: bool = option(True, "turn A's estimate onto the sides of its outline seen from above, where the "
                                      "task's family promises one (docs/design.md, \"Estimate refinement\"): on or off",
                                      parse=_on_off, show=lambda v: "on" if v else "off", metavar="on|off")
    split: str = option("test", "the shape split, one of: " + ", ".join(SPLITS))
    seed: int = option(0, "the base seed: trial i uses seed+i", identity=False)
    trials: int = option(10, "the number of trials", identity=False)

    def __post_init__(self) -> None:
        check_policy_spec(self.policy, where="--policy")
        try:
            opts = options_tuple(self.policy_options) if _is_pairs(self.policy_options) else parse_policy_options(self.policy_options)
        except ConfigError as exc:
            raise ConfigError(f"--policy-opt: {exc}") from None
        object.__setattr__(self, "policy_options", opts)
        if self.sensor not in sensor_names():
            raise UnknownNameError("--sensor", self.sensor, sensor_names())
        k = self.sensor_noise_scale
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not (math.isfinite(k) and k >= 0):
            raise ConfigError(f"--sensor-noise-scale {k!r}: must be a finite number >= 0 (0: the ideal sensor)")
        object.__setattr__(self, "sensor_noise_scale", float(k))
        self.sensor_model()  # a preset from a plugin that does not load is bad input now, not in the first trial
        if not isinstance(self.outline_refinement, bool):
            raise ConfigError(f"--outline-refinement {self.outline_refinement!r}: expected on or off")
        if self.split not in SPLITS:
            raise UnknownNameError("--split", self.split, SPLITS)
        for name, lo in (("seed", 0), ("trials", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"{flag_of(name, type(self))} {v!r}: must be an integer >= {lo}")

    @property
    def seeds(self) -> range:
        return range(self.seed, self.seed + self.trials)

    def sensor_model(self) -> SensorModel:
        """The depth cameras' model: the preset with its noise scaled."""
        return get_sensor(self.sensor, self.sensor_noise_scale)

    def refinement(self) -> RefinementConfig:
        return RefinementConfig(outline=self.outline_refinement)


def _is_pairs(options: object) -> bool:
    return isinstance(options, tuple) and all(isinstance(kv, tuple) and len(kv) == 2 for kv in options)


# ----------------------------------------------------------------------------- identity and its one hash
def identity_fields(cls: type = RunSpec) -> tuple[str, ...]:
    """The fields of ``cls`` that change a trial's outcome (the seed range does not: it picks the trials)."""
    return tuple(f.name for f in fields(cls) if f.metadata.get("identity", False))


def sensor_digest(sensor: SensorModel) -> str:
    """sha256 of a sensor model's every parameter: a preset edited in place is another sensor."""
    return hashlib.sha256(json.dumps(dataclasses.asdict(sensor), sort_keys=True).encode()).hexdigest()


def run_identity(spec: RunSpec, task: TaskSpec, fingerprint: str | None, vary: Sequence[str] = ()) -> dict:
    """What the trials of ``spec`` on ``task`` depend on, as JSON values: the identity fields (less ``vary``,
    the axes a store's records carry themselves, e.g. a sweep's noise level), the task file's digest, the
    sensor's digest, the policy's ``fingerprint`` and the pipeline's versions. Where the task's family promises
    no outline the refinement never acts, so its switch is left out and either setting shares the key."""
    from ..tasks.outline import OUTLINE_REFINEMENT_VERSION, task_outline

    out: dict[str, object] = {"identity_version": IDENTITY_VERSION}
    for name in identity_fields(type(spec)):
        if name not in vary:
            value = getattr(spec, name)
            if name == "policy_options":  # a checkpoint is known by its bytes (the fingerprint), not by its path
                value = [list(kv) for kv in value if not (kv[0] == "checkpoint" and fingerprint)]
            out[name] = value
    outline_acts = task_outline(task) is not None
    if not outline_acts:
        out.pop("outline_refinement", None)
    out["task"] = task.name
    out["task_file_sha256"] = task.sha256
    out["policy_fingerprint"] = fingerprint
    if "sensor" not in vary:  # a store varying the scale keeps its preset's digest (at K = 1): an edited preset is another sensor
        out["sensor_sha256"] = sensor_digest(spec.sensor_model() if "sensor_noise_scale" not in vary else get_sensor(spec.sensor))
    out["versions"] = {"perception": perception_tag(spec.sensor_model()), "planner": PLANNER_VERSION, "control": CONTROL_VERSION,
                       **({"refinement": OUTLINE_REFINEMENT_VERSION} if outline_acts else {})}
    return out


def identity_sha256(identity: Mapping[str, object]) -> str:
    """The one hash of every resume and cache key: sha256 of the identity as canonical JSON."""
    return hashlib.sha256(json.dumps(identity, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def identity_diff(stored: Mapping[str, object], now: Mapping[str, object]) -> list[str]:
    """``"key: X in the file, Y now"`` for each key where two identities differ."""
    keys = list(now) + [k for k in stored if k not in now]
    return [f"{k}: {stored.get(k)!r} in the file, {now.get(k)!r} now" for k in keys if stored.get(k) != now.get(k)]


# ----------------------------------------------------------------------------- the command line, built from the fields
def _help(f: dataclasses.Field) -> str:
    text = f.metadata["help"]
    if not callable(text):
        return text
    try:  # a callable: choices known only once the registries are read
        return text()
    except ConfigError as exc:  # a broken plugin: the run reports it as bad input; the parser is still built
        return f"(its choices cannot be listed: {exc})"


def _show(f: dataclasses.Field, value: object) -> str:
    show = f.metadata.get("show")
    return show(value) if show else ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def add_spec_arguments(parser: argparse.ArgumentParser, cls: type = RunSpec, skip: Sequence[str] = (),
                       defaults: Mapping[str, object] | None = None) -> None:
    """One flag per field of ``cls`` (``--sensor-noise-scale`` for ``sensor_noise_scale``), its help from the field,
    its default the field's (or ``defaults``'). ``skip``: fields this command sets itself."""
    for f in fields(cls):
        meta = f.metadata
        if not meta.get("cli", False) or f.name in skip:
            continue
        shown = _show(f, (defaults or {}).get(f.name, f.default))
        kw: dict = dict(dest=f"spec_{f.name}", metavar=meta.get("metavar") or f.name.upper(), help=f"{_help(f)} [{shown or 'none'}]")
        if meta.get("repeat"):
            kw.update(action="append", default=None, help=f"{_help(f)} (repeatable)")
        else:
            kw.update(default=None, type=meta.get("parse") or type(f.default))
        parser.add_argument(flag_of(f.name, cls), **kw)
    parser.set_defaults(_spec_defaults=dict(defaults or {}))


def spec_from_args(args: argparse.Namespace, cls: type = RunSpec, **fixed) -> RunSpec:
    """The spec of parsed ``args`` (flags from :func:`add_spec_arguments`); ``fixed``: fields the command sets."""
    values = dict(getattr(args, "_spec_defaults", {}))
    for f in fields(cls):
        given = getattr(args, f"spec_{f.name}", None)
        if given is not None:
            values[f.name] = tuple(given) if f.metadata.get("repeat") else given
    values.update(fixed)
    return cls(**values)


def spec_argv(spec: RunSpec) -> list[str]:
    """The flags that ask for ``spec`` (those that differ from the defaults), e.g. to print a command to rerun."""
    out: list[str] = []
    for f in fields(type(spec)):
        v = getattr(spec, f.name)
        if not f.metadata.get("cli", False) or v == f.default:
            continue
        if f.metadata.get("repeat"):
            out += [x for kv in v for x in (flag_of(f.name, type(spec)), "=".join(kv))]
        else:
            show = f.metadata.get("show")
            out += [flag_of(f.name, type(spec)), show(v) if show else f"{v:g}" if isinstance(v, float) else str(v)]
    return out
