"""The BOP export read back as a BOP reader would: every file and key of the format's definitions, and the depth
pixels of each object, back-projected with cam_K and taken into the model frame by cam_R_m2c / cam_t_m2c, lying
on the model's surface."""

from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest
import trimesh

from simassembly.dataset import main as dataset_main
from simassembly.eval.bop import DEPTH_SCALE, backproject_cv, read_pose, symmetries_info
from simassembly.geometry import Symmetry, axis_angle_to_matrix
from simassembly.meshpairs.surface import SurfaceDistance

SCENE_CAMERA_KEYS = {"cam_K", "depth_scale", "cam_R_w2c", "cam_t_w2c"}
GT_KEYS = {"obj_id", "cam_R_m2c", "cam_t_m2c"}
GT_INFO_KEYS = {"bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib", "visib_fract"}
MODEL_INFO_KEYS = {"diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z", "symmetries_discrete",
                   "symmetries_continuous"}


@pytest.fixture(scope="module")
def bop(tmp_path_factory):
    out = tmp_path_factory.mktemp("bop")
    assert dataset_main(["--task", "cup", "--format", "bop", "--split", "test", "--shapes", "2", "--out", str(out),
                         "--image-size", "320x240"]) == 0
    return out / "cup"


@pytest.mark.slow  # renders two scenes' cameras
def test_the_layout_and_keys_are_the_formats(bop):
    assert json.loads((bop / "camera.json").read_text()).keys() >= {"cx", "cy", "fx", "fy", "width", "height", "depth_scale"}
    info = json.loads((bop / "models" / "models_info.json").read_text())
    assert sorted(info) == ["1", "2", "3", "4"] and all(set(v) == MODEL_INFO_KEYS for v in info.values())
    assert sorted(p.name for p in (bop / "models").glob("*.ply")) == [f"obj_{i:06d}.ply" for i in range(1, 5)]
    scenes = sorted(p.name for p in (bop / "test").iterdir())
    assert scenes == ["000001", "000002"]
    for scene in scenes:
        folder = bop / "test" / scene
        cams = json.loads((folder / "scene_camera.json").read_text())
        gts = json.loads((folder / "scene_gt.json").read_text())
        gt_info = json.loads((folder / "scene_gt_info.json").read_text())
        assert sorted(cams) == sorted(gts) == sorted(gt_info) == ["0", "1", "2"]  # one image per scene camera
        for im in cams:
            assert set(cams[im]) == SCENE_CAMERA_KEYS and cams[im]["depth_scale"] == DEPTH_SCALE
            R = np.asarray(cams[im]["cam_R_w2c"]).reshape(3, 3)
            assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
            assert [set(g) for g in gts[im]] == [GT_KEYS, GT_KEYS] and [g["obj_id"] for g in gts[im]] == [2 * int(scene) - 1, 2 * int(scene)]
            assert all(set(g) == GT_INFO_KEYS and 0.0 <= g["visib_fract"] <= 1.0 for g in gt_info[im])
            depth = iio.imread(folder / "depth" / f"{int(im):06d}.png")
            assert depth.dtype == np.uint16 and depth.shape == (240, 320)
            assert iio.imread(folder / "rgb" / f"{int(im):06d}.png").shape == (240, 320, 3)
            for g in range(2):
                visib = iio.imread(folder / "mask_visib" / f"{int(im):06d}_{g:06d}.png") > 0
                full = iio.imread(folder / "mask" / f"{int(im):06d}_{g:06d}.png") > 0
                assert not (visib & ~full).any()  # what is seen of an object lies inside its whole silhouette
                assert gt_info[im][g]["px_count_visib"] == visib.sum() and gt_info[im][g]["px_count_all"] == full.sum()


