"""Provenance: which code produced a result. The git commit of a checkout, the digest of an installed package."""

from __future__ import annotations

import hashlib
import os
import subprocess
from importlib import resources
from pathlib import Path


def git_commit(exclude: Path | None = None) -> str:
    """HEAD's sha of the checkout this code runs from, flagged when tracked files differ from it (outside
    ``exclude``, the results folder itself, wherever it lies); an installed wheel is named by its version and
    the digest of its files (:func:`package_digest`)."""
    try:
        here = Path(str(resources.files("simassembly")))  # git finds the checkout above it, if there is one
        root = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=here, capture_output=True, text=True,
                              check=True).stdout.strip()
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        spec = ["--", "."]
        if exclude is not None and Path(exclude).resolve().is_relative_to(Path(root).resolve()):
            spec.append(f":(exclude){Path(exclude).resolve()}")  # outside the checkout it cannot make it dirty
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", *spec], cwd=root, capture_output=True,
                               text=True, check=True).stdout.strip()
        return sha + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        from . import __version__

        try:
            return f"simassembly {__version__} (installed, not a git checkout; package sha256 {package_digest()[:16]})"
        except OSError:
            return f"simassembly {__version__} (installed, not a git checkout)"


def package_digest() -> str:
    """sha256 over the installed package's Python files and shipped data (task files, robot model,
    checkpoints), by relative path: equal digests mean the same code and data."""
    root = Path(str(resources.files("simassembly")))
    files = []
    for folder, dirs, names in os.walk(root, followlinks=True):  # data/ links to the checkout's folders
        dirs[:] = [d for d in dirs if d != "__pycache__" and not d.startswith(".")]
        files += [Path(folder) / n for n in names if not n.endswith((".pyc", ".lock")) and not n.startswith(".")]
    h = hashlib.sha256()
    for path in sorted(files):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()
