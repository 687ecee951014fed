"""Pair folders: file formats and names, pair.toml, the derivation cache, bad meshes refused with nothing written,
folders of pairs as tasks (--pairs, task files), the success check from poses and contacts, export and 2BY2 import."""

import json
import math
import tomllib

import numpy as np
import pytest
import trimesh
from meshpairs_shapes import _box, jar_and_lid, moved, tile_and_recess, write_pair

from simassembly import pairs as pairs_cli
from simassembly.errors import ConfigError
from simassembly.eval.checks import check_assembly, rests_on_b
from simassembly.geometry import axis_angle_to_matrix, make_pose, matrix_to_quat_wxyz, rot_z
from simassembly.meshpairs.pair import cache_dir, discover_pairs, load_pair
from simassembly.tasks import get_task
from simassembly.tasks.loader import load_task_file, pairs_task


@pytest.fixture(autouse=True)
def cache(tmp_path_factory, monkeypatch):
    """One derivation cache for this module's tests (a pair derived once is read back after)."""
    monkeypatch.setenv("SIMASSEMBLY_CACHE", str(tmp_path_factory.getbasetemp() / "meshpairs-cache"))


# ----------------------------------------------------------------------------- formats, names, units
@pytest.mark.parametrize("names", [
    ("partA.obj", "partB.obj"),
    pytest.param(("a.stl", "b.stl"), marks=pytest.mark.slow),
    pytest.param(("partA_new.ply", "partB_new.ply"), marks=pytest.mark.slow),
    pytest.param(("partA.glb", "partB.glb"), marks=pytest.mark.slow),
])
@pytest.mark.slow  # seconds of scans or meshes: the everyday tier stays under a minute
def test_a_pair_folder_loads_in_every_format(tmp_path, names):
    tile, base = tile_and_recess()
    folder = write_pair(tmp_path / "tile", tile, base, names=names)
    lp = load_pair(folder, task="tiles", shape_seed=3)
    pair = lp.pair
    assert pair.task == "tiles" and pair.shape_seed == 3
    assert lp.report.mount == "table" and np.allclose(pair.insertion_axis, [0, 0, -1])
    assert pair.b.mesh.bounds[0][2] == pytest.approx(0.0, abs=1e-9)  # B's base on z = 0
    assert abs(pair.a.mesh.volume - tile.volume) < 1e-9 and pair.grasps and pair.rest_poses


@pytest.mark.slow  # derives whole pairs: seconds each
def test_unit_mass_friction_and_names_come_from_pair_toml(tmp_path):
    tile, base = tile_and_recess()
    toml = 'unit = "mm"\n[a]\nname = "tile"\nmass = 0.123\nfriction = 0.6\n[b]\ndensity = 900\n'
    lp = load_pair(write_pair(tmp_path / "mm", tile, base, toml=toml, scale=1000.0))
    a, b = lp.pair.a, lp.pair.b
    assert a.name == "tile" and a.mass == pytest.approx(0.123) and a.friction == 0.6
    assert b.mass == pytest.approx(900 * base.volume, rel=1e-6)
    assert lp.report.given["unit"] == "mm" and "mm" in lp.report.derived["unit"]


@pytest.mark.slow  # derives whole pairs: seconds each
def test_the_derivation_is_cached_and_a_corrupt_entry_is_derived_again(tmp_path):
    from simassembly.meshpairs import pair as pair_module

    tile, base = tile_and_recess()
    folder = write_pair(tmp_path / "tile", tile, base)
    # an earlier test may hold this very pair in memory (loaded without the cache): start as a new process
    pair_module._LOADED.clear()
    first = load_pair(folder, use_cache=True)
    entries = list(cache_dir().glob(f"{pair_module.pair_key(folder)}.npz"))
    assert entries
    pair_module._LOADED.clear()  # as a new process would see it
    again = load_pair(folder)
    assert again.report.cached and len(again.pair.grasps) == len(first.pair.grasps)
    assert np.allclose(again.pair.grasps[0].T_a_tcp, first.pair.grasps[0].T_a_tcp)
    assert len(again.pair.symmetry_a.discrete) == len(first.pair.symmetry_a.discrete) == 2
    assert np.allclose(again.pair.b.collision[0].vertices, first.pair.b.collision[0].vertices)
    assert again.pair.features == first.pair.features
    for e in entries:
        e.write_bytes(b"not a zip file")
    pair_module._LOADED.clear()
    fresh = load_pair(folder)
    assert not fresh.report.cached and len(fresh.pair.grasps) == len(first.pair.grasps)


