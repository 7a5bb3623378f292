"""Adaptive learning-rate rule and the default configuration."""

import pytest

from warpfall.ppo.algorithm import adaptive_learning_rate
from warpfall.ppo.config import PolicyConfig, PPOConfig, RunnerConfig, TrainConfig

TARGET = 8e-3


def test_lr_lowers_when_kl_above_twice_target():
    assert adaptive_learning_rate(1e-3, 2.0 * TARGET + 1e-6, TARGET) == pytest.approx(1e-3 / 1.5)


def test_lr_raises_when_kl_below_half_target():
    assert adaptive_learning_rate(1e-3, 0.5 * TARGET - 1e-6, TARGET) == pytest.approx(1e-3 * 1.5)


@pytest.mark.parametrize("kl", [0.5 * TARGET, TARGET, 2.0 * TARGET])
def test_lr_unchanged_in_between(kl):
    assert adaptive_learning_rate(1e-3, kl, TARGET) == 1e-3


def test_lr_is_clamped():
    assert adaptive_learning_rate(1.2e-5, 1.0, TARGET) == 1e-5
    assert adaptive_learning_rate(9e-3, 0.0, TARGET) == 1e-2
    assert adaptive_learning_rate(1e-3, 1.0, TARGET, min_learning_rate=9e-4) == 9e-4


def test_default_config_matches_paper():
    cfg = TrainConfig()
    assert cfg.policy.hidden_dims == (512, 256, 128)
    assert cfg.policy.activation == "elu"
    assert cfg.policy.init_noise_std == 1.0
    assert cfg.policy.obs_normalization
    ppo = cfg.ppo
    assert ppo.num_steps_per_env == 24
    assert ppo.num_learning_epochs == 5
    assert ppo.mini_batch_size == 16384
    assert ppo.desired_kl == 8e-3
    assert ppo.schedule == "adaptive"
    assert ppo.clip_param == 0.2
    assert ppo.gamma == 0.99
    assert ppo.lam == 0.95
    assert ppo.num_mini_batches(4096) == 6  # 4096 envs * 24 steps / 16384


def test_config_round_trip_and_validation():
    cfg = TrainConfig(
        policy=PolicyConfig(hidden_dims=(32, 16), activation="tanh"),
        ppo=PPOConfig(mini_batch_size=96, schedule="fixed"),
        runner=RunnerConfig(seed=3),
    )
    data = cfg.to_dict()
    assert data["policy"]["hidden_dims"] == [32, 16]
    assert TrainConfig.from_dict(data) == cfg
    with pytest.raises(ValueError, match="bogus"):
        TrainConfig.from_dict({"ppo": {"bogus": 1}})
    with pytest.raises(ValueError, match="schedule"):
        PPOConfig(schedule="linear")
    with pytest.raises(ValueError, match="activation"):
        PolicyConfig(activation="gelu")
