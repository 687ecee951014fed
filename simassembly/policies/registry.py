"""Policies by spec: a built-in name, an installed plugin, a ``module:Factory`` path or a remote server.

A *policy spec* (``--policy``) is one of (docs/guides/own_policy.md, "Adding a policy"):

* a built-in name (:data:`BUILTIN_NAMES`: the oracles and every learned checkpoint folder);
* the name of an entry point in the group ``simassembly.policies`` of an installed package;
* ``package.module:Factory``, a class or callable importable from ``sys.path``;
* ``remote://HOST:PORT``, a policy served by ``python -m simassembly.serve``;
* ``object://LABEL``, a policy object made in the calling process and handed to ``simassembly.evaluate``: it is
  never built from the spec (:func:`make_policy` refuses it), and its trials run in that process.

A factory is called as ``factory(task=<task name>, **options)`` with the run's ``--policy-opt
key=value`` options (strings; the factory parses them) and must return a :class:`Policy`. Options a
policy does not take are an error, never silently dropped: built-ins declare theirs, a plugin's are
the keyword parameters of its factory's signature.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import math
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from ..errors import ConfigError, SimAssemblyError, UnknownNameError
from .base import Policy
from .boundary import GuardedPolicy, call_policy
from .learned import LEARNED

ENTRY_POINT_GROUP = "simassembly.policies"
REMOTE_SCHEME = "remote://"
IN_PROCESS_SCHEME = "object://"
_IN_PROCESS = re.compile(r"^object://[A-Za-z0-9][A-Za-z0-9_.+-]*$")
_OPTION_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_FACTORY_PATH = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")

PolicyOptions = tuple[tuple[str, str], ...]  # sorted (key, value) pairs: hashable, picklable, JSON as a list


def parse_pose_noise(text: str) -> tuple[float, float]:
    """``"MM,DEG"`` -> (metres, radians); both finite and non-negative."""
    try:
        mm, deg = (float(p) for p in str(text).split(","))
    except ValueError:
        raise ConfigError(f"pose_noise {text!r}: expected MM,DEG, e.g. 30,20") from None
    if mm < 0 or deg < 0 or not math.isfinite(mm + deg):
        raise ConfigError(f"pose_noise {text!r}: both values must be finite and >= 0")
    return mm / 1000.0, math.radians(deg)


def parse_policy_options(pairs: Iterable[str]) -> PolicyOptions:
    """``["key=value", ...]`` (``--policy-opt``, repeatable) -> sorted pairs; a key given twice is an error."""
    out: dict[str, str] = {}
    for text in pairs:
        key, sep, value = str(text).partition("=")
        key = key.strip()
        if not sep or not _OPTION_KEY.match(key):
            raise ConfigError(f"--policy-opt {text!r}: expected KEY=VALUE with KEY an identifier, e.g. checkpoint=path/to.pt")
        if key in out:
            raise ConfigError(f"--policy-opt {key}: given twice ({out[key]!r} and {value!r})")
        out[key] = value
    return tuple(sorted(out.items()))


def options_tuple(options: Mapping[str, object] | PolicyOptions | None) -> PolicyOptions:
    """Any form of options (mapping, pairs, a results file's list of lists) as sorted string pairs."""
    if not options:
        return ()
    items = options.items() if isinstance(options, Mapping) else options
    try:
        return tuple(sorted((str(k), str(v)) for k, v in items))
    except (TypeError, ValueError):
        raise ConfigError(f"policy options {options!r}: expected key=value pairs") from None


@dataclass(frozen=True)
class Builtin:
    """A policy that ships with the suite: its factory and the options it takes."""

    factory: Callable[..., Policy]
    options: tuple[str, ...]
    description: str


def _oracle(task: str | None = None) -> Policy:
    from .oracle import OraclePolicy

    return OraclePolicy()


def _noisy_oracle(task: str | None = None, pose_noise: str = "30,20", noise_on: str = "both") -> Policy:
    from .oracle import NoisyOraclePolicy

    return NoisyOraclePolicy(*parse_pose_noise(pose_noise), noise_on=noise_on)


def _learned(name: str) -> Callable[..., Policy]:
    def make(task: str | None = None, checkpoint: str | None = None, threads: str = "1") -> Policy:
        from .learned import LearnedPosePolicy

        try:
            n_threads = int(threads)
        except ValueError:
            n_threads = 0
        if not 1 <= n_threads <= 64:
            raise ConfigError(f"policy option threads={threads!r}: expected an integer in 1..64")
        return LearnedPosePolicy(name, task=task, checkpoint=checkpoint or None, threads=n_threads)

    return make


BUILTINS: dict[str, Builtin] = {
    "oracle": Builtin(_oracle, (), "reads the true poses: the pipeline's own ceiling, not a result"),
    "noisy-oracle": Builtin(_noisy_oracle, ("pose_noise", "noise_on"),
                            "the true poses moved by exactly MM and turned DEG (pose_noise=MM,DEG; noise_on=both|a|b)"),
    **{n: Builtin(_learned(n), ("checkpoint", "threads"), spec.description) for n, spec in LEARNED.items()},
}
BUILTIN_NAMES = tuple(sorted(BUILTINS))


def plugin_names() -> list[str]:
    """Policies that installed packages add through the ``simassembly.policies`` entry-point group."""
    return sorted({ep.name for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)})


