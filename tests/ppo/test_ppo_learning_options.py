"""The learning options of the PPO (value normalisation, bounds loss, the schedule's step, the
explained variance, time limits) against numbers worked out by hand."""

import dataclasses

import pytest
import torch

from warpfall.ppo import PPO, ActorCritic, PolicyConfig, PPOConfig, TrainConfig
from warpfall.ppo.algorithm import bounds_loss, explained_variance
from warpfall.ppo.storage import RolloutStorage, bootstrap_timeouts


def test_value_normalization_round_trip():
    # statistics mean 10, var 4 (std 2), eps 0.01: normalise(14) = 4 / 2.01, the inverse gives 14 back
    policy = ActorCritic(3, 2, PolicyConfig(hidden_dims=(8,), value_normalization=True))
    policy.value_normalizer.mean.fill_(10.0)
    policy.value_normalizer.var.fill_(4.0)
    v = torch.tensor([14.0, 10.0, 6.0])
    torch.testing.assert_close(policy.normalize_values(v), torch.tensor([4.0, 0.0, -4.0]) / 2.01)
    torch.testing.assert_close(policy.denormalize_values(policy.normalize_values(v)), v)
    obs = torch.randn(5, 3)
    # evaluate() is in reward units: the critic's raw output times 2.01 plus 10
    torch.testing.assert_close(policy.evaluate(obs), policy.evaluate_normalized(obs) * 2.01 + 10.0)
    plain = ActorCritic(3, 2, PolicyConfig(hidden_dims=(8,), value_normalization=False))
    assert plain.value_normalizer is None
    torch.testing.assert_close(plain.evaluate(obs), plain.evaluate_normalized(obs))


def test_value_statistics_take_in_the_returns():
    # γ = 0: the returns are the rewards [-4, -2, 0, 2], mean -1, population variance 5; the fresh
    # statistics (count 0) become exactly theirs; a critic that says 0 explains none of their variance
    ppo = _ppo(num_envs=2, num_steps=2, value_normalization=True, gamma=0.0)
    _fill(ppo.storage, rewards=torch.tensor([[-4.0, -2.0], [0.0, 2.0]]), values=torch.zeros(2, 2))
    ppo.compute_returns(torch.zeros(2, 3))
    torch.testing.assert_close(ppo.storage.returns, torch.tensor([[-4.0, -2.0], [0.0, 2.0]]))
    assert ppo.policy.value_normalizer.mean.item() == pytest.approx(-1.0)
    assert ppo.policy.value_normalizer.var.item() == pytest.approx(5.0)
    assert ppo.policy.value_normalizer.count.item() == 4
    assert ppo.explained_variance == pytest.approx(0.0, abs=1e-6)  # stored values 0: R − V = R


def test_bounds_loss_by_hand():
    # soft limit 1.1: μ = 1.5 costs 0.4² = 0.16, μ = −1.2 costs 0.1² = 0.01, |μ| ≤ 1.1 costs nothing;
    # summed over actions, averaged over samples: (0.17 + 0.0) / 2
    mu = torch.tensor([[1.5, -1.2, 0.3], [1.1, -1.0, 0.0]])
    assert bounds_loss(mu, 1.1).item() == pytest.approx(0.085)


def test_explained_variance_by_hand():
    r = torch.tensor([1.0, 3.0, 5.0])
    assert explained_variance(r.clone(), r) == pytest.approx(1.0)
    assert explained_variance(torch.full((3,), 3.0), r) == pytest.approx(0.0)
    # R − V = [0, 0, 1]: Var = 1/3 (unbiased), Var(R) = 4, EV = 1 − 1/12
    assert explained_variance(torch.tensor([1.0, 3.0, 4.0]), r) == pytest.approx(11.0 / 12.0)
    assert explained_variance(torch.zeros(3), torch.ones(3)) != explained_variance(
        torch.zeros(3), torch.ones(3)
    )


