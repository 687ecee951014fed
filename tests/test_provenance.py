"""Provenance: the commit is the checkout's wherever the output goes; an installed package names its version."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from simassembly import provenance

REPO = Path(__file__).resolve().parents[1]


def _in_checkout() -> bool:
    return subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True).returncode == 0


@pytest.mark.skipif(not _in_checkout(), reason="not a git checkout")
def test_the_commit_is_recorded_for_an_output_outside_the_checkout(tmp_path):
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    inside, outside = provenance.git_commit(REPO / "results"), provenance.git_commit(tmp_path / "elsewhere")
    assert inside.startswith(head) and outside.startswith(head)


def test_an_installed_package_is_named_by_version_and_digest(monkeypatch):
    def no_git(*a, **k):
        raise OSError("no git here")

    monkeypatch.setattr(provenance.subprocess, "run", no_git)
    monkeypatch.setattr(provenance, "package_digest", lambda: "ab" * 32)
    assert provenance.git_commit() == "simassembly 0.1.0 (installed, not a git checkout; package sha256 abababababababab)"
