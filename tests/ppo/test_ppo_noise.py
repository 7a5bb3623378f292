"""The action-noise bound: σ ≤ σ_max after every PPO step, where the entropy bonus alone would grow it."""

import math

import pytest
import torch

from warpfall.ppo.algorithm import PPO
from warpfall.ppo.config import PolicyConfig, PPOConfig, TrainConfig
from warpfall.ppo.model import ActorCritic

NUM_ENVS, NUM_OBS, NUM_ACTIONS = 16, 3, 2


def one_update(max_noise_std: float | None) -> torch.Tensor:
    """One epoch of one mini-batch, rewards 0, an entropy bonus that dominates: σ after the step."""
    torch.manual_seed(0)
    policy = ActorCritic(NUM_OBS, NUM_ACTIONS, PolicyConfig(hidden_dims=(8,), max_noise_std=max_noise_std))
    cfg = PPOConfig(
        num_steps_per_env=4,
        num_learning_epochs=1,
        mini_batch_size=NUM_ENVS * 4,
        entropy_coef=1e3,
        learning_rate=0.1,
        schedule="fixed",
    )
    ppo = PPO(policy, cfg, num_envs=NUM_ENVS, device="cpu")
    no = torch.zeros(NUM_ENVS, dtype=torch.bool)
    with torch.inference_mode():  # collection, as in the runner
        for _ in range(cfg.num_steps_per_env):
            ppo.act(torch.randn(NUM_ENVS, NUM_OBS))
            ppo.process_env_step(torch.zeros(NUM_ENVS), no, no)
        ppo.compute_returns(torch.randn(NUM_ENVS, NUM_OBS))
    ppo.update()
    return policy.std.detach()


def test_entropy_bonus_alone_grows_sigma_by_one_adam_step():
    # the first Adam step moves log σ by lr · g/|g| = 0.1 against the (entropy-dominated) gradient
    torch.testing.assert_close(one_update(max_noise_std=10.0), torch.full((NUM_ACTIONS,), math.exp(0.1)))


def test_sigma_is_projected_onto_its_bound():
    torch.testing.assert_close(one_update(max_noise_std=1.05), torch.full((NUM_ACTIONS,), 1.05))
    # the default bound is the initial σ 1.0, the half-width of the env's action range
    assert PolicyConfig().max_noise_std == PolicyConfig().init_noise_std == 1.0
    torch.testing.assert_close(one_update(max_noise_std=1.0), torch.ones(NUM_ACTIONS))


def test_bound_below_the_initial_sigma_is_refused():
    with pytest.raises(ValueError, match=r"max_noise_std=0.5 must be >= init_noise_std=1.0"):
        PolicyConfig(max_noise_std=0.5)


def test_config_saved_before_the_bound_resumes_unbounded():
    legacy = TrainConfig().to_dict()
    del legacy["policy"]["max_noise_std"]  # as in the checkpoints and config.json of earlier runs
    assert TrainConfig.from_dict(legacy).policy.max_noise_std is None
    assert TrainConfig.from_dict(TrainConfig().to_dict()).policy.max_noise_std == 1.0
    torch.testing.assert_close(one_update(max_noise_std=None), torch.full((NUM_ACTIONS,), math.exp(0.1)))
