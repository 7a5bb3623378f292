"""The simulator against physical facts (CPU, Warp's CPU device)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from warpfall.sim.config import EPISODE_STATS, EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.scenarios import grid_pose_boxes, pose_grid
from warpfall.study.protocol.episodes import run_fixed_episodes

G = 9.81
MCF = EPISODE_STATS.index("mcf")
TIME = EPISODE_STATS.index("impact_time")


def run_until_done(env: FallEnv, max_steps: int = 70, actions=None) -> np.ndarray:
    """Step a no-auto-reset env until every world has finished; return the episode stats rows."""
    finished = torch.zeros(env.world_count, dtype=torch.bool)
    stats = torch.zeros(env.world_count, len(EPISODE_STATS))
    for _ in range(max_steps):
        _, _, done, _, _ = env.step(actions)
        stats[done] = env.episode_stats[done]
        finished |= done
        if finished.all():
            break
    assert finished.all(), "some worlds never finished their episode"
    return stats.numpy()


@pytest.fixture(scope="module")
def fall_env():
    return FallEnv(EnvConfig(world_count=4, auto_reset=False, seed=3), device="cpu")


def test_upright_robot_rests_on_its_ball_with_mg(fall_env):
    """Balanced exactly upright (no tilt, symmetric pose): summed ground force z = m g within 2 %."""
    env = FallEnv(EnvConfig(world_count=2, tilt_deg=(0.0, 0.0), auto_reset=False), device="cpu")
    env.reset()
    fz = []
    for step in range(8):  # 0.64 s: settle, then measure
        env.step(torch.zeros(2, 14))
        if step >= 4:
            fz.append(env.contact_forces()[:, :, 2].sum(dim=1).numpy())
    weight = env.total_mass * G
    np.testing.assert_allclose(np.mean(fz, axis=0), weight, rtol=0.02)
    assert abs(env.total_mass - 30.0) <= 1.0


def test_uncontrolled_fall_reaches_the_ground(fall_env):
    """From the rest pose a small tilt ends on the ground in 0.3-3 s, with Mcf of 10^2-10^4 N."""
    fall_env.reset(seed=3)
    s = run_until_done(fall_env)
    assert np.all((s[:, TIME] > 0.3) & (s[:, TIME] < 3.0)), s[:, TIME]
    assert np.all((s[:, MCF] > 100.0) & (s[:, MCF] < 10000.0)), s[:, MCF]
    ball = fall_env.layout.body_index("ball")
    assert np.all(s[:, EPISODE_STATS.index("impact_body")] != ball)


def test_same_seed_same_episode(fall_env):
    fall_env.reset(seed=11)
    a = run_until_done(fall_env)
    fall_env.reset(seed=11)
    b = run_until_done(fall_env)
    np.testing.assert_array_equal(a, b)
    fall_env.reset(seed=12)
    c = run_until_done(fall_env)
    assert not np.array_equal(a[:, MCF], c[:, MCF])


def test_higher_drop_gives_larger_impact():
    """The upright robot dropped on its ball: the ball's peak force grows with the drop height."""
    peaks = []
    for h in (0.05, 0.15, 0.35):
        env = FallEnv(
            EnvConfig(world_count=1, tilt_deg=(0.0, 0.0), drop_height=h, damage_ball=True, auto_reset=False),
            device="cpu",
        )
        env.reset()
        for _ in range(5):  # 0.4 s: the impact happens within the first 0.27 s
            env.step(torch.zeros(1, 14))
        peaks.append(float(env._mcf.numpy()[0]))
    assert peaks[0] < peaks[1] < peaks[2], peaks
    assert peaks[0] > 30.0 * G  # more than the robot's weight


def test_impact_force_converges_in_the_step_size():
    """The same drop at 5, 2.5 and 1.25 ms steps (one 80 ms control step each): the peak force
    changes less with each halving, and by under 5 % from the default 5 ms to 1.25 ms."""
    peaks = []
    for hz, substeps in ((200, 16), (400, 32), (800, 64)):
        cfg = EnvConfig(
            world_count=1,
            tilt_deg=(0.0, 0.0),
            drop_height=0.15,
            damage_ball=True,
            auto_reset=False,
            physics_dt=1.0 / hz,
            substeps=substeps,
        )
        env = FallEnv(cfg, device="cpu")
        env.reset()
        for _ in range(5):  # 0.4 s: the ball lands within the first 0.27 s
            env.step(torch.zeros(1, 14))
        peaks.append(float(env.running_stats()["mcf"][0]))
    coarse, mid, fine = peaks
    assert abs(mid - fine) < abs(coarse - mid), peaks
    assert abs(coarse - fine) / fine < 0.05, peaks


