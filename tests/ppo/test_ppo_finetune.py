"""PPO from a distilled student (``OnPolicyRunner.init_from``) on the toy env: the loaded network
by hand, the noise σ, a fresh optimiser, the refusals, and an exact resume after the start."""

from __future__ import annotations

import math

import pytest
import torch
from ppo_toy import PointMassEnv
from test_distill import linear_teacher

from warpfall.ppo import (
    CheckpointError,
    DistillConfig,
    DistillRunner,
    OnPolicyRunner,
    PolicyConfig,
    PPOConfig,
    RunnerConfig,
    TrainConfig,
    load_policy,
    read_checkpoint,
)

COMPARED = ("Loss/value", "Loss/surrogate", "Policy/kl", "Policy/lr", "Policy/mean_std", "Train/mean_reward")


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny networks: one thread is faster, and much faster on a shared 2-core machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def config(hidden=(32, 32), seed=7) -> TrainConfig:
    return TrainConfig(
        policy=PolicyConfig(hidden_dims=hidden),
        ppo=PPOConfig(mini_batch_size=96),  # 16 envs * 24 steps = 384 samples -> 4 mini-batches
        runner=RunnerConfig(seed=seed, save_interval=1000),
    )


@pytest.fixture(scope="module")
def student(tmp_path_factory):
    """The last checkpoint of a 3-iteration DAgger run on the linear teacher."""
    run_dir = tmp_path_factory.mktemp("student")
    runner = DistillRunner(
        PointMassEnv(num_envs=16, episode_length=30, seed=3),
        linear_teacher,
        config(seed=5),
        DistillConfig(beta_iterations=2, buffer_rollouts=2),
        run_dir=run_dir,
    )
    runner.learn(3)
    runner.close()
    return run_dir / "model_2.pt"


def finetune_runner(run_dir, student, noise_std=0.5):
    runner = OnPolicyRunner(PointMassEnv(num_envs=16, episode_length=30, seed=4), config(), run_dir=run_dir)
    runner.init_from(read_checkpoint(student)["model_state_dict"], noise_std)
    return runner


def test_the_student_sigma_was_never_trained(student):
    """DAgger's Adam holds the actor and the critic only: σ is still PolicyConfig's initial 1.0."""
    state = read_checkpoint(student)["model_state_dict"]
    assert torch.equal(state["log_std"], torch.zeros(2))
    assert int(state["obs_normalizer.count"]) == 3 * 24 * 16  # the normaliser did learn


def test_init_from_gives_the_student_with_the_set_noise(student, tmp_path):
    state = read_checkpoint(student)["model_state_dict"]
    runner = finetune_runner(tmp_path, student, noise_std=0.4)
    policy = runner.policy
    obs = PointMassEnv(num_envs=64, seed=11).reset().clone()
    with torch.no_grad():
        # normaliser by hand: (o - μ) / (sqrt(var) + 1e-2)
        normalized = (obs - state["obs_normalizer.mean"]) / (state["obs_normalizer.var"].sqrt() + 1e-2)
        assert torch.allclose(policy.obs_normalizer.normalize(obs), normalized)
        for name in ("mean", "var", "count"):
            assert torch.equal(getattr(policy.obs_normalizer, name), state[f"obs_normalizer.{name}"])
        # actor mean: the student's, as the evaluation's reader of its checkpoint computes it
        assert torch.equal(policy.deterministic()(obs), load_policy(student)(obs))
        # critic in reward units by hand: V = c(o_n) (sqrt(var_v) + 1e-2) + μ_v
        hidden = normalized
        for i in (0, 2):
            hidden = torch.nn.functional.elu(
                hidden @ state[f"critic.{i}.weight"].T + state[f"critic.{i}.bias"]
            )
        raw = (hidden @ state["critic.4.weight"].T + state["critic.4.bias"]).squeeze(-1)
        sd_v = state["value_normalizer.var"].sqrt() + 1e-2
        value = raw * sd_v + state["value_normalizer.mean"]
        assert torch.allclose(policy.evaluate(normalized), value, atol=1e-5)
    assert torch.allclose(policy.std, torch.full((2,), 0.4))
    # a fresh optimiser: no Adam moments, the initial learning rate, iteration 0
    assert runner.alg.optimizer.state_dict()["state"] == {} and runner.iteration == 0
    assert runner.alg.learning_rate == PPOConfig().learning_rate
    assert all(
        p is q
        for p, q in zip(runner.alg.optimizer.param_groups[0]["params"], policy.parameters(), strict=True)
    )
    record = runner.learn(1)[0]  # PPO acts with σ = 0.4 and updates the loaded weights in place
    runner.close()
    assert abs(record["Policy/mean_std"] - 0.4) < 0.05
    assert not torch.equal(policy.actor[0].weight, state["actor.0.weight"])


def test_init_from_refusals(student, tmp_path):
    state = read_checkpoint(student)["model_state_dict"]
    runner = OnPolicyRunner(PointMassEnv(num_envs=16), config(), run_dir=tmp_path / "a")
    for sigma in (0.0, -0.5, math.nan, 1.5):  # 1.5: above PolicyConfig.max_noise_std = 1
        with pytest.raises(ValueError, match="noise_std"):
            runner.init_from(state, sigma)
    other = OnPolicyRunner(PointMassEnv(num_envs=16), config(hidden=(16,)), run_dir=tmp_path / "b")
    with pytest.raises(CheckpointError, match="do not fit this network"):
        other.init_from(state, 0.5)
    runner.learn(1)
    runner.close()
    with pytest.raises(RuntimeError, match="at iteration 1"):
        runner.init_from(state, 0.5)


def test_a_finetune_resumes_exactly(student, tmp_path):
    """From its first checkpoint on a fine-tune is a PPO run: 3 + 1 iterations with a resume
    (no init_from) give the 4-iteration run bit for bit."""
    whole = finetune_runner(tmp_path / "a", student)
    expected = whole.learn(4)[3]
    whole.close()
    first = finetune_runner(tmp_path / "b", student)
    first.learn(3)
    first.close()
    resumed = OnPolicyRunner(
        PointMassEnv(num_envs=16, episode_length=30, seed=4), config(), run_dir=tmp_path / "b"
    )
    assert resumed.resume() == tmp_path / "b" / "model_2.pt" and resumed.iteration == 3
    got = resumed.learn(1)[0]
    resumed.close()
    for key in COMPARED:
        assert got[key] == expected[key], key
    for name, tensor in whole.policy.state_dict().items():
        assert torch.equal(tensor, resumed.policy.state_dict()[name]), name