# ----------------------------------------------------------------------------- bad meshes: exit 2, nothing written
def _bad_folders(tmp_path):
    tile, base = tile_and_recess()
    out = {}
    d = write_pair(tmp_path / "empty", tile, base)
    (d / "partA.obj").write_text("")
    out["empty"] = (d, "empty")
    cube, other = trimesh.creation.box((0.02, 0.02, 0.02)), trimesh.creation.box((0.02, 0.02, 0.02))
    other.apply_translation([0.02, 0.02, 0.0])
    two = trimesh.util.concatenate([cube, other])
    out["non-manifold"] = (write_pair(tmp_path / "nonmanifold", two, base), "non-manifold")
    out["metres wide"] = (write_pair(tmp_path / "huge", tile, base, scale=40.0), "across")
    d = tmp_path / "onepart"
    d.mkdir()
    tile.export(str(d / "partA.obj"))
    out["one part"] = (d, "no mesh of part B")
    sunk = moved(tile, make_pose(translation=[0.0, 0.0, -0.012]))  # 12 mm into the recess floor
    out["interpenetrating"] = (write_pair(tmp_path / "sunk", sunk, base), "interpenetrate by up to 12")
    d = write_pair(tmp_path / "nan", tile, base)
    lines = (d / "partA.obj").read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("v "))
    lines[first] = "v nan 0.01 0.02"
    (d / "partA.obj").write_text("\n".join(lines) + "\n")
    out["NaN vertex"] = (d, "non-finite vertex")
    sheet = trimesh.Trimesh([[0, 0, 0.03], [0.02, 0, 0.03], [0, 0.02, 0.03], [0.02, 0.02, 0.03]],
                            [[0, 1, 2], [2, 1, 3], [2, 1, 0], [3, 1, 2]], process=False)  # a square, both sides
    out["flat"] = (write_pair(tmp_path / "flat", sheet, base), "the mesh is flat")
    d = write_pair(tmp_path / "garbage", tile, base)
    (d / "partA.obj").write_bytes(b"\x00\xff\xfe not a mesh \x89PNG\r\n" * 20)
    out["unreadable"] = (d, "is it a valid OBJ file?")
    d = write_pair(tmp_path / "two_a", tile, base)
    tile.export(str(d / "a.stl"))
    out["two A candidates"] = (d, "several meshes of part A: a.stl, partA.obj")
    return out


def test_bad_pair_folders_exit_2_naming_the_problem_and_write_nothing(tmp_path, capsys):
    for what, (folder, fragment) in _bad_folders(tmp_path).items():
        before = sorted(p.name for p in folder.iterdir())
        assert pairs_cli.main(["inspect", str(folder)]) == 2, what
        err = capsys.readouterr().err
        assert fragment in err, (what, err)
        assert sorted(p.name for p in folder.iterdir()) == before, what  # no picture, nothing else


def test_run_refuses_a_bad_pairs_folder_before_any_trial(tmp_path, capsys):
    from simassembly.run import main as run_main

    folder, _ = _bad_folders(tmp_path)["interpenetrating"]
    out = tmp_path / "results.json"
    assert run_main(["--pairs", str(folder), "--policy", "oracle", "--trials", "1", "--json", str(out)]) == 2
    assert "interpenetrate" in capsys.readouterr().err and not out.exists()


