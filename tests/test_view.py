"""simassembly view: MuJoCo's viewer at a trial's start, or a trial played tick by tick; no display, exit 2."""

from __future__ import annotations

import sys
import time
import types

import numpy as np
import pytest

from simassembly.view import main as view_main


class FakeViewer:
    """What mujoco.viewer gives: launch (blocking) and launch_passive (a handle synced per tick)."""

    def __init__(self):
        self.launched, self.syncs, self.models = [], 0, []
        self.last_sync = time.monotonic()

    def launch(self, model, data):
        self.launched.append((model, data.qpos.copy()))

    def launch_passive(self, model, data):
        self.models.append(model)
        self.last_sync = time.monotonic()
        viewer = self

        class Handle:
            def __init__(self):
                self.open = True

            def is_running(self):  # the user closes the window 0.2 s after the last frame
                return self.open and time.monotonic() - viewer.last_sync < 0.2

            def sync(self):
                viewer.syncs += 1
                viewer.last_sync = time.monotonic()

            def close(self):
                self.open = False

        handle = Handle()
        self.handle = handle
        return handle


@pytest.fixture
def fake_viewer(monkeypatch):
    import mujoco

    fake = FakeViewer()
    module = types.SimpleNamespace(launch=fake.launch, launch_passive=fake.launch_passive)
    monkeypatch.setattr(mujoco, "viewer", module, raising=False)
    monkeypatch.setitem(sys.modules, "mujoco.viewer", module)
    monkeypatch.setenv("DISPLAY", ":99")
    return fake


def test_without_a_display_it_exits_2_before_any_work(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert view_main(["--task", "bread", "--seed", "3"]) == 2
    assert "needs a display" in capsys.readouterr().err


@pytest.mark.parametrize("argv, needle", [
    (["--task", "nope"], "unknown task"),
    (["--task", "bread", "--seed", "-1"], "--seed -1"),
    (["--task", "bread", "--speed", "2"], "need --play"),
    (["--task", "bread", "--play", "oracle", "--speed", "0"], "--speed 0"),
    (["--task", "bread", "--play", "nope"], "unknown policy"),
    (["--task", "bread", "--split", "dev"], "dev"),
])
def test_bad_input_exits_2(fake_viewer, capsys, argv, needle):
    assert view_main(argv) == 2
    assert needle in capsys.readouterr().err
    assert not fake_viewer.launched and not fake_viewer.models


def test_the_viewer_opens_at_the_trials_start(fake_viewer):
    from simassembly.eval.trial import setup_trial
    from simassembly.tasks import get_task

    assert view_main(["--task", "bread", "--seed", "3"]) == 0
    (model, qpos), = fake_viewer.launched
    want = setup_trial(get_task("bread"), 3).scene.data.qpos
    assert np.array_equal(qpos, want)  # the objects where trial 3 puts them, the arm at its start


@pytest.mark.slow
def test_a_played_trial_syncs_the_viewer_every_tick_and_prints_its_outcome(fake_viewer, capsys):
    assert view_main(["--task", "bread", "--seed", "0", "--play", "oracle", "--sensor", "ideal", "--speed", "100"]) == 0
    out = capsys.readouterr().out
    assert "bread / oracle / seed 0:" in out and fake_viewer.syncs > 100
