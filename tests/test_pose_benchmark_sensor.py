"""The pose benchmark's test clouds are cached per sensor: clouds of one sensor never stand in for another's."""

from __future__ import annotations

import numpy as np
import pytest

from simassembly.errors import UnknownNameError
from simassembly.eval import pose_benchmark
from simassembly.eval.datasets import dataset_path


def test_each_sensor_has_its_own_cache_file(tmp_path):
    assert pose_benchmark.held_out_path(tmp_path, "cup") == dataset_path(tmp_path, "cup", "test")
    real = pose_benchmark.held_out_path(tmp_path, "cup", "realistic")
    double = pose_benchmark.held_out_path(tmp_path, "cup", "realistic", 2.0)
    assert len({real, double, dataset_path(tmp_path, "cup", "test")}) == 3
    assert real.parent == tmp_path and "/" not in real.name[len("cup_test_"):]


@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_clouds_of_another_sensor_are_rebuilt_not_reused(tmp_path):
    ideal = pose_benchmark.held_out_data("bread", 1, tmp_path)
    assert str(ideal["sensor"]) == "ideal"
    # a file at the ideal path that claims another sensor (as a file from a realistic build once did) is rebuilt
    path = dataset_path(tmp_path, "bread", "test")
    np.savez(path, **{**ideal, "sensor": np.array("realistic")})
    again = pose_benchmark.held_out_data("bread", 1, tmp_path)
    assert str(again["sensor"]) == "ideal"
    np.testing.assert_allclose(again["cam_cloud_a"], ideal["cam_cloud_a"])
    real = pose_benchmark.held_out_data("bread", 1, tmp_path, "realistic")
    assert str(real["sensor"]) == "realistic"
    assert pose_benchmark.held_out_path(tmp_path, "bread", "realistic").exists()
    # the noisy scan differs from the exact one; the full surface clouds do not depend on the sensor
    assert not np.array_equal(real["cam_cloud_a"], ideal["cam_cloud_a"])
    np.testing.assert_allclose(real["full_cloud_a"], ideal["full_cloud_a"])


def test_an_unknown_sensor_is_refused_before_any_shape_is_built(tmp_path):
    with pytest.raises(UnknownNameError, match="kinect_v1"):
        pose_benchmark.held_out_data("bread", 1, tmp_path, "perfect")
    assert not list(tmp_path.iterdir())


def test_bench_pose_rejects_a_bad_sensor_with_exit_2(tmp_path, capsys):
    from simassembly.bench_pose import main

    assert main(["--task", "bread", "--sensor", "lidar", "--data", str(tmp_path)]) == 2
    assert "lidar" in capsys.readouterr().err and not list(tmp_path.iterdir())