@pytest.mark.slow  # renders two scenes' cameras
def test_the_depth_of_each_object_lies_on_its_model_at_its_ground_truth_pose(bop):
    for scene in ("000001", "000002"):
        folder = bop / "test" / scene
        cams = json.loads((folder / "scene_camera.json").read_text())
        gts = json.loads((folder / "scene_gt.json").read_text())
        for im, cam in cams.items():
            K = np.asarray(cam["cam_K"]).reshape(3, 3)
            depth_mm = iio.imread(folder / "depth" / f"{int(im):06d}.png").astype(float) * cam["depth_scale"]
            for g, gt in enumerate(gts[im]):
                mask = iio.imread(folder / "mask_visib" / f"{int(im):06d}_{g:06d}.png") > 0
                pts_cam = backproject_cv(depth_mm, mask, K)
                if len(pts_cam) < 50:
                    continue
                T_cm = read_pose(gt)
                pts_model = (pts_cam - T_cm[:3, 3]) @ T_cm[:3, :3]  # inverse of the rigid transform
                model = trimesh.load(bop / "models" / f"obj_{gt['obj_id']:06d}.ply", process=False)
                dist = SurfaceDistance(model)(pts_model[:: max(1, len(pts_model) // 300)])  # [mm]: the model's unit
                assert np.median(dist) < 1.0 and np.percentile(dist, 95) < 3.0, (scene, im, g, np.median(dist))
                # and the model's origin seen from the camera is the gt translation, in millimetres
                assert 100.0 < np.linalg.norm(T_cm[:3, 3]) < 3000.0


@pytest.mark.slow  # renders two scenes' cameras
def test_models_are_millimetres_and_their_info_matches(bop):
    info = json.loads((bop / "models" / "models_info.json").read_text())
    for obj_id, entry in info.items():
        mesh = trimesh.load(bop / "models" / f"obj_{int(obj_id):06d}.ply", process=False)
        lo, size = mesh.bounds[0], mesh.bounds[1] - mesh.bounds[0]
        assert np.allclose([entry["min_x"], entry["min_y"], entry["min_z"]], lo, atol=1e-6)
        assert np.allclose([entry["size_x"], entry["size_y"], entry["size_z"]], size, atol=1e-6)
        assert 20.0 < entry["diameter"] < 500.0  # a cup and its lid: centimetres, written in millimetres
        assert entry["diameter"] >= size.max() - 1e-6


def test_symmetries_are_written_as_bop_defines_them():
    quarter = axis_angle_to_matrix([0.0, 0.0, 1.0], np.pi / 2)
    half = axis_angle_to_matrix([1.0, 0.0, 0.0], np.pi)
    got = symmetries_info(Symmetry(None, (np.eye(3), quarter, half)))
    assert len(got["symmetries_discrete"]) == 2 and got["symmetries_continuous"] == []  # the identity is left out
    T = np.asarray(got["symmetries_discrete"][0]).reshape(4, 4)
    assert np.allclose(T[:3, :3], quarter) and np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(T[:3, 3], 0)
    cont = symmetries_info(Symmetry(np.array([0.0, 0.0, 1.0]), (np.eye(3),)))
    assert cont == {"symmetries_discrete": [], "symmetries_continuous": [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}]}


def test_a_bad_format_or_image_size_exits_2_before_any_work(tmp_path, capsys):
    assert dataset_main(["--task", "cup", "--format", "coco", "--out", str(tmp_path / "x")]) == 2
    assert "coco" in capsys.readouterr().err
    assert dataset_main(["--task", "cup", "--format", "bop", "--image-size", "10x", "--out", str(tmp_path / "x")]) == 2
    assert dataset_main(["--task", "cup", "--image-size", "320x240", "--out", str(tmp_path / "x")]) == 2  # npz has no images
    assert not (tmp_path / "x").exists()


@pytest.mark.slow  # renders two scenes' cameras
def test_the_cup_model_symmetries_reach_the_file(bop):
    info = json.loads((bop / "models" / "models_info.json").read_text())
    # the cup (B) is a solid of revolution: its continuous axis is written; the lid (A) likewise
    assert any(v["symmetries_continuous"] for v in info.values())
    for v in info.values():
        for s in v["symmetries_continuous"]:
            assert np.isclose(np.linalg.norm(s["axis"]), 1.0) and len(s["offset"]) == 3
