"""The training collection reads nothing back from the device, and the scalars it used to read on
the way (the explained variance, |μ|, σ) are read once per iteration with the same values.

On a GPU every read of a device value (``.item()``, ``.tolist()``, ``float(t)``, ``if t:``) makes
the host wait for the GPU's queue. Here, on the CPU, those calls are made to fail inside the
collection; ``torch.normal``, which reads ``std.min()`` back twice per call inside C++, is made to
fail too (it is what ``Normal.sample`` calls).
"""

import contextlib

import pytest
import torch
from ppo_toy import PointMassEnv
from torch.distributions import Normal

from warpfall.ppo import PPO, ActorCritic, OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
from warpfall.ppo.concurrent import ConcurrentRunner
from warpfall.ppo.model import sample_gaussian
from warpfall.ppo.runner import EpisodeStats

READS = ("item", "tolist", "cpu", "numpy", "nonzero", "__bool__", "__float__", "__int__")


@contextlib.contextmanager
def no_host_reads(monkeypatch):
    """Within the block, a host read of a tensor or ``torch.normal`` raises."""

    def refuse(name):
        def call(*args, **kwargs):
            raise AssertionError(f"host read in the collection: {name}")

        return call

    with monkeypatch.context() as patch:
        for name in READS:
            patch.setattr(torch.Tensor, name, refuse(f"Tensor.{name}"))
        patch.setattr(torch, "normal", refuse("torch.normal"))
        yield


