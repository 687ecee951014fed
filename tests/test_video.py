"""Offline video: mp4s decode to sim duration x fps frames, rendering leaves the physics alone, bad flags exit 2."""

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v2 as imageio
import numpy as np
import pytest

from simassembly.errors import ConfigError
from simassembly.eval.trial import run_trial, trial_rng
from simassembly.policies import make_policy
from simassembly.run import main as run_main
from simassembly.sim.scene import build_trial_scene
from simassembly.sim.video import TrialVideo, VideoSpec, parse_video_size
from simassembly.tasks import get_task


def _frames(path):
    return imageio.mimread(str(path), memtest=False)


def test_parse_video_size():
    assert parse_video_size("320x240") == (320, 240)
    assert parse_video_size("64X48") == (64, 48)
    for bad in ("320", "axb", "321x240", "8x8", "320x-240", "99999x240"):
        with pytest.raises(ConfigError, match="--video-size"):
            parse_video_size(bad)


@pytest.mark.slow
def test_video_frame_count_and_physics_unchanged(tmp_path):
    task, fps = get_task("bread"), 5.0
    plain = run_trial(task, make_policy("oracle"), seed=0)
    video = TrialVideo(VideoSpec(str(tmp_path), width=96, height=72, fps=fps, wrist=True), "bread", "oracle", 0)
    filmed = run_trial(task, make_policy("oracle"), seed=0, on_tick=video.on_tick)
    path = video.finish(filmed.success, filmed.failure, filmed.detail)
    # rendering only reads MjData: bit-identical trial
    assert (plain.success, plain.failure, plain.sim_time) == (filmed.success, filmed.failure, filmed.sim_time)
    assert np.array_equal(plain.final_pose_a, filmed.final_pose_a)
    assert np.array_equal(plain.final_pose_b, filmed.final_pose_b)
    frames = _frames(path)
    assert path.name == "bread_oracle_seed0.mp4"
    assert abs(len(frames) - filmed.sim_time * fps) <= 1, (len(frames), filmed.sim_time)
    assert frames[0].shape == (72, 192, 3)  # scene camera | wrist
    # the outcome is written on the last second: green "SUCCESS" text in the bottom band, not before
    def green(f):
        band = f[-16:].astype(int)
        return int(((band[..., 1] > 150) & (band[..., 0] < 140) & (band[..., 2] < 140)).sum())
    assert green(frames[-1]) > 5 and green(frames[0]) == 0


def test_video_of_a_trial_without_ticks_is_a_still(tmp_path):
    task = get_task("cup")
    scene = build_trial_scene(task, task.test_seeds[0], trial_rng(0))
    v = TrialVideo(VideoSpec(str(tmp_path), width=64, height=48, fps=4.0, wrist=False), "cup", "x", 0)
    frames = _frames(v.finish(False, "unreachable", "no grasp approaches A from above", scene=scene))
    assert len(frames) == 4 and frames[0].shape == (48, 64, 3)


@pytest.mark.slow
def test_cli_video_files_and_render_timing(tmp_path, capsys):
    out, vids = tmp_path / "r.json", tmp_path / "vids"
    assert run_main(["--task", "bread", "--policy", "oracle", "--trials", "1", "--seed", "1", "--json", str(out), "--video", str(vids),
                     "--video-size", "64x48", "--video-fps", "2", "--no-video-wrist"]) == 0
    assert "rendering" in capsys.readouterr().out
    assert [p.name for p in vids.iterdir()] == ["bread_oracle_seed1.mp4"]
    t = json.loads(out.read_text())["trials"][0]
    assert t["timings"]["video"] > 0
    assert abs(len(_frames(vids / "bread_oracle_seed1.mp4")) - 2 * t["sim_time"]) <= 1


@pytest.mark.parametrize("flags, bad", [
    (["--video-size", "100"], "100"), (["--video-size", "33x24"], "33"), (["--video-fps", "0"], "0"),
    (["--video-camera", "cam_top"], "cam_top"),
])
def test_cli_bad_video_flags_exit_2(tmp_path, capsys, flags, bad):
    assert run_main(["--task", "bread", "--trials", "1", "--video", str(tmp_path / "v"), *flags]) == 2
    err = capsys.readouterr().err
    assert bad in err
    if "--video-camera" in flags:
        assert "cam_left" in err and "cam_front" in err
    assert not (tmp_path / "v").exists()


@pytest.mark.parametrize("flags", [["--video-size", "10x10x"], ["--video-fps", "5"], ["--no-video-wrist"], ["--video-msaa", "4"],
                                   ["--video-camera", "cam_front"]])
def test_a_video_flag_without_video_is_refused(capsys, flags):
    assert run_main(["--task", "bread", "--trials", "1", "--policy", "oracle", *flags]) == 2
    assert f"{flags[0]}: sets up the videos, so it needs --video DIR" in capsys.readouterr().err
