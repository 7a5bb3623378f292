"""The perturbation knobs of EnvConfig (issue #22) against physical facts and hand-worked numbers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp

from kernels.perturb import add_observation_noise
from warpfall.sim import robot
from warpfall.sim.config import NOISY_OBS, EnvConfig
from warpfall.sim.env import FallEnv

G = 9.81


def resting_ground_force(env: FallEnv) -> np.ndarray:
    """Summed ground force z [N] per world of the upright robot, averaged over 0.4-0.64 s."""
    env.reset()
    fz = []
    for step in range(8):
        env.step(torch.zeros(env.world_count, 14))
        if step >= 4:
            fz.append(env.contact_forces()[:, :, 2].sum(dim=1).numpy())
    return np.mean(fz, axis=0)


@pytest.fixture(scope="module")
def mixed_env():
    """Latency drawn per episode (0 or 1), a 0.3 m/s push and observation noise, upright start."""
    cfg = EnvConfig(
        world_count=8,
        tilt_deg=(0.0, 0.0),
        auto_reset=False,
        action_latency=(0, 1),
        push_speed=0.3,
        obs_noise_std=0.05,
        seed=5,
    )
    return FallEnv(cfg, device="cpu")


def test_mass_scale_scales_the_resting_ground_force():
    """Scaling every body's mass by 1.1 raises the resting ground force by 10 % (m g); per-body draws
    in [0.9, 1.1] give the drawn total mass times g."""
    upright = {"tilt_deg": (0.0, 0.0), "auto_reset": False, "world_count": 2}
    env = FallEnv(EnvConfig(mass_scale=1.1, **upright), device="cpu")
    np.testing.assert_allclose(resting_ground_force(env), 1.1 * env.total_mass * G, rtol=0.005)
    env = FallEnv(EnvConfig(mass_scale=(0.9, 1.1), **upright), device="cpu")
    fz = resting_ground_force(env)
    scale = env.perturbations()["body_scale"]
    assert scale.min() >= 0.9 and scale.max() <= 1.1 and np.unique(scale).size == scale.size
    masses = np.asarray(env.layout.body_masses)
    np.testing.assert_allclose(fz, (scale * masses).sum(axis=1) * G, rtol=0.005)


def test_softer_contact_lowers_the_peak_force():
    """The same 15 cm drop on the ball in six worlds whose contact time constants are drawn in
    [0.01, 0.04] s: the peak force falls monotonically as the contact gets softer."""
    cfg = EnvConfig(
        world_count=6,
        tilt_deg=(0.0, 0.0),
        drop_height=0.15,
        damage_ball=True,
        auto_reset=False,
        contact_timeconst=(0.01, 0.04),
    )
    env = FallEnv(cfg, device="cpu")
    env.reset()
    for _ in range(5):  # 0.4 s: the ball lands within the first 0.27 s
        env.step(torch.zeros(6, 14))
    tc = env.perturbations()["contact_timeconst"]
    peak = env.running_stats()["mcf"]
    order = np.argsort(tc)
    assert np.all(np.diff(peak[order]) < 0.0), (tc[order], peak[order])
    solref = env.solver.mjw_model.geom_solref.numpy()
    np.testing.assert_array_equal(solref[:, :, 0], np.repeat(tc[:, None], solref.shape[1], axis=1))


def test_frictionless_ground_keeps_the_push():
    """With no friction, nothing acts horizontally on the pushed upright robot: after 0.32 s its base
    still moves at the push speed (friction 1 stops the ball and tips the body instead)."""
    speeds = {}
    for mu in (0.0, 1.0):
        cfg = EnvConfig(world_count=1, tilt_deg=(0.0, 0.0), auto_reset=False, friction=mu, push_speed=0.3)
        env = FallEnv(cfg, device="cpu")
        env.reset()
        for _ in range(4):
            env.step(torch.zeros(1, 14))
        v = env.state_0.body_qd.numpy()[env.root_body][:3]
        speeds[mu] = float(np.hypot(v[0], v[1]))
    assert abs(speeds[0.0] - 0.3) < 0.01, speeds
    assert abs(speeds[1.0] - 0.3) > 0.05, speeds


def test_push_is_the_base_velocity_at_the_start(mixed_env):
    env = mixed_env
    env.reset()
    v = env.state_0.body_qd.numpy().reshape(env.world_count, env.body_count, 6)[:, env.root_body, :3]
    np.testing.assert_allclose(np.hypot(v[:, 0], v[:, 1]), 0.3, rtol=1e-5)
    np.testing.assert_allclose(v[:, 2], 0.0, atol=1e-7)
    assert np.unique(np.round(np.arctan2(v[:, 1], v[:, 0]), 4)).size == env.world_count  # azimuths
    np.testing.assert_allclose(env.perturbations()["push_velocity"], v, rtol=1e-6)


def test_latency_applies_the_previous_action(mixed_env):
    """Hand-worked: action 0.5 on every joint at step 0, then 0. A world without latency moves its
    targets by 0.5 * v_max * 0.08 s (0.12 rad at 3 rad/s, 0.16 rad at 4 rad/s) in step 0; a world
    with one step of latency holds them in step 0 and moves them in step 1. The observed previous
    action is the applied one."""
    env = mixed_env
    env.reset()
    lat = env.perturbations()["action_latency"]
    assert set(lat.tolist()) == {0, 1}, lat
    moved = 0.5 * np.asarray(robot.max_joint_speeds()) * 0.08
    a = torch.full((env.world_count, 14), 0.5)
    obs, *_ = env.step(a)
    q1, prev1 = env._target_q.numpy().copy(), obs[:, 38:52].numpy().copy()
    obs, *_ = env.step(torch.zeros_like(a))
    q2, prev2 = env._target_q.numpy().copy(), obs[:, 38:52].numpy().copy()
    late, now = lat == 1, lat == 0
    np.testing.assert_allclose(q1[now], np.broadcast_to(moved, q1[now].shape), rtol=1e-5)
    np.testing.assert_allclose(q1[late], 0.0, atol=1e-7)
    np.testing.assert_allclose(q2, np.broadcast_to(moved, q2.shape), rtol=1e-5)
    np.testing.assert_allclose(prev1[now], 0.5)
    np.testing.assert_allclose(prev1[late], 0.0)
    np.testing.assert_allclose(prev2[now], 0.0)
    np.testing.assert_allclose(prev2[late], 0.5)


def test_observation_noise_touches_only_the_sensed_entries(mixed_env):
    """Two resets with the same seed see the same noisy observation; the previous action and the
    one-hot are never noised."""
    env = mixed_env
    a = env.reset(seed=5).clone()
    b = env.reset(seed=5).clone()
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    np.testing.assert_array_equal(a[:, 38:].numpy(), 0.0)
    c = env.reset(seed=6).clone()
    assert not torch.equal(a[:, :NOISY_OBS], c[:, :NOISY_OBS])


def test_observation_noise_kernel_has_the_given_std_and_zero_mean():
    """Against NumPy statistics: 4096 x 38 draws of std 0.2 have mean 0 (within 4 standard errors)
    and std 0.2 (within 2 %); the same inputs draw the same noise, the next step new, uncorrelated
    noise; entries past ``count`` stay untouched."""
    W, std = 4096, 0.2

    def draw(step: int) -> np.ndarray:
        obs = wp.zeros((W, 52), dtype=wp.float32, device="cpu")
        keys = wp.array(np.arange(W, dtype=np.int32), dtype=wp.int32, device="cpu")
        episode = wp.zeros(W, dtype=wp.int32, device="cpu")
        substeps = wp.full(W, 16 * step, dtype=wp.int32, device="cpu")
        wp.launch(
            add_observation_noise,
            dim=W,
            device="cpu",
            inputs=[7, keys, episode, substeps, 16, std, NOISY_OBS],
            outputs=[obs],
        )
        return obs.numpy()

    n0, n0b, n1 = draw(0), draw(0), draw(1)
    np.testing.assert_array_equal(n0, n0b)
    np.testing.assert_array_equal(n0[:, NOISY_OBS:], 0.0)
    x = n0[:, :NOISY_OBS].ravel()
    assert abs(x.mean()) < 4.0 * std / np.sqrt(x.size), x.mean()
    assert abs(x.std() / std - 1.0) < 0.02, x.std()
    y = n1[:, :NOISY_OBS].ravel()
    assert abs(np.corrcoef(x, y)[0, 1]) < 0.02


def test_perturbations_leave_pose_and_tilt_alone():
    """The perturbation stream is apart from the pose and tilt stream: a perturbed reset places the
    robot exactly as the default one, and the draws repeat for the same seed, key and episode."""
    base = {"world_count": 4, "auto_reset": False, "seed": 2}
    plain = FallEnv(EnvConfig(**base), device="cpu")
    pert = FallEnv(EnvConfig(mass_scale=(0.9, 1.1), friction=(0.5, 1.5), **base), device="cpu")
    plain.reset()
    pert.reset()
    np.testing.assert_array_equal(plain.state_0.joint_q.numpy(), pert.state_0.joint_q.numpy())
    first = pert.perturbations()
    pert.reset()
    np.testing.assert_array_equal(first["friction"], pert.perturbations()["friction"])
    pert.set_rng_keys(np.array([1, 0, 2, 3]))
    pert.reset()
    np.testing.assert_array_equal(first["friction"][[1, 0, 2, 3]], pert.perturbations()["friction"])
    mu = pert.solver.mjw_model.geom_friction.numpy()[:, :, 0]
    np.testing.assert_array_equal(mu, np.repeat(first["friction"][[1, 0, 2, 3], None], mu.shape[1], 1))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"mass_scale": (1.1, 0.9)}, "mass_scale"),
        ({"mass_scale": None}, "mass_scale"),
        ({"contact_timeconst": 0.005}, r"contact_timeconst.*0\.01"),
        ({"friction": -0.1}, "friction"),
        ({"action_latency": 2}, "action_latency"),
        ({"action_latency": 0.5}, "action_latency"),
        ({"push_speed": (0.3,)}, "push_speed"),
        ({"obs_noise_std": -1.0}, "obs_noise_std"),
        ({"tilt_deg": (0.0, 60.0)}, "tilt_deg"),
        ({"ball_damping": (5.0, 1.0)}, "ball_damping"),
    ],
)
def test_bad_perturbations_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig(**kwargs)


def test_perturbed_lists_what_is_set():
    assert EnvConfig().perturbed() == []
    assert EnvConfig(ball_damping=5.0).perturbed() == []  # fixed in the model, not a per-episode knob
    cfg = EnvConfig(mass_scale=[0.9, 1.1], obs_noise_std=0.01, ball_damping=[1.0, 2.0])
    assert cfg.mass_scale == (0.9, 1.1)  # a list read back from JSON
    assert set(cfg.perturbed()) == {"mass_scale", "obs_noise_std", "ball_damping"}