def toy_cfg(seed: int, envs: int) -> TrainConfig:
    return TrainConfig(
        policy=PolicyConfig(hidden_dims=(16, 16)),
        ppo=PPOConfig(num_steps_per_env=6, mini_batch_size=envs * 6 // 2, num_learning_epochs=2),
        runner=RunnerConfig(seed=seed, save_interval=1000),
    )


@pytest.mark.parametrize("envs", [3, 64])  # CPU: below 16 numbers and above, two fill paths
def test_sample_gaussian_is_torch_normal_bit_for_bit(envs):
    mean = torch.randn(envs, 2)
    std = torch.tensor([0.3, 1.7]).expand_as(mean)
    torch.manual_seed(11)
    expected, after = Normal(mean, std, validate_args=False).sample(), torch.rand(3)
    torch.manual_seed(11)
    got = sample_gaussian(mean, std)
    assert torch.equal(got, expected)
    assert torch.equal(torch.rand(3), after)  # the generator moved on as far


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_sample_gaussian_is_torch_normal_bit_for_bit_on_cuda():
    mean = torch.randn(4096, 14, device="cuda")
    std = torch.rand(14, device="cuda").add_(0.1).expand_as(mean)
    torch.manual_seed(5)
    expected = torch.normal(mean, std)
    torch.manual_seed(5)
    assert torch.equal(sample_gaussian(mean, std), expected)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_members_collection_makes_no_stream_sync_on_cuda(tmp_path):
    """What the CPU tests above stand for: no ``cudaStreamSynchronize`` in a collection."""
    from torch.profiler import ProfilerActivity, profile

    cfgs = [toy_cfg(s, 256) for s in (1, 2, 3)]
    for cfg in cfgs:
        cfg.runner.device = "cuda"
    runner = ConcurrentRunner(
        PointMassEnv(num_envs=768, seed=2, device="cuda"), cfgs, [tmp_path / f"m{k}" for k in range(3)]
    )
    runner.learn(1)
    runner.start_learning()
    torch.cuda.synchronize()
    with profile(activities=[ProfilerActivity.CPU, ProfilerActivity.CUDA]) as prof:
        runner.collect()
    runner.close()
    assert sum(e.count for e in prof.key_averages() if e.key == "cudaStreamSynchronize") == 0


def test_lone_collection_reads_nothing_back(monkeypatch, tmp_path):
    runner = OnPolicyRunner(PointMassEnv(num_envs=8, seed=2), toy_cfg(3, 8), run_dir=tmp_path)
    runner.start_learning()
    with no_host_reads(monkeypatch):
        runner.collect()  # 6 control steps and the GAE returns
    runner.update(0, collection_s=1.0)  # the reads happen here, once
    runner.close()


@pytest.mark.parametrize("exact", [False, True])
def test_members_collection_reads_nothing_back(monkeypatch, tmp_path, exact):
    runner = ConcurrentRunner(
        PointMassEnv(num_envs=24, seed=2),
        [toy_cfg(s, 8) for s in (1, 2, 3)],
        [tmp_path / f"m{k}" for k in range(3)],
        own_rng=exact,
        stack_networks=not exact,
    )
    runner.start_learning()
    with no_host_reads(monkeypatch):
        runner.collect()
    runner.update(0, collection_s=1.0)
    runner.close()


def test_update_reports_the_rollouts_explained_variance_and_mean_abs_mu_by_hand():
    # γ = λ = 0: returns = rewards R = [1, 3, 5, 7], stored values V = [1, 3, 4, 7]: R − V = [0, 0, 1, 0],
    # Var(R − V) = 1/4 (unbiased: (3 · 1/16 + 9/16) / 3), Var(R) = 20/3, EV = 1 − (1/4) / (20/3) = 1 − 3/80;
    # |μ| = 0.5 everywhere
    torch.manual_seed(0)
    policy = ActorCritic(3, 2, PolicyConfig(hidden_dims=(8,), value_normalization=False))
    cfg = PPOConfig(num_steps_per_env=2, num_learning_epochs=1, mini_batch_size=4, gamma=0.0, lam=0.0)
    ppo = PPO(policy, cfg, num_envs=2, device="cpu")
    assert ppo.explained_variance != ppo.explained_variance  # NaN before a rollout
    rewards, values = torch.tensor([[1.0, 3.0], [5.0, 7.0]]), torch.tensor([[1.0, 3.0], [4.0, 7.0]])
    with torch.inference_mode():  # the collection, as in the runner
        for t in range(2):
            ppo.storage.add_transition(
                torch.randn(2, 3),
                torch.randn(2, 2),
                rewards[t],
                torch.zeros(2),
                values[t],
                torch.zeros(2),
                torch.tensor([[0.5, -0.5], [-0.5, 0.5]]),
                torch.ones(2, 2),
            )
        ppo.compute_returns(torch.zeros(2, 3))
    assert ppo.explained_variance == pytest.approx(1.0 - 3.0 / 80.0)
    losses = ppo.update()
    assert losses["explained_variance"] == pytest.approx(1.0 - 3.0 / 80.0)
    assert losses["mean_abs_mu"] == 0.5


def test_episode_summary_reads_extra_scalars_with_the_statistics_by_hand():
    # two steps of 2 worlds: rewards [1, 2] then [3, 4]; world 0 ends at the second step with return
    # 1 + 3 = 4 and length 2; mean reward (1 + 2 + 3 + 4) / 4 = 2.5
    stats = EpisodeStats(2, torch.device("cpu"))
    stats.add(torch.tensor([1.0, 2.0]), torch.tensor([False, False]), {})
    stats.add(torch.tensor([3.0, 4.0]), torch.tensor([True, False]), {})
    out = stats.summary({"Policy/mean_std": torch.tensor(0.25)})
    assert list(out)[:3] == ["Policy/mean_std", "Train/mean_reward", "Faults/worlds_reset"]
    assert out["Policy/mean_std"] == 0.25
    assert out["Train/mean_reward"] == 2.5
    assert out["Train/mean_episode_return"] == 4.0
    assert out["Train/mean_episode_length"] == 2.0
    assert out == {"Policy/mean_std": 0.25, **stats.summary()}  # extra adds its names, changes nothing


def test_logged_mean_std_is_sigma(tmp_path):
    runner = OnPolicyRunner(PointMassEnv(num_envs=8, seed=2), toy_cfg(3, 8), run_dir=tmp_path)
    record = runner.learn(1)[0]
    runner.close()
    assert record["Policy/mean_std"] == runner.policy.std.mean().item()
    keys = list(record)
    assert keys.index("Policy/mean_std") < keys.index("Train/mean_reward")  # the order as before
