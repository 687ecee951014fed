"""Robot trials on mesh pairs (slow): pairs built here (a jar and its lid, a ring onto a post, a tile into a recess,
a square peg in a square hole, a tall thin pin in a block, a 2 cm cap on a pin, a hex nut on a bolt) are assembled by
the oracle through the suite's own trial machinery, a displaced A fails the physical check, and procedural pairs
exported as bare meshes come back with the generator's symmetry and insertion axis and assemble."""

import math

import numpy as np
import pytest
from meshpairs_shapes import (
    hex_nut_and_bolt,
    jar_and_lid,
    ring_and_post,
    small_cap_and_pin,
    square_peg_and_block,
    tall_pin_and_block,
    tile_and_recess,
    write_pair,
)

from simassembly import pairs as pairs_cli
from simassembly.eval.checks import check_trial
from simassembly.eval.trial import run_trial
from simassembly.geometry import make_pose, matrix_to_quat_wxyz
from simassembly.meshpairs.symmetry import same_symmetry
from simassembly.policies import make_policy
from simassembly.seeding import trial_rng
from simassembly.sim.scene import build_scene
from simassembly.tasks import get_task
from simassembly.tasks.loader import pairs_task

pytestmark = pytest.mark.slow

# the square peg comes in a frame turned 20 degrees and moved off the origin (a user's frame, re-framed on loading);
# the tall pin would topple standing and the small cap is too low to pick from the table: both start on a stand; the
# hex nut must be held across its flats (across its corners it turns in the hand)
FIXTURES = {"jar_and_lid": jar_and_lid, "ring_and_post": ring_and_post, "tile_and_recess": tile_and_recess,
            "square_peg_and_block": square_peg_and_block, "tall_pin_and_block": tall_pin_and_block,
            "small_cap_and_pin": small_cap_and_pin, "hex_nut_and_bolt": hex_nut_and_bolt}
ROUND_TRIP_SHAPES = 1  # test shapes per task here; the full measurement is in docs/notes/mesh_pairs.md


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("meshpairs-cache")


@pytest.fixture(autouse=True)
def _cache_env(cache, monkeypatch):
    monkeypatch.setenv("SIMASSEMBLY_CACHE", str(cache))


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_the_oracle_assembles_a_pair_made_from_primitives(name, tmp_path):
    a, b = FIXTURES[name]()
    task = pairs_task(write_pair(tmp_path / name, a, b))
    oracle = make_policy("oracle")
    for seed in range(3):
        r = run_trial(task, oracle, seed)
        assert r.success, (seed, r.failure, r.detail)


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_a_displaced_part_fails_the_physical_check(name, tmp_path):
    import mujoco  # after simassembly: its import chooses the renderer's GL backend

    a, b = FIXTURES[name]()
    task = pairs_task(write_pair(tmp_path / name, a, b))
    pair = task.make_pair(task.test_seeds[0])
    scene = build_scene(task, pair, trial_rng(0))
    m, d = scene.model, scene.data
    Tb = scene.pose_b()
    top = float(pair.b.mesh.bounds[1][2] - pair.a.mesh.bounds[0][2])  # A lifted clear of B, then let fall
    T = Tb @ make_pose(translation=[0.025, 0.0, top + 0.005])
    adr = scene.a_qpos_adr
    d.qpos[adr : adr + 3], d.qpos[adr + 3 : adr + 7] = T[:3, 3], matrix_to_quat_wxyz(T[:3, :3])
    d.qvel[scene.a_dof_adr : scene.a_dof_adr + 6] = 0.0
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, nstep=int(3.0 / m.opt.timestep))
    chk = check_trial(scene, grasp_width=0.0)
    assert not chk.success and chk.failure in ("a_not_seated", "pose_out_of_tolerance", "not_on_b", "not_settled"), chk
    # and the same part put back assembled passes
    d.qpos[adr : adr + 3], d.qpos[adr + 3 : adr + 7] = Tb[:3, 3], matrix_to_quat_wxyz(Tb[:3, :3])
    d.qvel[scene.a_dof_adr : scene.a_dof_adr + 6] = 0.0
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, nstep=int(1.5 / m.opt.timestep))
    assert check_trial(scene, grasp_width=0.0).success


@pytest.mark.parametrize("task_name", ["cup", "flower", "bread", "plug"])
def test_exported_procedural_pairs_come_back_as_the_generator_made_them(task_name, tmp_path):
    out = tmp_path / task_name
    assert pairs_cli.main(["export", "--task", task_name, "--shapes", str(ROUND_TRIP_SHAPES), "--out", str(out)]) == 0
    task = pairs_task(out)
    procedural = get_task(task_name)
    from simassembly.meshpairs.pair import load_pair

    for i, shape_seed in enumerate(procedural.test_seeds[:ROUND_TRIP_SHAPES]):
        gen = procedural.make_pair(shape_seed)
        lp = load_pair(task.pairs.folder(i))
        assert same_symmetry(lp.pair.symmetry_a, gen.symmetry_a), (shape_seed, lp.report.derived["symmetry A"])
        assert same_symmetry(lp.pair.symmetry_b, gen.symmetry_b), (shape_seed, lp.report.derived["symmetry B"])
        angle = math.degrees(math.acos(float(np.clip(np.dot(lp.report.insertion_file, gen.insertion_axis), -1, 1))))
        assert angle <= 5.0, (shape_seed, angle)
        assert lp.report.mount == procedural.mount
    oracle = make_policy("oracle")
    results = [run_trial(task, oracle, seed) for seed in range(ROUND_TRIP_SHAPES)]
    assert all(r.success for r in results), [(r.seed, r.failure, r.detail) for r in results]
