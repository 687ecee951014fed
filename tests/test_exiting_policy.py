"""A policy that calls sys.exit (in its factory or in predict) is a policy failure, never a passing run or gate."""

from __future__ import annotations

import json
import sys
import textwrap

import pytest

from simassembly.regress import main as regress_main
from simassembly.run import main as run_main

MODULE = textwrap.dedent('''
    import sys
    import numpy as np
    from simassembly.policies import Policy, PosePrediction

    class Quitter(Policy):
        name = "quitter"

        def predict(self, cloud_a, cloud_b):
            sys.exit(0)

    def exits_in_predict(task=None):
        return Quitter()

    def exits_when_made(task=None):
        sys.exit(0)
''')


@pytest.fixture
def quitter(tmp_path, monkeypatch):
    (tmp_path / "quitter_policy.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "quitter_policy"
    sys.modules.pop("quitter_policy", None)


def test_a_factory_that_exits_is_bad_input(quitter, capsys):
    assert run_main(["--task", "bread", "--trials", "1", "--policy", f"{quitter}:exits_when_made"]) == 2
    assert "its factory raised SystemExit" in capsys.readouterr().err


@pytest.mark.slow
def test_a_predict_that_exits_is_a_policy_error_and_fails_the_run_and_the_gate(quitter, tmp_path, capsys):
    out = tmp_path / "r.json"
    assert run_main(["--task", "bread", "--trials", "1", "--sensor", "ideal", "--policy", f"{quitter}:exits_in_predict",
                     "--out", str(out)]) == 1
    trial = json.loads(out.read_text())["trials"][0]
    assert trial["failure"] == "policy_error" and "SystemExit" in trial["detail"]
    baseline = tmp_path / "b.json"
    baseline.write_text(json.dumps({"tolerance": 0, "q": {"policy": f"{quitter}:exits_in_predict", "sensor": "ideal",
                                                          "bread": {"seed": 0, "trials": 1, "successes": 0}}}))
    assert regress_main(["--baseline", str(baseline), "--workers", "1"]) == 1  # the gate fails: nothing was measured
    assert "POLICY_ERROR" in capsys.readouterr().out