# ----------------------------------------------------------------------------- folders of pairs as tasks
@pytest.mark.slow  # derives whole pairs: seconds each
def test_pair_folders_are_shape_seeds_in_sorted_order_and_pairs_toml_sets_the_split(tmp_path):
    lid, jar = jar_and_lid()
    tile, base = tile_and_recess()
    root = tmp_path / "mixed"
    write_pair(root / "b_tile", tile, base)
    write_pair(root / "a_jar", lid, jar)
    write_pair(root / "c_tile2", moved(tile, make_pose(rot_z(0.3))), moved(base, make_pose(rot_z(0.3))))
    src = discover_pairs(root)
    assert src.names == ("a_jar", "b_tile", "c_tile2") and src.folder(1) == root / "b_tile"
    (root / "pairs.toml").write_text('name = "mine"\n[split]\ntrain = ["a_jar"]\ntest = ["c_tile2", "b_tile"]\n'
                                     "[success]\nseat_tolerance_mm = 2.5\n")
    task = pairs_task(root)
    assert task.name == "mine" and task.family == "mesh" and task.mount == "table"
    assert list(task.train_seeds) == [0] and list(task.test_seeds) == [2, 1]
    assert task.success.rests_on_b and task.success.criteria.seat_tolerance == pytest.approx(0.0025)
    assert task.make_pair(task.test_seeds[0]).task == "mine"
    (root / "pairs.toml").write_text('[split]\ntest = ["d_nothing"]\n')
    with pytest.raises(ConfigError, match="no pair folder 'd_nothing'"):
        pairs_task(root)


def test_a_task_file_can_name_a_folder_of_mesh_pairs(tmp_path, monkeypatch):
    tile, base = tile_and_recess()
    write_pair(tmp_path / "pairs" / "tile1", tile, base)
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    (tasks / "tiles.toml").write_text('name = "tiles"\nfamily = "mesh"\npairs = "../pairs"\n'
                                      "[success]\nmax_translation_mm = 8\nmax_rotation_deg = 8\nsettle_s = 1\n"
                                      "seat_tolerance_mm = 3\n")
    spec = load_task_file(tasks / "tiles.toml")
    assert spec.pairs is not None and spec.mount == "table" and list(spec.test_seeds) == [0]
    assert spec.success.max_translation == pytest.approx(0.008) and spec.success.rests_on_b
    (tasks / "bad.toml").write_text('name = "bad"\nfamily = "cup"\npairs = "../pairs"\n[success]\n')
    with pytest.raises(ConfigError, match='needs family = "mesh"'):
        load_task_file(tasks / "bad.toml")
    (tasks / "typo.toml").write_text('name = "typo"\nfamily = "mesh"\npairs = "../pairs"\nshape = {}\n[success]\n')
    with pytest.raises(ConfigError, match="shape is not a valid key"):
        load_task_file(tasks / "typo.toml")


# ----------------------------------------------------------------------------- the success check
def _mesh_task(tmp_path, build=tile_and_recess):
    a, b = build()
    return pairs_task(write_pair(tmp_path / "p", a, b))


def test_a_displaced_or_turned_mesh_pair_fails_its_check(tmp_path):
    task = _mesh_task(tmp_path)
    pair = task.make_pair(task.test_seeds[0])
    Tb = make_pose(rot_z(0.4), [0.55, -0.2, 0.0])
    assert check_assembly(Tb, Tb, pair, task).success
    out = check_assembly(Tb @ make_pose(translation=[0.0, 0.0, 0.008]), Tb, pair, task)  # 8 mm up: within 10 mm, not seated
    assert out.failure == "a_not_seated", out
    for d in ([0.02, 0, 0], [0, 0.02, 0]):
        assert not check_assembly(Tb @ make_pose(translation=d), Tb, pair, task).success, d
    c = pair.a.mesh.bounds.mean(axis=0)
    R = axis_angle_to_matrix([1.0, 0.0, 0.0], math.radians(15.0))
    assert not check_assembly(Tb @ make_pose(R, c - R @ c), Tb, pair, task).success


