"""Speed options of the learning step (issue 18) change no result beyond float rounding, and a
checkpoint written before them still resumes (CPU)."""

from __future__ import annotations

import pytest
import torch
from ppo_toy import PointMassEnv

from warpfall import paths
from warpfall.ppo import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig, read_checkpoint

OLD_CHECKPOINT = paths.RESULTS / "ablation" / "gpu_h200" / "runs" / "default" / "single_j1" / "model_110.pt"


def toy_cfg(fused: bool) -> TrainConfig:
    return TrainConfig(
        policy=PolicyConfig(hidden_dims=(64, 64)),
        ppo=PPOConfig(mini_batch_size=32 * 24 // 4),
        runner=RunnerConfig(seed=3, save_interval=1000, fused_adam=fused),
    )


def test_fused_adam_trains_as_the_default_to_rounding(tmp_path):
    torch.set_num_threads(2)
    runs = []
    for fused in (False, True):
        runner = OnPolicyRunner(
            PointMassEnv(num_envs=32, seed=2), toy_cfg(fused), run_dir=tmp_path / str(fused)
        )
        assert runner.alg.optimizer.defaults["fused"] is (True if fused else None)
        runs.append((runner, runner.learn(3)))
        runner.close()
    (a, ha), (b, hb) = runs
    for name, value in a.policy.state_dict().items():
        torch.testing.assert_close(b.policy.state_dict()[name], value, rtol=1e-4, atol=1e-5, msg=name)
    for key in ("Loss/value", "Policy/kl", "Policy/lr"):
        assert [h[key] for h in hb] == pytest.approx([h[key] for h in ha], rel=1e-3), key
    # the same optimiser state layout: a checkpoint of one resumes in the other
    b.load(a.save())
    assert b.alg.optimizer.state_dict()["state"].keys() == a.alg.optimizer.state_dict()["state"].keys()


class SizedEnv:
    """Random observations of FallEnv's sizes (52, 14), zero rewards: enough to resume and update."""

    def __init__(self, num_envs: int, num_obs: int, num_actions: int) -> None:
        self.num_envs, self.num_obs, self.num_actions = num_envs, num_obs, num_actions
        self.device = torch.device("cpu")

    def reset(self) -> torch.Tensor:
        return torch.randn(self.num_envs, self.num_obs)

    def step(self, actions: torch.Tensor):
        zeros = torch.zeros(self.num_envs)
        return self.reset(), zeros, zeros.bool(), zeros.bool(), {}


@pytest.mark.skipif(not OLD_CHECKPOINT.is_file(), reason="the committed ablation checkpoint is absent")
@pytest.mark.parametrize("fused", [False, True])
def test_a_checkpoint_from_before_resumes(tmp_path, fused):
    """results/ablation/gpu_h200/.../model_110.pt (written before RunnerConfig.fused_adam existed)
    loads into today's runner, with either Adam, and trains on."""
    ckpt = read_checkpoint(OLD_CHECKPOINT)
    assert "fused_adam" not in ckpt["config"]["runner"]
    cfg = TrainConfig.from_dict(ckpt["config"])
    cfg.ppo.mini_batch_size, cfg.runner.fused_adam, cfg.runner.device = 96, fused, "cpu"
    runner = OnPolicyRunner(SizedEnv(16, ckpt["num_obs"], ckpt["num_actions"]), cfg, run_dir=tmp_path)
    runner.load(OLD_CHECKPOINT)
    assert runner.iteration == ckpt["iteration"] + 1 == 111
    before = {k: v.clone() for k, v in runner.policy.state_dict().items()}
    for k, v in ckpt["model_state_dict"].items():
        assert torch.equal(before[k], v), k
    runner.learn(1)
    runner.close()
    assert not torch.equal(runner.policy.actor[0].weight, before["actor.0.weight"])
    saved = read_checkpoint(runner.save())
    assert saved["iteration"] == 111 and saved["config"]["runner"]["fused_adam"] is fused
