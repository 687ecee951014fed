"""Checks for where a command writes, made before it does any work: a bad path fails fast with exit 2.

* :func:`check_output_file`: a file the command will write (and may replace atomically);
* :func:`check_output_dir`: a folder it will fill;
* :class:`ResultsLock`: an exclusive lock so that two runs never write the same results file;
* :func:`replace_atomically`, :func:`write_json_atomic`, :func:`write_text_atomic`, :func:`copy_file_atomic`:
  the one way a command writes a file: readers see it whole or not at all, and a link planted at its name or at
  a temporary name is replaced, never followed;
* :func:`output_subdir`: a folder the command makes inside one it was given, refused when a link stands there;
* :func:`path_component`: the one sanitiser for every name (task, policy spec, label) that becomes part of a path.

Every refusal is a :class:`~simassembly.errors.ConfigError` that names the flag, the path and what is
wrong with it. Writability is probed by creating and removing a temporary file in the folder: the
permission bits say nothing for root, and nothing for read-only mounts.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO

from .errors import ConfigError

PROBE_PREFIX = ".simassembly-probe-"


def _kind(mode: int) -> str:
    """What a file of this ``st_mode`` is, in words."""
    if stat.S_ISREG(mode):
        return "a regular file"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    return "not a regular file"


def _probe_folder(folder: Path, what: str, path: Path | str) -> None:
    """Raise unless a file can be created (and removed) in ``folder``."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=PROBE_PREFIX)
    except OSError as exc:
        raise ConfigError(f"{what} {path}: cannot write in the folder {folder} ({exc.strerror or exc})") from exc
    os.close(fd)
    try:
        os.unlink(tmp)
    except OSError:
        pass  # the folder took a file: writable is what was asked


def _check_creatable(path: Path, what: str, shown: Path | str) -> None:
    """``path`` does not exist: its nearest existing ancestor must be a folder we can write in."""
    anc = path.parent
    while True:
        try:
            st = anc.stat()
            break
        except (FileNotFoundError, NotADirectoryError):
            if anc.parent == anc:
                raise ConfigError(f"{what} {shown}: none of its parent folders exists") from None
            anc = anc.parent
        except OSError as exc:
            raise ConfigError(f"{what} {shown}: cannot inspect {anc} ({exc.strerror or exc})") from exc
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{what} {shown}: {anc} is {_kind(st.st_mode)}, not a folder")
    _probe_folder(anc, what, shown)


def _resolve(path: Path, what: str) -> Path:
    """``path`` with symbolic links followed (a dangling link resolves to the absent target)."""
    try:
        return Path(os.path.realpath(path, strict=False))
    except OSError as exc:  # a symlink loop
        raise ConfigError(f"{what} {path}: cannot resolve the path ({exc.strerror or exc})") from exc


def _inspect(path: str | os.PathLike, what: str) -> tuple[Path, Path | str, os.stat_result | None]:
    """``path`` resolved, how to show it, and its stat; ``None`` for an absent path, checked creatable."""
    given = Path(path)
    if str(path) == "":
        raise ConfigError(f"{what}: the path is empty")
    target = _resolve(given, what)
    shown = given if target == given.absolute() else f"{given} (-> {target})"
    try:
        return target, shown, target.stat()
    except (FileNotFoundError, NotADirectoryError):  # absent, or under a file: the ancestors say which
        _check_creatable(target, what, shown)
        return target, shown, None
    except OSError as exc:
        raise ConfigError(f"{what} {shown}: cannot inspect it ({exc.strerror or exc})") from exc


def _stream_of(path: Path) -> str:
    """What stream ``path`` names (``/dev/stdout``, ``/dev/fd/N``, ``/proc/self/fd/N``), or ""."""
    text = os.path.abspath(path)
    if text in ("/dev/stdout", "/dev/stderr", "/dev/stdin"):
        return f"the stream {text}"
    if text.startswith("/dev/fd/") or re.match(r"^/proc/[^/]+/fd/", text):
        return "a file descriptor of a process"
    return ""