def test_a_coupled_ball_slows_the_fall():
    """Damping the ball joint (wheels back-driven) makes ball and body fall as one, later: over five
    grid poses the impact comes later than with the nearly free ball of the model."""
    ids = np.array([0, 156, 312, 468, 624])
    times = {}
    for damping in (None, 20.0):
        cfg = EnvConfig(ball_damping=damping)
        ep = run_fixed_episodes(pose_grid(), ids, 1, cfg, "cpu", batch_worlds=len(ids), progress=False)
        times[damping] = ep["impact_time"]
    assert times[20.0].mean() > times[None].mean() + 0.2, times
    with pytest.raises(ValueError, match="ball_damping"):
        EnvConfig(ball_damping=-1.0)


def test_free_fall_timing():
    """Before touching down, the dropped robot falls as g t^2 / 2 (no drag, no support)."""
    h = 1.0
    cfg = EnvConfig(world_count=1, tilt_deg=(0.0, 0.0), drop_height=h, auto_reset=False)
    env = FallEnv(cfg, device="cpu")
    env.reset()
    z0 = float(env.state_0.body_q.numpy()[0, 2])
    env.step(torch.zeros(1, 14))  # 0.08 s
    t = env.cfg.control_dt
    dz = z0 - float(env.state_0.body_q.numpy()[0, 2])
    # semi-implicit integration at dt = 5 ms: z drops by g dt^2 k(k+1)/2 after k steps
    k = env.cfg.substeps
    expected = G * env.cfg.physics_dt**2 * k * (k + 1) / 2
    assert abs(dz - expected) < 0.002, (dz, expected, 0.5 * G * t * t)
    assert np.all(env.contact_forces().numpy() == 0.0)


def test_no_nan_over_whole_episodes_of_grid_poses():
    grid = pose_grid()
    ids = np.array([0, 124, 312, 400, 555, 624, 77, 250])
    env = FallEnv(EnvConfig(world_count=len(ids), auto_reset=False, seed=5), device="cpu")
    lo, hi = grid_pose_boxes(grid, noise=False)
    env.set_pose_boxes(lo, hi, choice=ids.astype(np.int32))
    obs = env.reset()
    finished = torch.zeros(len(ids), dtype=torch.bool)
    for _ in range(70):
        obs, rew, done, _, _ = env.step(torch.zeros(len(ids), 14))
        assert torch.isfinite(obs).all() and torch.isfinite(rew).all()
        finished |= done
        if finished.all():
            break
    assert finished.all()
    assert torch.isfinite(env.episode_stats).all()


def test_contact_gap_changes_no_solved_contact():
    """MuJoCo solves only contacts at distance < 0 here, so Newton's 0.1 m detection gap only adds
    contact records: with gap 0 the falls are bit-identical while the records drop ~30x."""
    out = {}
    for gap in (0.1, 0.0):
        env = FallEnv(EnvConfig(world_count=4, auto_reset=False, seed=5, contact_gap=gap), device="cpu")
        lo, hi = grid_pose_boxes(pose_grid(), noise=False)
        ids = [0, 200, 400, 624]
        env.set_pose_boxes(lo[ids], hi[ids], choice=np.arange(4, dtype=np.int32))
        env.reset()
        gen = torch.Generator().manual_seed(2)
        records = []
        for _ in range(12):  # ~1 s: through the impacts
            obs, *_ = env.step(torch.rand(4, 14, generator=gen) * 2 - 1)
            records.append(int(env.solver.mjw_data.nacon.numpy()[0]))
        out[gap] = (obs.clone(), env.body_max_fz.clone(), np.mean(records))
    torch.testing.assert_close(out[0.0][0], out[0.1][0], rtol=0, atol=0)
    torch.testing.assert_close(out[0.0][1], out[0.1][1], rtol=0, atol=0)
    assert out[0.1][2] > 10 * out[0.0][2], (out[0.1][2], out[0.0][2])