def test_rests_on_b_needs_contact_with_b_only(tmp_path):
    import mujoco  # after simassembly: its import chooses the renderer's GL backend

    from simassembly.sim.scene import build_scene

    task = _mesh_task(tmp_path, tile_and_recess)
    pair = task.make_pair(task.test_seeds[0])
    scene = build_scene(task, pair, np.random.default_rng(0))
    m, d = scene.model, scene.data
    assert rests_on_b(scene, task.success.max_penetration).startswith("not_on_b: A touches table")  # at its start

    def put_a(T):
        adr = scene.a_qpos_adr
        d.qpos[adr : adr + 3], d.qpos[adr + 3 : adr + 7] = T[:3, 3], matrix_to_quat_wxyz(T[:3, :3])
        d.qvel[scene.a_dof_adr : scene.a_dof_adr + 6] = 0.0
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=400)

    Tb = scene.pose_b()
    put_a(Tb)
    assert rests_on_b(scene, task.success.max_penetration) is None
    put_a(Tb @ make_pose(translation=[0.0, 0.0, 0.05]))  # dropped from 5 cm: it falls back into the recess
    assert rests_on_b(scene, task.success.max_penetration) is None
    assert rests_on_b(scene, 1e-6).startswith("penetrates_b")  # resting contacts are a little deep: a tolerance is needed


# ----------------------------------------------------------------------------- export and 2BY2 import
def test_export_writes_meshes_and_a_minimal_pair_toml_only(tmp_path, capsys):
    out = tmp_path / "cup"
    assert pairs_cli.main(["export", "--task", "cup", "--shapes", "1", "--out", str(out)]) == 0
    (folder,) = [p for p in out.iterdir() if p.is_dir()]
    assert sorted(p.name for p in folder.iterdir()) == ["pair.toml", "partA.obj", "partB.obj"]
    text = (folder / "pair.toml").read_text()
    for key in ("grasp", "rest", "symmetry", "insertion", "feature", "stand"):
        assert key not in text, key
    assert "mass" in text and "[split]" in (out / "pairs.toml").read_text()
    settings = tomllib.loads((out / "pairs.toml").read_text())  # the task's run settings go with the pairs, all of them
    ins = get_task("cup").insertion
    assert settings["insertion"] == {"search_radius_mm": pytest.approx(ins.search_radius * 1000),
                                     "search_pitch_mm": pytest.approx(ins.search_pitch * 1000), "search_pattern": ins.search_pattern,
                                     "seek_depth_mm": pytest.approx(ins.seek_depth * 1000)}
    assert pairs_cli.main(["export", "--task", "cup", "--shapes", "1", "--out", str(out)]) == 2  # not empty: --fresh
    assert "--fresh" in capsys.readouterr().err
    assert pairs_cli.main(["export", "--task", "cup", "--shapes", "1", "--out", str(out), "--fresh"]) == 0
    assert pairs_cli.main(["export", "--task", "cup", "--shapes", "1", "--out", str(out), "--force"]) == 0  # the old spelling
    assert "--force is an old spelling of --fresh" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        pairs_cli.main(["export", "--task", "cup,bread", "--out", str(out)])
    assert exc.value.code == 2 and "--task 'cup,bread': takes one task" in capsys.readouterr().err