def policy_choices() -> list[str]:
    """Every name ``--policy`` accepts as a bare name (built-ins and plugins), for messages and ``--help``."""
    return sorted(set(BUILTIN_NAMES) | set(plugin_names()))


def check_policy_spec(spec: object, where: str = "--policy") -> str:
    """``spec`` if it has the form of a policy spec (a known name, ``package.module:Factory`` or
    ``remote://...``), without building the policy; otherwise the error that lists the valid forms."""
    if isinstance(spec, str) and (spec in BUILTINS or spec.startswith(REMOTE_SCHEME) or _FACTORY_PATH.match(spec)
                                  or _IN_PROCESS.match(spec) or spec in plugin_names()):
        return spec
    raise UnknownNameError(f"policy ({where})", str(spec), [*policy_choices(), "package.module:Factory", "remote://HOST:PORT"])


def _load_entry_point(name: str) -> Callable[..., object]:
    eps = [ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if len(eps) > 1:
        raise ConfigError(f"policy {name!r}: {len(eps)} installed packages define it ({', '.join(ep.value for ep in eps)})")
    # a plugin that fails to import (or exits, or hangs in its import) must name itself, not crash the run
    return call_policy(f"policy {name!r}: its entry point {eps[0].value!r} does not load; it", eps[0].load, ConfigError)


class _ImportFailed(ConfigError):
    pass


def _import(module_name: str) -> object:
    try:
        return importlib.import_module(module_name)
    except ImportError as exc:  # kept apart from the module's other failures: "not on the path" is its own message
        raise _ImportFailed(str(exc)) from exc


def _load_factory_path(spec: str) -> Callable[..., object]:
    module_name, _, attr = spec.partition(":")
    try:
        obj: object = call_policy(f"--policy {spec}: importing {module_name!r}", lambda: _import(module_name), ConfigError)
    except _ImportFailed as exc:
        raise ConfigError(f"--policy {spec}: cannot import module {module_name!r} ({exc}); "
                          f"expected package.module:Factory on the Python path, or one of: {', '.join(policy_choices())}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"--policy {spec}: module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ConfigError(f"--policy {spec}: {attr!r} is not a class or callable")
    return obj  # type: ignore[return-value]


def _check_options(factory: Callable[..., object], options: PolicyOptions, spec: str) -> None:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):  # a builtin without a signature: let the call decide
        return
    params = sig.parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return
    takes = [n for n, p in params.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and n != "task"]
    unknown = [k for k, _ in options if k not in takes]
    if unknown:
        raise ConfigError(f"policy {spec!r} takes no option {unknown[0]!r}; its options: {', '.join(takes) or '(none)'}")


def make_policy(spec: str, task: str | None = None, options: Mapping[str, object] | PolicyOptions | None = None) -> Policy:
    """The policy of ``spec`` for ``task`` with ``options``; every problem is a :class:`ConfigError` naming it."""
    opts = options_tuple(options)
    if not isinstance(spec, str) or not spec:
        raise ConfigError(f"--policy {spec!r}: expected a policy name, package.module:Factory or remote://HOST:PORT")
    if spec.startswith(IN_PROCESS_SCHEME):
        raise ConfigError(f"policy {spec!r} names a policy object of the process that made it; it cannot be built from "
                          "its spec (a worker process or a server cannot see it): run it with simassembly.evaluate(policy_object, "
                          "workers=1), or give a spec: package.module:Factory")
    if spec.startswith(REMOTE_SCHEME):
        from .remote import RemotePolicy

        return RemotePolicy.from_spec(spec, task=task, options=dict(opts))
    if spec in BUILTINS:
        b = BUILTINS[spec]
        unknown = [k for k, _ in opts if k not in b.options]
        if unknown:
            raise ConfigError(f"policy {spec!r} takes no option {unknown[0]!r}; its options: {', '.join(b.options) or '(none)'}")
        return call_policy(f"policy {spec!r}: loading it", lambda: b.factory(task=task, **dict(opts)), ConfigError,
                           passes=(SimAssemblyError,))  # a missing checkpoint says so itself
    if _FACTORY_PATH.match(spec):
        factory = _load_factory_path(spec)
    elif spec in plugin_names():
        factory = _load_entry_point(spec)
    else:
        check_policy_spec(spec)
        raise AssertionError("unreachable: check_policy_spec raised")  # pragma: no cover
    _check_options(factory, opts, spec)
    # the user's factory: a sys.exit, a stray KeyboardInterrupt or a hang in it is its failure, never the run's end
    policy = call_policy(f"policy {spec!r}: its factory", lambda: factory(task=task, **dict(opts)), ConfigError)
    return GuardedPolicy(policy, spec)  # checks it is a Policy; reads uses_ground_truth once
