"""Sim-to-sim on the CPU, one pose x one episode: the MJCF reloads to the Warp model, MuJoCo C sees
FallEnv's observation, and its free fall ends with a Mcf of the right size and Warp's joint peaks;
the report's joint-overload summaries, worked by hand and on a synthetic result."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from warpfall import paths
from warpfall.sim import mjc, robot
from warpfall.sim.config import EPISODE_STATS, EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.scenarios import pose_grid
from warpfall.study.evaluation import sim2sim, sim2sim_report
from warpfall.study.evaluation.overload import GROUPS, group_ratios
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
    # the joint peaks: the same kernels on each simulator's forces; in free fall, with the same
    # start, they agree joint by joint (measured: within 0.05 % on this episode; 2 % allowed)
    peak, warp_peak = out["joint_peak"], warp[len(EPISODE_STATS) :]
    assert peak.shape == warp_peak.shape == (len(robot.LOADED_JOINTS),)
    assert np.isfinite(peak).all() and (peak > 0).all()
    np.testing.assert_allclose(peak, warp_peak, rtol=0.02)
    # the fall loads the shoulders past twice their rating (Table IV's free-fall overload)
    ratios = {g: r[0] for g, r in group_ratios(peak[None]).items()}
    assert ratios["shoulder"] > 2.0
    assert ratios == pytest.approx({g: r[0] for g, r in group_ratios(warp_peak[None]).items()}, rel=0.02)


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


def _peaks(ratios_by_group: dict[str, list[float]], base: float = 0.5) -> np.ndarray:
    """Joint peaks [N m] of episodes whose first joint of each named group has the given ratio and
    every other joint ``base`` times its rating."""
    n = len(next(iter(ratios_by_group.values())))
    ratio = np.full((n, len(robot.LOADED_JOINTS)), base)
    slots = robot.joint_group_slots()
    for g, r in ratios_by_group.items():
        ratio[:, slots[g][0]] = r
    return ratio * np.asarray(robot.joint_ratings())


def test_wilson_interval_by_hand():
    # 2 of 4: centred on 1/2, half-width z sqrt(1/16 + z^2/64) / (1 + z^2/4) = 0.34997
    lo, hi = sim2sim_report.wilson_interval(2, 4)
    assert (lo, hi) == pytest.approx((0.15003, 0.84997), abs=1e-4)
    # 0 of 10: upper end z^2 / (n + z^2) = 0.2775; 10 of 10 mirrors it
    assert sim2sim_report.wilson_interval(0, 10) == pytest.approx([0.0, 0.27753], abs=1e-4)
    assert sim2sim_report.wilson_interval(10, 10) == pytest.approx([0.72247, 1.0], abs=1e-4)
    assert np.isnan(sim2sim_report.wilson_interval(0, 0)).all()


def test_overload_agreement_by_hand():
    # two poses of two episodes; only the wrists differ between the simulators
    a = _peaks({"wrist": [1.0, 3.0, 3.0, 1.0]})
    b = _peaks({"wrist": [1.1, 1.5, 3.0, 2.5]})
    out = sim2sim_report.overload_agreement(a, b, np.array([7, 7, 9, 9]))
    assert out["episodes"] == 4
    w = out["groups"]["wrist"]
    # (b - a) / a = +0.1, -0.5, 0, +1.5
    assert w["rel_gap"] == pytest.approx({"median": 0.05, "mean_abs": 0.525, "max_abs": 1.5})
    # over 2x: a F T T F, b F F T T -> the same flag in episodes 0 and 2
    assert w["same_over_2x"] == 0.5
    assert w["same_over_2x_ci"] == pytest.approx(sim2sim_report.wilson_interval(2, 4))
    # b - a per episode 0, -1, 0, +1: mean 0; pose 7 sums -1, pose 9 +1 over 2 episodes each, so a
    # resample of the 2 poses has mean -1/2 (7, 7), 0 or +1/2 (9, 9), each end with probability 1/4
    assert w["over_2x_gap"] == 0.0
    assert w["over_2x_gap_ci"] == [-0.5, 0.5]
    for g in ("shoulder", "elbow", "finger"):
        same = out["groups"][g]
        assert same["rel_gap"] == {"median": 0.0, "mean_abs": 0.0, "max_abs": 0.0}
        assert same["same_over_2x"] == 1.0 and same["over_2x_gap_ci"] == [0.0, 0.0]
    # joints over 2x per episode: a 0, 1, 1, 0; b 0, 0, 1, 1
    assert out["joints_over_2x_gap"] == 0.0 and out["joints_over_2x_gap_ci"] == [-0.5, 0.5]
    with pytest.raises(ValueError, match="paired"):
        sim2sim_report.overload_agreement(a, b[:3], np.array([7, 7, 9]))


def _synthetic_result(rng: np.random.Generator) -> dict:
    pose_ids = np.array([3, 5, 8])
    pairs = (np.repeat(pose_ids, 4), np.tile(np.arange(4), 3))
    n = len(pairs[0])

    def episodes(scale: float) -> dict:
        return {
            "r_eb": rng.uniform(1, 2, n),
            "r_ej": rng.uniform(1, 2, n),
            "mcf": rng.uniform(300, 3000, n) * scale,
            "impact_body": rng.integers(0, 3, n).astype(np.float64),
            "impact_time": rng.uniform(0.5, 1.0, n),
            "length": rng.uniform(1.5, 3.0, n),
            "time_limit": np.zeros(n, bool),
            "fault": np.zeros(n, bool),
            "joint_peak": rng.uniform(0.2, 4.0, (n, len(robot.LOADED_JOINTS)))
            * np.asarray(robot.joint_ratings()),
        }

    passes = {
        k: {s: episodes(1.0 if k == "free" else 0.2) for s in sim2sim_report.SIMS} for k in ("free", "policy")
    }
    passes["policy"]["mjc"]["fault"][5] = True  # left out of every comparison
    replay = episodes(0.2)
    return {
        "pose_ids": pose_ids,
        "pairs": pairs,
        "body_names": ("base", "ball", "torso"),
        "passes": passes,
        "replay": replay,
    }


def test_summary_carries_the_overload_of_both_simulators(tmp_path):
    result = _synthetic_result(np.random.default_rng(1))
    summary = sim2sim_report.summarise(result)
    o = summary["overall"]
    assert set(o["overload"]) == set(o["overload_agreement"]) == {"free", "policy", "replay"}
    assert set(o["overload"]["replay"]) == {"mjc"}
    ok = ~result["passes"]["policy"]["mjc"]["fault"]
    for k in ("free", "policy"):
        for s in sim2sim_report.SIMS:
            row = o["overload"][k][s]
            assert row["episodes"] == ok.sum() == 11
            ratios = group_ratios(result["passes"][k][s]["joint_peak"][ok])
            for g in GROUPS:
                assert row["groups"][g]["over_2x"] == pytest.approx(np.mean(ratios[g] > 2.0))
        # the agreement is of the shares the two summaries give
        agr = o["overload_agreement"][k]
        for g in GROUPS:
            gap = (
                o["overload"][k]["mjc"]["groups"][g]["over_2x"]
                - o["overload"][k]["warp"]["groups"][g]["over_2x"]
            )
            assert agr["groups"][g]["over_2x_gap"] == pytest.approx(gap)
            lo, hi = agr["groups"][g]["over_2x_gap_ci"]
            assert lo <= agr["groups"][g]["over_2x_gap"] <= hi
        assert agr["joints_over_2x_gap"] == pytest.approx(
            o["overload"][k]["mjc"]["joints_over_2x"] - o["overload"][k]["warp"]["joints_over_2x"]
        )
    meta = {"episodes": 4, "start_key": "pose * 20 + episode", "solver_differences": ["x"]}
    text = sim2sim_report.markdown(summary, meta)
    for g in GROUPS:
        assert f"| {g} > 2x |" in text and f"| {g} > 2x: same flag |" in text
    assert "policy replayed open loop, MuJoCo C" in text
    # the episodes file: a row per pass and simulator (and the replay), the group ratios of its peaks
    import csv
    import io

    rows = list(csv.DictReader(io.StringIO(sim2sim_report.episodes_csv(result))))
    assert len(rows) == 12 * 5 and sum(r["pass"] == "replay" for r in rows) == 12
    peaks = [f"peak_{j}" for j in robot.LOADED_JOINTS]
    for r in rows[::7]:
        peak = np.array([[float(r[c]) for c in peaks]])
        for g, v in group_ratios(peak).items():
            assert float(r[f"ratio_{g}"]) == pytest.approx(v[0], rel=1e-5)
        assert int(r["joints_over_2x"]) == int((peak / np.asarray(robot.joint_ratings()) > 2.0).sum())