def _fake_twobytwo(root, bad_cloud=False):
    lid, jar = jar_and_lid()
    tile, base = tile_and_recess()
    pairs = {"Lid/0": (lid, jar), "Lid/1": (moved(lid, make_pose(rot_z(1.0))), moved(jar, make_pose(rot_z(1.0)))),
             "Tile/7": (tile, base)}
    for name, (a, b) in pairs.items():
        both = trimesh.util.concatenate([a, b])
        shift, k = -both.vertices.mean(axis=0), 3.0 / float((both.bounds[1] - both.bounds[0]).max())  # as 2BY2 did
        folder = root / name
        folder.mkdir(parents=True)
        for part, key in ((a, "A"), (b, "B")):
            m = part.copy()
            m.apply_translation(shift)
            m.apply_scale(k)
            m.export(str(folder / f"part{key}_new.obj"))
            cloud = trimesh.sample.sample_surface(m, 1024, seed=0)[0]
            if bad_cloud and name == "Tile/7" and key == "B":
                cloud = cloud[:1000]
            np.savetxt(folder / f"part{key}-pc.csv", cloud, delimiter=",")
    (root / "stats").mkdir()
    (root / "stats" / "Train_All_List.txt").write_text("Lid/0\nTile/7\n")
    (root / "stats" / "Test_All_List.txt").write_text("1 Lid\n")


@pytest.mark.slow  # derives whole pairs: seconds each
def test_import_2by2_undoes_the_normalisation_and_keeps_the_split(tmp_path, capsys):
    root, out = tmp_path / "2by2", tmp_path / "imported"
    _fake_twobytwo(root)
    assert pairs_cli.main(["import-2by2", str(root), "--out", str(out), "--size", "0.15"]) == 0
    assert (out / "Lid" / "1" / "partA_new.obj").is_file()
    task = pairs_task(out)
    assert [task.pairs.names[i] for i in task.train_seeds] == ["Lid/0", "Tile/7"]
    assert [task.pairs.names[i] for i in task.test_seeds] == ["Lid/1"]
    pair = task.make_pair(task.test_seeds[0])
    both = np.vstack([pair.a.mesh.bounds, pair.b.mesh.bounds])
    assert float((both.max(0) - both.min(0)).max()) == pytest.approx(0.15, rel=1e-6)


def test_import_2by2_refuses_a_bad_cloud_or_half_a_pair_and_writes_nothing(tmp_path, capsys):
    root, out = tmp_path / "2by2", tmp_path / "imported"
    _fake_twobytwo(root, bad_cloud=True)
    assert pairs_cli.main(["import-2by2", str(root), "--out", str(out)]) == 2
    assert "1024 x 3" in capsys.readouterr().err and not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".import-")]
    (root / "Tile" / "7" / "partB-pc.csv").unlink()
    (root / "Tile" / "7" / "partB_new.obj").unlink()
    assert pairs_cli.main(["import-2by2", str(root), "--out", str(out)]) == 2
    assert "partB_new.obj is missing" in capsys.readouterr().err and not out.exists()


@pytest.mark.slow  # derives whole pairs: seconds each
def test_the_report_says_what_was_given_and_what_derived(tmp_path, capsys):
    tile, base = tile_and_recess()
    folder = write_pair(tmp_path / "t", tile, base, toml="[a]\nmass = 0.05\n")
    picture = tmp_path / "t.png"
    assert pairs_cli.main(["inspect", str(folder), "--picture", str(picture)]) == 0
    text = capsys.readouterr().out
    assert "a.mass = 0.05" in text and "symmetry A:" in text and "insertion:" in text and "grasps:" in text
    assert picture.stat().st_size > 10000
    data = json.loads(json.dumps(load_pair(folder).report.derived))
    assert set(data) >= {"mount", "insertion", "rest poses", "grasps", "collision A", "symmetry B"}


@pytest.mark.slow  # derives whole pairs: seconds each
def test_a_part_too_wide_to_grasp_is_refused_with_the_reason(tmp_path):
    crate = _box([-0.045, -0.0475, 0.02], [0.045, 0.0475, 0.12])  # 90 x 95 x 100 mm: wider than the stroke every way
    pedestal = _box([-0.015, -0.015, 0.0], [0.015, 0.015, 0.02])
    with pytest.raises(ConfigError, match="no grasp"):
        load_pair(write_pair(tmp_path / "crate", crate, pedestal))


