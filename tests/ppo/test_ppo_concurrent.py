"""Concurrent members (warpfall.ppo.concurrent) on the toy point-mass task, CPU.

K learners in one env of K x N worlds must behave as K trainings of their own: one member alone
reproduces OnPolicyRunner, each member starts from its own seed's weights, uses only its block's
samples, and every member learns the task as a lone training does (tests/ppo/test_ppo_learns.py).
"""

import math

import pytest
import torch
from ppo_toy import PointMassEnv
from torch import nn

from warpfall.ppo import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
from warpfall.ppo.batched import StackedMLP
from warpfall.ppo.concurrent import ConcurrentRunner, MemberBlock
from warpfall.ppo.model import mlp


def toy_cfg(seed: int, envs: int = 64) -> TrainConfig:
    return TrainConfig(
        policy=PolicyConfig(hidden_dims=(64, 64)),
        ppo=PPOConfig(mini_batch_size=envs * 24 // 4),
        runner=RunnerConfig(seed=seed, save_interval=1000),
    )


def test_stacked_mlp_equals_its_networks():
    torch.manual_seed(0)
    nets = [mlp(6, (32, 16), 3, "elu") for _ in range(4)]
    x = torch.randn(4, 10, 6)
    ref = torch.stack([net(x[m]) for m, net in enumerate(nets)])
    torch.testing.assert_close(StackedMLP(nets)(x), ref, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="one architecture"):
        StackedMLP([mlp(6, (32, 16), 3, "elu"), mlp(6, (32, 8), 3, "elu")])
    with pytest.raises(ValueError, match="one activation"):
        StackedMLP([mlp(6, (32,), 3, "elu"), mlp(6, (32,), 3, "tanh")])


def test_one_member_reproduces_the_lone_runner(tmp_path):
    """K = 1: the same seed, env and update rule give the weights of OnPolicyRunner (to rounding:
    baddbmm instead of addmm)."""
    torch.set_num_threads(2)
    lone = OnPolicyRunner(PointMassEnv(num_envs=32, seed=4), toy_cfg(7, 32), run_dir=tmp_path / "lone")
    lone.learn(3)
    lone.close()
    conc = ConcurrentRunner(PointMassEnv(num_envs=32, seed=4), [toy_cfg(7, 32)], [tmp_path / "conc"])
    conc.learn(3)
    conc.close()
    a, b = lone.policy.state_dict(), conc.members[0].policy.state_dict()
    for name in a:
        torch.testing.assert_close(b[name], a[name], rtol=1e-4, atol=1e-5, msg=name)
    assert (tmp_path / "conc" / "model_2.pt").is_file()


def test_members_start_from_their_own_seeds_and_use_their_own_block(tmp_path):
    cfgs = [toy_cfg(s, 16) for s in (3, 5, 8)]
    conc = ConcurrentRunner(PointMassEnv(num_envs=48, seed=1), cfgs, [tmp_path / f"m{k}" for k in range(3)])
    for cfg, member in zip(cfgs, conc.members, strict=True):
        alone = OnPolicyRunner(PointMassEnv(num_envs=16, seed=1), cfg, run_dir=tmp_path / "x")
        for (name, p), q in zip(member.policy.named_parameters(), alone.policy.parameters(), strict=True):
            torch.testing.assert_close(p, q, rtol=0, atol=0, msg=name)
    with torch.inference_mode():
        obs = conc.env.reset().clone()
    conc._obs = None
    # one iteration: member k's first stored observations are its block's rows, normalised by it
    env = conc.env
    env.reset = lambda: obs  # the same start as above
    seen = []
    for m in conc.members:
        orig = m.alg.update

        def update(m=m, orig=orig):
            seen.append(m.alg.storage.obs[0].clone())
            return orig()

        m.alg.update = update
    conc.learn(1)
    for k, m in enumerate(conc.members):
        block = obs[16 * k : 16 * (k + 1)]
        norm = m.policy.obs_normalizer
        assert m.env.rows == slice(16 * k, 16 * (k + 1))
        assert int(norm.count) == 16 * 25  # reset + 24 steps of its own 16 worlds
        # its first stored observation is its own block, normalised with the statistics of that
        # block alone (the first fold into empty statistics: the block's mean and variance)
        mean, var = block.double().mean(0), block.double().var(0, unbiased=False)
        expected = ((block.double() - mean) / (var.sqrt() + norm.eps)).float()
        torch.testing.assert_close(seen[k], expected, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="equal member blocks"):
        MemberBlock(PointMassEnv(num_envs=10), 0, 3)


def test_every_member_learns_the_task(tmp_path):
    """Three members, 64 worlds each, 40 iterations: each reaches what a lone run reaches."""
    torch.set_num_threads(2)
    conc = ConcurrentRunner(
        PointMassEnv(num_envs=3 * 64, seed=0),
        [toy_cfg(s) for s in (0, 1, 2)],
        [tmp_path / f"m{k}" for k in range(3)],
    )
    histories = conc.learn(40)
    conc.close()
    for history in histories:
        returns = [h.get("Train/mean_episode_return", math.nan) for h in history]
        final = sum(returns[-5:]) / 5
        assert final > -15.0, returns  # tests/ppo/test_ppo_learns.py's threshold for a lone run
        assert history[-1]["Perf/concurrent_collection_s"] > 0
    # different seeds, different policies
    w = [m.policy.actor[0].weight for m in conc.members]
    assert not torch.equal(w[0], w[1]) and not torch.equal(w[1], w[2])
    assert isinstance(conc.members[0].policy.actor, nn.Sequential)


class BlockEnv:
    """``K`` point-mass envs side by side as one env of ``K x N`` worlds, observations padded with
    ``pad`` zero columns (read only by a member that asks for them): lone envs glued together, as
    the baselines' simulation glues lone FallEnvs (tiled world keys)."""

    num_actions = PointMassEnv.num_actions

    def __init__(self, parts: list[PointMassEnv], pad: int) -> None:
        self.parts, self.pad = parts, pad
        self.num_envs = sum(p.num_envs for p in parts)
        self.num_obs = PointMassEnv.num_obs + pad
        self.device = parts[0].device

    def _cat(self, obs: list[torch.Tensor]) -> torch.Tensor:
        x = torch.cat(obs)
        return torch.cat([x, torch.zeros(x.shape[0], self.pad)], dim=1)

    def reset(self) -> torch.Tensor:
        return self._cat([p.reset() for p in self.parts])

    def step(self, actions: torch.Tensor):
        out, start = [], 0
        for p in self.parts:
            out.append(p.step(actions[start : start + p.num_envs]))
            start += p.num_envs
        info = {
            key: {name: torch.cat([o[4][key][name] for o in out]) for name in out[0][4][key]}
            for key in out[0][4]
            if isinstance(out[0][4][key], dict)
        }
        return (self._cat([o[0] for o in out]), *(torch.cat([o[i] for o in out]) for i in (1, 2, 3)), info)


def test_exact_members_equal_their_lone_trainings_bit_for_bit(tmp_path):
    """own_rng + own networks: three members of different seeds (one reading 2 more observation
    columns, zeros) compute exactly what each computes alone: weights, losses, RNG and optimiser
    state in the checkpoints."""
    seeds, n = (3, 5, 8), 16
    cfgs = [toy_cfg(s, n) for s in seeds]
    conc = ConcurrentRunner(
        BlockEnv([PointMassEnv(num_envs=n, seed=10 + s) for s in seeds], pad=2),
        cfgs,
        [tmp_path / f"m{k}" for k in range(3)],
        num_obs=[8, 6, 6],
        own_rng=True,
        stack_networks=False,
    )
    histories = conc.learn(2)
    conc.close()
    for k, (s, cfg) in enumerate(zip(seeds, cfgs, strict=True)):
        env = PointMassEnv(num_envs=n, seed=10 + s)
        if k == 0:  # the member with the padded observation: alone on a padded env
            env = BlockEnv([env], pad=2)
        lone = OnPolicyRunner(env, cfg, run_dir=tmp_path / f"lone{k}")
        history = lone.learn(2)
        lone.close()
        a, b = lone.policy.state_dict(), conc.members[k].policy.state_dict()
        for name in a:
            assert torch.equal(a[name], b[name]), (k, name)
        for key in ("Loss/value", "Loss/surrogate", "Policy/kl", "Policy/lr", "Train/mean_reward"):
            assert [h[key] for h in history] == [h[key] for h in histories[k]], (k, key)
        ca = torch.load(tmp_path / f"lone{k}" / "model_1.pt", weights_only=True)
        cb = torch.load(tmp_path / f"m{k}" / "model_1.pt", weights_only=True)
        assert torch.equal(ca["rng_state"]["torch"], cb["rng_state"]["torch"])
        assert cb["num_obs"] == (8 if k == 0 else 6)
        states = zip(
            ca["optimizer_state_dict"]["state"].values(),
            cb["optimizer_state_dict"]["state"].values(),
            strict=True,
        )
        assert all(torch.equal(sa[x], sb[x]) for sa, sb in states for x in sa)
    with pytest.raises(ValueError, match="num_obs=9 must be in 1..8"):
        MemberBlock(BlockEnv([PointMassEnv(num_envs=4)], pad=2), 0, 1, num_obs=9)