@pytest.mark.parametrize(("lr_update", "steps"), [("mini_batch", 6), ("epoch", 3)])
def test_schedule_steps_per_epoch_or_mini_batch(lr_update, steps):
    # 3 epochs of 2 mini-batches at lr 1e-4; the KL stays far below desired_kl / 2 = 0.5, so every
    # step of the schedule multiplies the learning rate by 1.5: 6 steps per iteration, or 3 once per epoch
    ppo = _ppo(num_envs=4, num_steps=2, lr_update=lr_update)
    _fill(ppo.storage, rewards=torch.randn(2, 4), values=torch.zeros(2, 4))
    ppo.storage.compute_returns(torch.zeros(4), 0.9, 0.9)
    ppo.storage.normalize_advantages()
    out = ppo.update()
    assert out["learning_rate"] == pytest.approx(1e-4 * 1.5**steps)


def test_time_limit_lump_is_counted_once():
    """An episode of three steps whose lump (−5) is paid on its time-limit step, γ = 0.9, λ = 1.

    The env does not flag the step as a timeout (``bootstrap_time_limit`` off), so the return is
    complete: R_2 = −5, R_1 = −0.1 + 0.9 (−5) = −4.6, R_0 = −0.1 + 0.9 (−4.6) = −4.24, whatever the
    critic says. Bootstrapped (the earlier behaviour) with a critic that has learnt V(s_2) = −5, the
    last target becomes −5 + 0.9 (−5) = −9.5: the lump counted twice, whose fixed point is −5 / (1 − γ).
    """
    rewards = torch.tensor([[-0.1], [-0.1], [-5.0]])
    values = torch.tensor([[-4.0], [-4.5], [-5.0]])
    dones = torch.tensor([[False], [False], [True]])
    for flagged, expected in (
        (False, [-4.24, -4.6, -5.0]),
        (True, [-0.1 + 0.9 * (-0.1 + 0.9 * -9.5), -0.1 + 0.9 * -9.5, -9.5]),
    ):
        storage = RolloutStorage(3, 1, 1, 1, "cpu")
        for t in range(3):
            timeout = torch.tensor([flagged and t == 2])
            storage.add_transition(
                torch.zeros(1, 1),
                torch.zeros(1, 1),
                bootstrap_timeouts(rewards[t], values[t], timeout, 0.9),
                dones[t],
                values[t],
                torch.zeros(1),
                torch.zeros(1, 1),
                torch.ones(1, 1),
            )
        storage.compute_returns(torch.tensor([-7.0]), 0.9, 1.0)
        torch.testing.assert_close(storage.returns[:, 0], torch.tensor(expected), rtol=0, atol=1e-5)


def test_configs_saved_before_the_options_read_as_they_were():
    old = TrainConfig().to_dict()
    for section, key in (
        ("policy", "value_normalization"),
        ("ppo", "bounds_loss_coef"),
        ("ppo", "lr_update"),
    ):
        del old[section][key]
    cfg = TrainConfig.from_dict(old)
    assert cfg.policy.value_normalization is False
    assert cfg.ppo.bounds_loss_coef == 0.0 and cfg.ppo.lr_update == "mini_batch"
    with pytest.raises(ValueError, match="lr_update='often' is not one of"):
        PPOConfig(lr_update="often")
    with pytest.raises(ValueError, match="bounds_loss_coef=-1"):
        PPOConfig(bounds_loss_coef=-1.0)


def _ppo(
    num_envs: int,
    num_steps: int,
    value_normalization: bool = False,
    lr_update: str = "epoch",
    gamma: float = 0.99,
) -> PPO:
    torch.manual_seed(0)
    policy = ActorCritic(3, 2, PolicyConfig(hidden_dims=(8,), value_normalization=value_normalization))
    cfg = PPOConfig(
        num_steps_per_env=num_steps,
        num_learning_epochs=3,
        mini_batch_size=num_envs * num_steps // 2,
        learning_rate=1e-4,
        desired_kl=1.0,
        lr_update=lr_update,
        gamma=gamma,
    )
    return PPO(policy, dataclasses.replace(cfg), num_envs, "cpu")


def _fill(storage: RolloutStorage, rewards: torch.Tensor, values: torch.Tensor) -> None:
    T, N = rewards.shape
    for t in range(T):
        storage.add_transition(
            torch.randn(N, 3),
            torch.randn(N, 2),
            rewards[t],
            torch.zeros(N),
            values[t],
            torch.full((N,), -2.0),
            torch.zeros(N, 2),
            torch.ones(N, 2),
        )
