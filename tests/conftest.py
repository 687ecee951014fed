"""Shared fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture
def fake_run_job(monkeypatch):
    """``fake_run_job(result_of)``: every trial through a pool's ``run_job`` (one process: ``--workers 1``) becomes
    ``result_of(job)``, no physics; returns the list of jobs run, in order."""
    from simassembly.eval import runner

    def install(result_of) -> list:
        ran: list = []

        def fake(job, policies, on_tick=None):
            ran.append(job)
            return result_of(job)

        monkeypatch.setattr(runner, "run_job", fake)
        return ran

    return install
