"""The arm controller and world isolation through :class:`FallEnv` (CPU, Warp's CPU device).

Tracking tolerances here were measured on this model (Newton 1.8 / MuJoCo Warp, 200 Hz) and are
physical: a joint drive is a PD servo ``tau = ke (q_target - q) - kd qd``, so under gravity a held
joint sags by ``tau_g / ke`` (<= 0.034 rad here) and a joint whose target ramps at speed ``v`` lags
behind it by about ``kd / ke * v`` (0.3-0.5 of one control step's increment).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from warpfall.sim import robot
from warpfall.sim.config import EPISODE_STATS, EnvConfig
from warpfall.sim.env import FallEnv

CONTROL_DT = 0.08  # [s]: 16 substeps of 5 ms
V_MAX = np.asarray(robot.max_joint_speeds(), np.float64)
KE = np.array([robot.ARM_JOINT_PARAMS[n[2:]][3] for n in robot.ACTUATED_JOINTS])
KD = np.array([robot.ARM_JOINT_PARAMS[n[2:]][4] for n in robot.ACTUATED_JOINTS])
HOLD_TOL = 0.045  # [rad] static tracking error of a held pose (measured <= 0.034)
FREE_LIMIT_MARGIN = 0.01  # [rad] soft-limit penetration, arms moving freely (measured <= 0.002)
IMPACT_LIMIT_MARGIN = 0.2  # [rad] the same while the robot lands on its arms (measured <= 0.123)


@pytest.fixture(scope="module")
def upright() -> FallEnv:
    """3 worlds balanced exactly upright: they stay up for ~0.5 s, longer with the arms hanging."""
    env = FallEnv(EnvConfig(world_count=3, auto_reset=False, tilt_deg=(0.0, 0.0)), device="cpu")
    assert env.cfg.control_dt == pytest.approx(CONTROL_DT)
    return env


def limits(env: FallEnv) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(env.layout.lower, np.float32), np.asarray(env.layout.upper, np.float32)


def targets(env: FallEnv) -> np.ndarray:
    """The env's current joint targets (W, 14), checked equal to Newton's control array."""
    t = env._target_q.numpy().copy()
    flat = env.control.joint_target_q.numpy().reshape(env.world_count, env.layout.coords_per_world)
    np.testing.assert_array_equal(flat[:, list(env.layout.act_coord)], t)
    return t


def reset_rest_pose(env: FallEnv) -> np.ndarray:
    lo, hi = limits(env)
    rest = np.clip(np.zeros((1, 14), np.float32), lo, hi)
    env.set_pose_boxes(rest, rest)
    env.reset()
    return targets(env)


def test_zero_action_holds_targets(upright):
    """Zero speed action: targets stay bit-identical to the reset pose; joints hold it under gravity."""
    env, W = upright, upright.world_count
    lo, hi = limits(env)
    rng = np.random.default_rng(11)
    pose_a = np.array([0.5, 0.3, 0.2, 0.8, 0.1, -0.2, 0.15] * 2, np.float32)
    box_lo = lo + (hi - lo) * np.tile(rng.uniform(0.3, 0.45, 7), 2).astype(np.float32)  # symmetric
    box_hi = box_lo + (hi - lo) * np.float32(0.1)
    boxes_lo = np.stack([np.clip(np.zeros(14, np.float32), lo, hi), pose_a, box_lo])
    boxes_hi = np.stack([boxes_lo[0], pose_a, box_hi])
    env.set_pose_boxes(boxes_lo, boxes_hi, choice=np.arange(3, dtype=np.int32))
    obs = env.reset()
    t0 = targets(env)
    np.testing.assert_array_equal(t0[:2], boxes_lo[:2])
    assert np.all((t0[2] >= box_lo) & (t0[2] <= box_hi))
    np.testing.assert_array_equal(obs[:, :14].numpy(), t0)  # starts exactly on its targets
    other = np.delete(env.control.joint_target_q.numpy().reshape(W, -1), list(env.layout.act_coord), 1)
    other = other.copy()
    worst = 0.0
    for _ in range(5):  # 0.4 s, before the raised-arm poses tip over
        obs, _, done, _, _ = env.step(torch.zeros(W, 14))
        np.testing.assert_array_equal(targets(env), t0)
        flat = env.control.joint_target_q.numpy().reshape(W, -1)
        np.testing.assert_array_equal(np.delete(flat, list(env.layout.act_coord), 1), other)
        np.testing.assert_array_equal(obs[:, 38:52].numpy(), 0.0)  # previous action
        err = np.abs(obs[:, :14].numpy() - t0)
        worst = max(worst, float(err.max()))
        assert not done.any()
    assert worst < HOLD_TOL, worst
    assert worst > 1e-3  # gravity really acts on the raised arms


@pytest.mark.parametrize(
    "case",
    [
        ((3, 0, 11), (0.5, -0.7, 0.6)),  # r_elbow, r_shoulder_sagittal, l_wrist_1
        ((1, 9, 5), (0.8, 0.4, -0.5)),  # r_shoulder_frontal, l_shoulder_transversal, r_wrist_2
    ],
    ids=["elbow-sagittal-wrist1", "frontal-transversal-wrist2"],
)
def test_constant_action_moves_target_by_speed_times_dt(upright, case):
    """Constant action ``a`` on one joint per world: its target moves by exactly ``a v_max 0.08 s``
    per control step, all other targets stay put; the joint follows at the commanded speed, lagging
    by the drive's ``kd / ke * v`` (measured within 6 % of one step's increment from the second
    step on, asserted within 12 %; speed measured at 0.94-1.16 of the command, asserted 0.8-1.2)
    and by less than 70 % of one increment from the first step on (measured 0.29-0.63)."""
    env, W = upright, upright.world_count
    joints, values = case
    t_prev = reset_rest_pose(env)
    a = torch.zeros(W, 14)
    for w, (j, x) in enumerate(zip(joints, values, strict=True)):
        a[w, j] = x
    for step in range(4):
        obs, *_ = env.step(a)
        t = targets(env)
        inc = a.numpy().astype(np.float64) * V_MAX * CONTROL_DT
        np.testing.assert_allclose(t - t_prev, inc, rtol=1e-5, atol=1e-6)
        mask = a.numpy() == 0
        np.testing.assert_array_equal(t[mask], t_prev[mask])  # untouched joints: exactly
        for w, j in enumerate(joints):
            v = values[w] * V_MAX[j]
            lag = (t[w, j] - obs[w, j].item()) / inc[w, j]  # in units of one step's increment
            assert 0.1 < lag < 0.7, (step, j, lag)
            if step >= 1:
                assert abs(lag - KD[j] / KE[j] * v / inc[w, j]) < 0.12, (step, j, lag)
                assert 0.8 < obs[w, 14 + j].item() / v < 1.2, (step, j, obs[w, 14 + j].item(), v)
        t_prev = t
    np.testing.assert_allclose(obs[:, 38:52].numpy(), a.numpy())


def test_saturating_actions_stay_inside_limits(upright):
    """+1 (and beyond the clip) for 20 steps, then the opposite: every target reaches its limit
    exactly and never leaves it, targets move by at most v_max * 0.08 s per step, and the measured
    joints stay inside the limits up to the soft-limit penetration of MuJoCo's constraints.

    Measured: while a world has not touched the ground the joints overshoot a limit by at most
    0.002 rad; once the robot lands (on its raised arms, ~0.8 s in) the impact pushes a joint
    through its soft limit by up to 0.123 rad (l_shoulder_frontal, one control step, then back
    within 0.03 rad): the targets never leave the limits, the drive and limit constraint are soft.
    """
    env, W = upright, upright.world_count
    lo, hi = limits(env)
    reset_rest_pose(env)
    rng = np.random.default_rng(12)
    sign = np.ones((W, 14), np.float32)
    sign[1] = rng.choice([-1.0, 1.0], 14)
    sign[2] = -3.0 * sign[1]  # clipped to -/+1
    t_prev = targets(env)
    worst_free = worst_impact = 0.0
    for step in range(40):
        a = sign if step < 20 else -sign
        obs, *_ = env.step(torch.from_numpy(a))
        t = targets(env)
        assert np.all((t >= lo) & (t <= hi)), step
        assert np.all(np.abs(t - t_prev) <= V_MAX * CONTROL_DT + 1e-5), step
        over = np.max(np.maximum(lo - obs[:, :14].numpy(), obs[:, :14].numpy() - hi), axis=1)
        landed = env._touched.numpy() != 0  # a non-ball body touched the ground by the end of this step
        worst_free = max(worst_free, float(over[~landed].max(initial=0.0)))
        worst_impact = max(worst_impact, float(over[landed].max(initial=0.0)))
        if step in (19, 39):
            up = a > 0
            np.testing.assert_array_equal(t, np.where(up, hi, lo))  # saturated exactly at a limit
        t_prev = t
    assert worst_free < FREE_LIMIT_MARGIN, worst_free
    assert worst_impact < IMPACT_LIMIT_MARGIN, worst_impact
    assert env._touched.numpy().all()  # every world did land during the test


def test_wrong_action_shape_raises(upright):
    """A (W, 13) or (14, W) action is refused with a message naming both shapes, before any step."""
    env, W = upright, upright.world_count
    t0 = reset_rest_pose(env)
    for shape in ((W, 13), (14, W), (W, 14, 2), (2 * W, 14)):
        with pytest.raises(ValueError, match=r"actions must be \(3, 14\), got"):
            env.step(torch.zeros(shape))
    with pytest.raises(TypeError):
        env.step(np.zeros((W, 14), np.float32))  # a NumPy array is not accepted either
    np.testing.assert_array_equal(targets(env), t0)
    np.testing.assert_array_equal(env._substeps.numpy(), 0)  # nothing was stepped


def test_broadcastable_action_shape_raises(upright):
    env = upright
    reset_rest_pose(env)
    for shape in ((14,), (1, 14), ()):
        with pytest.raises(ValueError, match="actions must be"):
            env.step(torch.full(shape, 0.5))


# ---------------------------------------------------------------------------------------- isolation


@pytest.fixture(scope="module")
def env_pair() -> tuple[FallEnv, FallEnv]:
    """Two identical envs (same seed, default 0.5-2 deg tilt: the worlds fall and hit the ground)."""
    cfg = dict(world_count=4, auto_reset=False, seed=7)
    return FallEnv(EnvConfig(**cfg), device="cpu"), FallEnv(EnvConfig(**cfg), device="cpu")


def world_view(env: FallEnv, worlds) -> dict[str, np.ndarray]:
    nb, W = env.body_count, env.world_count
    return {
        "obs": env.obs.numpy()[worlds].copy(),
        "reward": env.reward.numpy()[worlds].copy(),
        "done": env.done.numpy()[worlds].copy(),
        "episode_stats": env.episode_stats.numpy()[worlds].copy(),
        "body_q": env.state_0.body_q.numpy().reshape(W, nb, 7)[worlds].copy(),
        "body_qd": env.state_0.body_qd.numpy().reshape(W, nb, 6)[worlds].copy(),
        "joint_q": env.state_0.joint_q.numpy().reshape(W, -1)[worlds].copy(),
        "body_max_fz": env.body_max_fz.numpy()[worlds].copy(),
    }


def test_resetting_some_worlds_leaves_the_others_bit_identical(env_pair):
    """Env B resets world 1 after 3 steps, env A does not; worlds 0, 2, 3 stay bit-identical.

    Measured on the CPU: max |difference| = 0 exactly for obs, reward, done, episode stats,
    body_q/body_qd/joint_q and the per-body force maxima over 24 control steps with random actions,
    through ground contact, so bit-identity is asserted. It holds because MuJoCo Warp solves each
    world's constraints separately, and on the CPU Warp runs a launch's threads in order, so each
    world's contacts keep their order in the shared buffer whatever another world does. On CUDA
    the contact slots come from atomics and their order may vary between runs (not measured: this
    file runs on the CPU only); there a tolerance rather than bit-identity may be needed.
    """
    a, b = env_pair
    W, keep = a.world_count, [0, 2, 3]
    a.reset(seed=7)
    b.reset(seed=7)
    rng = np.random.default_rng(13)
    touched_any = False
    for step in range(24):
        act = torch.from_numpy(rng.uniform(-1.0, 1.0, (W, 14)).astype(np.float32))
        if step == 3:
            before = world_view(b, [1])
            b.reset_worlds(torch.tensor([False, True, False, False]))
            assert b.episode_index.tolist() == [0, 1, 0, 0]
            assert b._substeps.numpy()[1] == 0 and a._substeps.numpy()[1] == 3 * 16
            assert not np.array_equal(world_view(b, [1])["body_q"], before["body_q"])  # a new start
        a.step(act)
        b.step(act)
        va, vb = world_view(a, keep), world_view(b, keep)
        for k in va:
            np.testing.assert_array_equal(va[k], vb[k], err_msg=f"{k} at step {step}")
        touched_any |= bool(a._touched.numpy()[keep].any())
    assert touched_any  # ground contact happened in the compared worlds
    assert not np.array_equal(a.obs.numpy()[1], b.obs.numpy()[1])  # world 1 really differs
    assert len(EPISODE_STATS) == a.episode_stats.shape[1]


def test_block_pose_boxes_give_each_block_its_own_poses(upright):
    """set_block_pose_boxes: 3 worlds in 3 blocks, block b drawing only among its own boxes."""
    env = upright
    lo, hi = limits(env)
    rest = np.clip(np.zeros(14, np.float32), lo, hi)
    pose = [rest + np.float32(0.1) * (b + 1) * (hi - lo) for b in range(4)]
    blocks = [
        (pose[0][None], pose[0][None]),
        (np.stack(pose[1:3]), np.stack(pose[1:3])),
        (pose[3][None], pose[3][None]),
    ]
    env.set_block_pose_boxes(blocks, symmetric=False)
    for _ in range(3):
        env.reset()
        t = targets(env)
        np.testing.assert_array_equal(t[0], pose[0])
        assert any(np.array_equal(t[1], p) for p in pose[1:3])
        np.testing.assert_array_equal(t[2], pose[3])
    with pytest.raises(ValueError, match="equal blocks"):
        env.set_block_pose_boxes(blocks[:2])
    with pytest.raises(ValueError, match="outside its range"):
        env.set_block_pose_boxes([(lo[None] - 1, hi[None])] * 3)
