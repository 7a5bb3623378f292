"""Sim-to-sim on the CPU, one pose x one episode: the MJCF reloads to the Warp model, MuJoCo C sees
FallEnv's observation, and its free fall ends with a Mcf of the right size."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from warpfall import paths
from warpfall.sim import mjc, robot
from warpfall.sim.config import EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.scenarios import pose_grid
from warpfall.study.evaluation import sim2sim
from warpfall.study.protocol.episodes import measure_config, run_batch, start_fixed_episodes

WEIGHT = robot.TOTAL_MASS * 9.81  # [N], ~294


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    import mujoco

    grid = pose_grid()
    pose = sim2sim.design_poses(grid, 1, 0)
    cfg = measure_config(EnvConfig(seed=0), 1)
    env = FallEnv(cfg, device="cpu")
    obs = start_fixed_episodes(env, grid, pose, np.zeros(1, np.int64), sim2sim.KEY_EPISODES, cfg.seed)
    path = tmp_path_factory.mktemp("sim2sim") / "miroki.xml"
    path.write_text(mjc.build_mjcf(env))
    model = mujoco.MjModel.from_xml_path(str(path))
    qpos, qvel = mjc.mujoco_start_state(env)
    coords = env.layout.coords_per_world
    target = env.control.joint_target_q.numpy().reshape(1, coords)[0, list(env.layout.act_coord)]
    return env, cfg, model, obs.clone(), qpos[0], qvel[0], target


def test_design_is_an_orthogonal_array():
    grid = pose_grid()
    ids = sim2sim.design_poses(grid, 25, 3)
    idx = grid.grid_indices(ids)
    for j in range(4):
        assert np.bincount(idx[:, j], minlength=5).tolist() == [5] * 5
    for a in range(4):
        for b in range(a + 1, 4):
            assert len({(x, y) for x, y in idx[:, [a, b]]}) == 25
    assert np.array_equal(ids, sim2sim.design_poses(grid, 25, 3))
    assert not np.array_equal(ids, sim2sim.design_poses(grid, 25, 4))
    first = grid.grid_indices(sim2sim.design_poses(grid, 5, 3))
    assert [len(set(first[:, j])) for j in range(4)] == [5, 1, 5, 5]


def test_mjcf_reloads_to_the_warp_model(setup):
    env, cfg, model, *_ = setup
    mjw = env.solver.mjw_model
    assert mjc.compare_models(model, mjw, cfg.physics_dt) == []
    assert (model.nq, model.nv, model.nu, model.nbody) == (36, 34, 14, 29)
    assert model.body_mass.sum() == pytest.approx(robot.TOTAL_MASS, rel=1e-4)
    sim = mjc.MjcFall(model, cfg, env.layout)
    joints = model.dof_jntid[sim.dadr]
    # MuJoCo's XML writer keeps 6 significant digits: -1.0472 for -1.0471976 rad
    np.testing.assert_allclose(model.jnt_range[joints, 0], env.layout.lower, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(model.jnt_range[joints, 1], env.layout.upper, rtol=1e-5, atol=1e-6)
    kp = [robot.ARM_JOINT_PARAMS[n.split("_", 1)[1]][3] for n in robot.ACTUATED_JOINTS]
    np.testing.assert_allclose(model.actuator_gainprm[sim.act, 0], kp, rtol=1e-6)
    np.testing.assert_allclose(model.actuator_biasprm[sim.act, 1], -np.asarray(kp), rtol=1e-6)
    assert model.jnt_actfrclimited[joints].all()
    # the comparison is not vacuous: a changed mass and limit stiffness are reported
    model2 = copy.copy(model)
    model2.body_mass[3] *= 2.0
    model2.jnt_solref[joints[0], 0] = 0.02
    found = " ".join(mjc.compare_models(model2, mjw, cfg.physics_dt))
    assert "body_mass" in found and "jnt_solref" in found


def test_observation_equals_fallenv(setup):
    env, cfg, model, obs, qpos, qvel, target = setup
    sim = mjc.MjcFall(model, cfg, env.layout)
    o = sim.start(qpos, qvel, target)
    np.testing.assert_allclose(o, obs[0].numpy(), atol=1e-6)
    body_q = env.state_0.body_q.numpy().reshape(-1, 7)
    np.testing.assert_allclose(sim.d.xpos[sim.body], body_q[:, :3], atol=1e-5)
    np.testing.assert_allclose(sim.d.xquat[sim.body][:, [1, 2, 3, 0]], body_q[:, 3:], atol=1e-5)
    # the ball carries the robot's weight (force on the body from the ground, upwards)
    sim.control_step(np.zeros(14, np.float32))
    f = sim.ground_forces()
    assert f[env.layout.body_index("ball"), 2] == pytest.approx(WEIGHT, rel=0.1)
    # mid-fall, with non-zero velocities: the same conversion of base twist and joint speeds
    zero = torch.zeros(1, 14)
    for _ in range(8):
        env.step(zero)
    q, v = mjc.mujoco_start_state(env)
    sim.d.qpos[:], sim.d.qvel[:] = q[0], v[0]
    sim.prev_action[:] = 0.0
    sim.mujoco.mj_forward(sim.m, sim.d)
    mid = env.obs[0].numpy()
    assert np.abs(mid[14:28]).max() > 0.05 and np.abs(mid[35:38]).max() > 0.05
    np.testing.assert_allclose(sim.observation(), mid, atol=2e-4)
    # back to the start state for the other tests
    start_fixed_episodes(
        env, pose_grid(), sim2sim.design_poses(pose_grid(), 1, 0), np.zeros(1, np.int64), 20, 0
    )


def test_free_fall_ends_with_a_mcf_of_kilonewtons(setup):
    env, cfg, model, obs, qpos, qvel, target = setup
    out = mjc.MjcFall(model, cfg, env.layout).run(qpos, qvel, target)
    assert not out["fault"] and not out["time_limit"]
    assert 3 * WEIGHT < out["mcf"] < 30 * WEIGHT
    assert 0.2 < out["impact_time"] < out["length"] < cfg.episode_length_s
    assert 0 <= out["impact_body"] < len(env.layout.body_names) and out["impact_body"] != 1  # not the ball
    # Warp's free fall of the same start state (measured; agreement is not tuned for)
    env_obs = start_fixed_episodes(
        env, pose_grid(), sim2sim.design_poses(pose_grid(), 1, 0), np.zeros(1, np.int64), 20, 0
    )
    warp = run_batch(env, cfg, env_obs, lambda o: torch.zeros(1, 14))[0]
    assert warp[2] == pytest.approx(out["mcf"], rel=0.1)


def test_refusals_before_any_simulation(tmp_path, capsys):
    base = ["--out", str(tmp_path / "out")]
    assert sim2sim.main(["--poses", "0", *base]) == 2
    assert sim2sim.main(["--poses", "26", *base]) == 2
    assert sim2sim.main(["--episodes", "21", *base]) == 2
    assert sim2sim.main(["--policy", str(tmp_path / "none.onnx"), *base]) == 2
    bad = tmp_path / "policy.txt"
    bad.write_text("x")
    assert sim2sim.main(["--policy", str(bad), *base]) == 2
    assert sim2sim.main(["--out", str(paths.RESULTS / "sim2sim")]) == 2  # the committed table
    err = capsys.readouterr().err
    assert err.count("error:") == 6 and "--poses must be 1..25" in err and "--overwrite" in err


def test_onnx_actor_takes_the_deployed_pose_input():
    actor = sim2sim.OnnxActor(paths.POLICIES / "multi_deployed.onnx")
    assert actor.needs_pose
    pose = pose_grid().poses[[0]].astype(np.float32)
    assert actor(np.zeros((1, 52), np.float32), pose).shape == (1, 14)