def check_output_file(path: str | os.PathLike, what: str) -> Path:
    """Check that the command may write the file ``path``; return the path to write.

    Accepted: an absent path whose folder exists and is writable (or can be created: the nearest
    existing ancestor is a writable folder), or a regular file that can be opened for writing and whose
    folder is writable (an atomic write replaces it by a rename there). A symbolic link is followed and
    its target checked the same way; the *resolved* path is returned so that the caller writes through
    the link instead of replacing it with a plain file. A folder, a FIFO, a socket or a device is refused
    with a :class:`ConfigError` naming the path and what it is. Nothing is created or changed.
    """
    stream = _stream_of(Path(path))
    if stream:  # /dev/stdout resolves to the file the shell redirected it to: replacing that would lose the output
        raise ConfigError(f"{what} {path}: is {stream}, not a file; the command replaces its output files whole (and "
                          "--resume reads them back): give a file path")
    target, shown, st = _inspect(path, what)
    if st is None:
        return target
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{what} {shown}: is {_kind(st.st_mode)}, not a regular file that can be written")
    for fd, name in ((1, "stdout"), (2, "stderr")):
        try:
            out = os.fstat(fd)
        except OSError:
            continue
        if (out.st_dev, out.st_ino) == (st.st_dev, st.st_ino):
            raise ConfigError(f"{what} {shown}: is the file this command's {name} goes to; replacing it would lose what "
                              "the command prints: give another file")
    # open without O_TRUNC: proves write access (also on read-only mounts) and changes nothing
    try:
        os.close(os.open(target, os.O_WRONLY | getattr(os, "O_NONBLOCK", 0)))
    except OSError as exc:
        raise ConfigError(f"{what} {shown}: the file cannot be written ({exc.strerror or exc})") from exc
    _probe_folder(target.parent, what, shown)
    return target


def check_output_dir(path: str | os.PathLike, what: str, force: bool = False) -> Path:
    """Check that the command may fill the folder ``path``; return it with symbolic links resolved.

    Accepted: an absent path that can be created (the nearest existing ancestor is a writable folder), an
    empty writable folder, or a non-empty writable folder when ``force`` is set (the refusal names
    ``--fresh``: files in it may be overwritten). A file, FIFO, socket or device is refused with a
    :class:`ConfigError`. Nothing is created or changed.
    """
    target, shown, st = _inspect(path, what)
    if st is None:
        return target
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{what} {shown}: is {_kind(st.st_mode)}, not a folder")
    _probe_folder(target, what, shown)
    if not force:
        entries = sorted(p.name for p in target.iterdir())
        if entries:
            listed = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
            raise ConfigError(f"{what} {shown}: the folder is not empty ({len(entries)} entries: {listed}); "
                              "pass --fresh to write into it anyway (files of the same name are replaced)")
    return target


class ResultsLock:
    """Exclusive, non-blocking lock on ``<path>.lock`` while a command writes the results file ``path``.

    ``with ResultsLock(path): ...`` refuses (:class:`ConfigError` naming the file) when another process
    holds the lock. The lock is an ``fcntl.flock`` on the lock file, so the kernel drops it when the
    process ends, crash or kill included; a lock file left behind by a dead process is simply reused.
    ``path`` is resolved first, so two symbolic links to one file share one lock. The lock file is
    removed on a clean exit. Locking a file already locked by this same process also refuses.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(os.path.realpath(path))
        self.lock_path = Path(f"{self.path}.lock")
        self._fd: int | None = None

    def acquire(self) -> ResultsLock:
        import fcntl

        if self._fd is not None:
            raise ConfigError(f"{self.path}: this lock is already held")
        self.lock_path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            try:
                fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise ConfigError(f"{self.path}: cannot create its lock file {self.lock_path} "
                                  f"({exc.strerror or exc})") from exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise ConfigError(f"{self.path}: another run is writing this results file "
                                      f"(its lock {self.lock_path} is held); wait for it to finish "
                                      "or write to another file") from None
                raise ConfigError(f"{self.path}: cannot lock {self.lock_path} ({exc.strerror or exc})") from exc
            # the holder we waited on may have removed the file it locked: lock the file now at the path
            try:
                same = os.stat(self.lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._fd = fd
                return self
            os.close(fd)

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.unlink(self.lock_path)  # while still held, so no one can lock the old file and then lose it
        except OSError:
            pass
        os.close(self._fd)  # closing drops the flock
        self._fd = None

    def __enter__(self) -> ResultsLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


# ----------------------------------------------------------------------------- atomic writes
def to_standard_json(value: object) -> object:
    """``value`` with every non-finite float replaced by ``None`` (JSON has no NaN or Infinity)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: to_standard_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_standard_json(v) for v in value]
    return value