@pytest.mark.slow  # derives whole pairs: seconds each
def test_the_dataset_builder_takes_a_mesh_task_as_any_task(tmp_path, monkeypatch):
    from simassembly.dataset import main as dataset_main

    tile, base = tile_and_recess()
    write_pair(tmp_path / "pairs" / "t0", tile, base)
    write_pair(tmp_path / "pairs" / "t1", moved(tile, make_pose(rot_z(0.5))), moved(base, make_pose(rot_z(0.5))))
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    (tasks / "tiles.toml").write_text('name = "tiles"\nfamily = "mesh"\npairs = "../pairs"\n[split]\ntrain = ["t0"]\n'
                                      'test = ["t1"]\n[success]\n')
    monkeypatch.setenv("SIMASSEMBLY_TASKS_DIR", str(tasks))
    out = tmp_path / "data"
    assert dataset_main(["--task", "tiles", "--split", "train", "--shapes", "1", "--points", "64", "--out", str(out)]) == 0
    with np.load(out / "tiles_train.npz") as z:
        assert z["full_cloud_a"].shape == (1, 64, 3) and z["cam_cloud_b"].shape == (1, 64, 3)
        assert int(z["shape_seed"][0]) == 0 and np.abs(z["sym_axis_a"]).sum() == 0  # the tile: no continuous axis


# ----------------------------------------------------------------------------- names and lists a folder gives
def test_a_pairs_folder_name_that_is_a_path_is_refused_and_a_pair_listed_twice_too(tmp_path):
    tile, base = tile_and_recess()
    write_pair(tmp_path / "pairs" / "tile1", tile, base)
    settings = tmp_path / "pairs" / "pairs.toml"
    for bad in ("../../x", "/etc/x", "a b", ".."):
        settings.write_text(f"name = {json.dumps(bad)}\n")
        with pytest.raises(ConfigError, match="task name"):
            pairs_task(tmp_path / "pairs")
    settings.write_text('[split]\ntest = ["tile1", "tile1"]\n')
    with pytest.raises(ConfigError, match="'tile1' more than once"):
        pairs_task(tmp_path / "pairs")


def test_a_folder_name_that_is_not_a_task_name_becomes_one(tmp_path):
    tile, base = tile_and_recess()
    write_pair(tmp_path / "my pairs" / "tile1", tile, base)
    task = pairs_task(tmp_path / "my pairs")
    assert task.name.startswith("my_pairs-") and "/" not in task.name


def test_a_2by2_list_naming_a_pair_twice_is_refused(tmp_path):
    from simassembly.meshpairs.twobytwo import read_split_list

    lst = tmp_path / "Train_All_List.txt"
    lst.write_text("Lid/0\n0 Lid\n")
    with pytest.raises(ConfigError, match="'Lid/0' is listed more than once"):
        read_split_list(lst)


def test_names_with_quotes_and_backslashes_are_written_as_valid_toml():
    from simassembly.meshpairs.config import toml_string
    from simassembly.pairs import _toml_value

    for name in ('Lid"0', "back\\slash", "tab\there", "del\x7f", "new\nline", "ünï"):
        assert tomllib.loads(f"v = {toml_string(name)}\n")["v"] == name
        assert tomllib.loads(f"v = {_toml_value([name, name])}\n")["v"] == [name, name]


@pytest.mark.slow  # derives whole pairs: seconds each
def test_import_2by2_of_a_folder_with_a_quote_in_its_name_writes_a_readable_pairs_file(tmp_path):
    root, out = tmp_path / "2by2", tmp_path / "imported"
    _fake_twobytwo(root)
    (root / "Lid" / "1").rename(root / "Lid" / 'q"1')
    (root / "stats" / "Test_All_List.txt").write_text('Lid/q"1\n')
    assert pairs_cli.main(["import-2by2", str(root), "--out", str(out)]) == 0
    split = tomllib.loads((out / "pairs.toml").read_text())["split"]
    assert split["test"] == ['Lid/q"1']
