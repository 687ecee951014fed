"""The flags every front end shares, spelled one way in every ``python -m simassembly.X``.

* ``--task`` chooses tasks: repeatable and comma-separated (``--task cup,plug --task bread``);
* ``--out`` names what a command writes (a file or a folder, as its help says);
* ``--fresh`` starts over instead of continuing or reusing what is there;
* ``--checkpoint`` names a model file;
* ``--backend ray [--address HOST:PORT]`` runs trials on Ray (``eval/backends.py``).

Older spellings (``--tasks``, ``--json``, ``--csv``, ``--force``, ``--recompute``, ``--ray``) stay as aliases:
they work, and print a warning that names the new spelling. The run options themselves (policy, sensor,
seeds, ...) are flags built from the run spec's fields (``eval/spec.py``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .errors import ConfigError


def warn_old_spelling(old: str, new: str) -> None:
    print(f"warning: {old} is an old spelling of {new}; it still works, but use {new}", file=sys.stderr)


class _OldSpelling(argparse.Action):
    """An alias of a flag: does what the new flag does (``store``, ``store_true`` or a list) after a warning."""

    def __init__(self, option_strings, dest, new: str, wrapped: type[argparse.Action], **kw):
        self.new = new
        self.wrapped = wrapped(option_strings, dest, **kw)
        super().__init__(option_strings, dest, nargs=self.wrapped.nargs, const=self.wrapped.const,
                         default=argparse.SUPPRESS, help=argparse.SUPPRESS)

    def __call__(self, parser, namespace, values, option_string=None):
        warn_old_spelling(option_string, self.new)
        self.wrapped(parser, namespace, values, option_string)


def add_old_spelling(parser: argparse._ActionsContainer, old: str, new: str, dest: str,
                     action: type[argparse.Action] | str = "store", **kw) -> None:
    """``old`` as a hidden alias of ``new`` (which stores into ``dest``); using it warns."""
    wrapped = parser._registry_get("action", action, action) if isinstance(action, str) else action
    parser.add_argument(old, dest=dest, action=_OldSpelling, new=new, wrapped=wrapped, **kw)


class _TaskList(argparse.Action):
    """``--task a,b --task c`` -> ["a", "b", "c"]: repeats add, commas split, blanks and repeats drop."""

    def __call__(self, parser, namespace, values, option_string=None):
        have = list(getattr(namespace, self.dest, None) or [])
        for name in (x.strip() for x in str(values).split(",")):
            if name and name not in have:
                have.append(name)
        if not have:  # refused by tasks_of, where the front end reports bad input (exit 2)
            namespace._task_blank = f"{option_string} {values!r}"
        setattr(namespace, self.dest, have)


def add_task_argument(parser: argparse.ArgumentParser, help: str, required: bool = False,
                      default: Sequence[str] | None = None) -> None:
    """``--task`` (repeatable, comma-separated) into ``dest="tasks"``; ``--tasks`` is its old spelling.

    ``required``: one of the two spellings must be given (argparse checks a required flag by its own action, so
    the alias alone would not satisfy ``required=True`` on ``--task``; the two are one required group instead,
    and cannot be mixed in one command)."""
    where = parser.add_mutually_exclusive_group(required=True) if required else parser
    where.add_argument("--task", dest="tasks", action=_TaskList, metavar="TASK[,TASK...]",
                       help=f"{help} (repeatable; comma-separated)" + (f" [{','.join(default)}]" if default else ""))
    add_old_spelling(where, "--tasks", "--task", "tasks", _TaskList)
    if default is not None:
        parser.set_defaults(tasks=None)
        parser.set_defaults(_task_default=tuple(default))


def tasks_of(args: argparse.Namespace) -> list[str]:
    """The tasks ``--task`` named, or the parser's default; ConfigError for a ``--task`` that names none."""
    blank = getattr(args, "_task_blank", None)
    if blank is not None and not args.tasks:
        raise ConfigError(f"{blank}: name at least one task")
    return list(args.tasks) if args.tasks else list(getattr(args, "_task_default", ()))


def add_out_argument(parser: argparse.ArgumentParser, help: str, old: Sequence[str] = (), **kw) -> None:
    """``--out`` into ``dest="out"``; each of ``old`` (e.g. ``--json``) is a warning alias."""
    parser.add_argument("--out", dest="out", help=help, **kw)
    for spelling in old:
        add_old_spelling(parser, spelling, "--out", "out", type=kw.get("type"))


def add_fresh_argument(parser: argparse.ArgumentParser, help: str, old: Sequence[str] = ()) -> None:
    """``--fresh`` (a switch) into ``dest="fresh"``; each of ``old`` (e.g. ``--force``) is a warning alias."""
    parser.add_argument("--fresh", dest="fresh", action="store_true", help=help)
    for spelling in old:
        add_old_spelling(parser, spelling, "--fresh", "fresh", "store_true")
