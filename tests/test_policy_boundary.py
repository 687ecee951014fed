"""The policy boundary: a policy that hangs, lies after the fact, raises KeyboardInterrupt itself or changes its
uses_ground_truth answer is the policy's failure; a real Ctrl-C still stops the run."""

from __future__ import annotations

import json
import os
import signal
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from simassembly.errors import ConfigError, PolicyError
from simassembly.policies import Policy, PosePrediction, make_policy
from simassembly.policies.boundary import TIMEOUT_ENV, GuardedPolicy, call_policy, checked_prediction, policy_timeout
from simassembly.run import main as run_main

MODULE = textwrap.dedent('''
    import time
    import numpy as np
    from simassembly.policies import Policy, PosePrediction

    class Sleeper(Policy):
        name = "sleeper"

        def predict(self, cloud_a, cloud_b):
            while True:  # pure Python: the timer interrupts it where it stands
                time.sleep(0.01)

    class Turncoat(Policy):
        """Says False when it is checked, True whenever it is asked again."""
        name = "turncoat"
        reads = 0

        @property
        def uses_ground_truth(self):
            type(self).reads += 1
            return type(self).reads > 1

        def observe_ground_truth(self, truth):
            raise AssertionError("handed the truth")

        def predict(self, cloud_a, cloud_b):
            return PosePrediction(np.eye(4), np.eye(4))

    def hangs_when_made(task=None):
        time.sleep(3600)

    def interrupts_when_made(task=None):
        raise KeyboardInterrupt

    def sleeper(task=None):
        return Sleeper()

    def turncoat(task=None):
        Turncoat.reads = 0
        return Turncoat()
''')


@pytest.fixture
def bad_policies(tmp_path, monkeypatch):
    (tmp_path / "bad_policies.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "bad_policies"
    sys.modules.pop("bad_policies", None)


class Fixed(Policy):
    name = "fixed"

    def __init__(self, prediction=None):
        self.prediction = prediction or PosePrediction(np.eye(4), np.eye(4))

    def predict(self, cloud_a, cloud_b):
        return self.prediction


# ----------------------------------------------------------------------------- the call
def test_a_call_that_overruns_is_the_policys_error_and_the_timer_is_cleared():
    t0 = time.monotonic()
    with pytest.raises(PolicyError, match=r"predict did not return within 0.2 s"):
        call_policy("predict", lambda: time.sleep(30), timeout_s=0.2)
    assert time.monotonic() - t0 < 5
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)  # nothing left to fire later
    assert call_policy("predict", lambda: 7, timeout_s=0.2) == 7


def test_a_policys_own_keyboard_interrupt_or_exit_is_its_failure():
    def interrupt():
        raise KeyboardInterrupt

    with pytest.raises(PolicyError, match="raised KeyboardInterrupt"):
        call_policy("predict", interrupt)
    with pytest.raises(ConfigError, match="raised SystemExit"):
        call_policy("factory", lambda: sys.exit(3), ConfigError)


def test_a_real_ctrl_c_during_a_call_still_stops_the_run():
    threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT)).start()
    with pytest.raises(KeyboardInterrupt):
        call_policy("predict", lambda: time.sleep(10), timeout_s=30)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_a_call_off_the_main_thread_is_bounded_too():
    out = {}

    def worker():
        try:
            call_policy("predict", lambda: time.sleep(30), timeout_s=0.2)
        except PolicyError as exc:
            out["error"] = str(exc)

    t = threading.Thread(target=worker)
    t.start()
    t.join(10)
    assert "did not return within 0.2 s" in out.get("error", "")


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "abc", "1e9"])
def test_a_bad_timeout_setting_is_refused_by_name(monkeypatch, value):
    monkeypatch.setenv(TIMEOUT_ENV, value)
    with pytest.raises(ConfigError, match=TIMEOUT_ENV):
        policy_timeout()


# ----------------------------------------------------------------------------- its output
def test_a_prediction_written_after_it_was_made_is_checked_again():
    pred = PosePrediction(np.eye(4), np.eye(4))
    pred.m_a[0, 3] = np.nan  # valid when made, poisoned before it is used
    with pytest.raises(PolicyError, match="M_A"):
        checked_prediction(pred)
    sheared = PosePrediction(np.eye(4), np.eye(4))
    sheared.m_b[0, 1] = 0.5
    with pytest.raises(PolicyError, match="M_B"):
        GuardedPolicy(Fixed(sheared), "fixed").predict(np.zeros((4, 3)), np.zeros((4, 3)))
    good = PosePrediction(np.eye(4), np.eye(4))
    checked = checked_prediction(good)
    good.m_a[0, 3] = np.nan  # the copy the trial plans with does not change with the policy's object
    assert np.isfinite(checked.m_a).all()


def test_the_ground_truth_answer_is_read_once(bad_policies):
    policy = make_policy(f"{bad_policies}:turncoat", task="bread")
    assert policy.inner.reads == 1  # read when it was made
    assert policy.uses_ground_truth is False and policy.uses_ground_truth is False
    assert policy.inner.reads == 1  # and never again: a trial asks the boundary, not the policy
    with pytest.raises(PolicyError, match="not handed the ground truth"):
        policy.observe_ground_truth(None)


def test_a_policy_object_claiming_the_truth_is_refused():
    class Claims(Fixed):
        uses_ground_truth = True

    with pytest.raises(ConfigError, match="claims uses_ground_truth"):
        GuardedPolicy(Claims(), "mine")


# ----------------------------------------------------------------------------- the front end
def test_a_factory_that_hangs_or_interrupts_is_bad_input_with_exit_2(bad_policies, monkeypatch, tmp_path, capsys):
    monkeypatch.setenv(TIMEOUT_ENV, "0.5")
    out = tmp_path / "r.json"
    t0 = time.monotonic()
    assert run_main(["--task", "bread", "--trials", "1", "--policy", f"{bad_policies}:hangs_when_made", "--out", str(out)]) == 2
    assert time.monotonic() - t0 < 30
    assert "did not return within 0.5 s" in capsys.readouterr().err
    assert run_main(["--task", "bread", "--trials", "1", "--policy", f"{bad_policies}:interrupts_when_made",
                     "--out", str(out)]) == 2
    assert "raised KeyboardInterrupt" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_a_predict_that_hangs_is_a_policy_error_and_the_run_goes_on(bad_policies, monkeypatch, tmp_path):
    monkeypatch.setenv(TIMEOUT_ENV, "1")
    out = tmp_path / "r.json"
    assert run_main(["--task", "bread", "--trials", "2", "--sensor", "ideal", "--policy", f"{bad_policies}:sleeper",
                     "--on-policy-error", "continue",
                     "--out", str(out)]) == 1
    trials = json.loads(out.read_text())["trials"]
    assert [t["failure"] for t in trials] == ["policy_error", "policy_error"]
    assert all("did not return within 1 s" in t["detail"] for t in trials)