def create_fresh(path: Path, suffix: str = ".tmp") -> tuple[int, str]:
    """A new file beside ``path`` (its folder made if absent) under a random hidden name, created exclusively
    (``O_EXCL``: never a link someone planted), with the permissions a plain ``open`` gives; returns (fd, name).
    The one way a writer gets the temporary it renames over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    umask = os.umask(0)
    os.umask(umask)
    os.fchmod(fd, 0o666 & ~umask)  # mkstemp's 0600 would hide results from other users
    return fd, tmp


def replace_atomically(path: Path, write: Callable[[IO], object], binary: bool = False) -> None:
    """Write ``path`` through ``write(file)`` into a temp file beside it, fsync, then rename over it: readers
    see old or new, never half. ``path`` must be a plain file path (the caller resolves links first)."""
    fd, tmp = create_fresh(path)
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, payload: dict) -> None:
    """``payload`` as standard JSON (no NaN), replaced atomically (:func:`replace_atomically`)."""
    replace_atomically(path, lambda f: json.dump(to_standard_json(payload), f, indent=1, allow_nan=False))


def write_text_atomic(path: Path, text: str) -> None:
    """``text`` (UTF-8) at ``path``, replaced atomically (:func:`replace_atomically`)."""
    replace_atomically(path, lambda f: f.write(text.encode("utf-8")), binary=True)


def copy_file_atomic(src: Path, dst: Path) -> None:
    """A copy of the file ``src`` at ``dst``, replaced atomically: a link at ``dst`` is replaced, not written through."""
    with open(src, "rb") as fin:
        replace_atomically(dst, lambda f: shutil.copyfileobj(fin, f), binary=True)


def output_subdir(root: Path, *parts: str) -> Path:
    """``root/parts[0]/parts[1]/...``, each level made if absent. ``root`` is a folder the user named (links in it
    were theirs to make); below it every level must be a real folder: a symbolic link or a file planted there (a shared
    results folder, an unpacked archive) raises :class:`ConfigError` naming it, so nothing is written elsewhere."""
    folder = Path(root)
    folder.mkdir(parents=True, exist_ok=True)
    for part in parts:
        if part != path_component(part):
            raise ConfigError(f"{root}: {part!r} is not a plain folder name")
        folder = folder / part
        try:
            os.mkdir(folder)
        except FileExistsError:
            pass
        st = os.lstat(folder)
        if not stat.S_ISDIR(st.st_mode):  # lstat: a link to a folder is not one
            raise ConfigError(f"{folder}: is {'a symbolic link' if stat.S_ISLNK(st.st_mode) else _kind(st.st_mode)}, "
                              "not a folder this command made; remove it or write elsewhere")
    return folder


_UNSAFE_RUN = re.compile(r"[^A-Za-z0-9_.+-]+")
MAX_COMPONENT = 96  # characters: a long remote address or label still leaves room for "_seed<S>.mp4" under NAME_MAX


def path_component(name: str) -> str:
    """``name`` as one safe file-name component: letters, digits and ``_ . + -`` kept, every other run of characters
    (``/``, ``:``, spaces, quotes, control characters) one ``_``, no leading dot or dash. A name that had to change
    gets a short digest of the original, so two names that differ only in what was replaced stay two files
    (``remote://h:5000`` -> ``remote_h_5000-1c0f3a``). ``..``, ``.``, an absolute path and the empty name are never
    returned."""
    text = str(name)
    safe = _UNSAFE_RUN.sub("_", text).lstrip(".-_") or "unnamed"
    if safe == text and len(safe) <= MAX_COMPONENT:
        return safe
    digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:6]
    return f"{safe[:MAX_COMPONENT - 7]}-{digest}"
