"""End-to-end: PPO learns the toy point-mass task on a CPU."""

import math

import torch
from ppo_toy import PointMassEnv

from warpfall.ppo import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig

# Measured with this seed (torch 2.13 CPU, σ bounded by 1.0), mean return of the episodes that ended
# in the iteration (a std-1 Gaussian, i.e. nearly random, policy scores about -60; the few episodes
# that end within the first iterations are the lucky short ones, so single early values scatter):
#   iteration:   1      2      5     10     15     20     25     30     35     39
#   return:    -20.1  -63.8  -84.9  -42.6  -21.8  -23.2  -15.0  -12.9  -12.7   -9.0
# Iterations 1-10 average -45.0, the last five -10.3. The run takes about 2 s on 2 idle cores.
NUM_ITERATIONS = 40
RANDOM_POLICY_MAX = -35.0
THRESHOLD = -15.0


def test_ppo_learns_point_mass(tmp_path):
    torch.set_num_threads(2)
    cfg = TrainConfig(
        policy=PolicyConfig(hidden_dims=(64, 64)),
        ppo=PPOConfig(mini_batch_size=384),  # 64 envs * 24 steps = 1536 samples -> 4 mini-batches
        runner=RunnerConfig(seed=0, save_interval=1000),
    )
    runner = OnPolicyRunner(PointMassEnv(num_envs=64, seed=0), cfg, run_dir=tmp_path)
    history = runner.learn(NUM_ITERATIONS)
    runner.close()

    returns = [h.get("Train/mean_episode_return", math.nan) for h in history]
    print("returns per iteration:", [round(r, 1) for r in returns])
    early = [r for r in returns[:11] if not math.isnan(r)]
    baseline = sum(early) / len(early)  # the first ten iterations: a still nearly random policy
    final = sum(returns[-5:]) / 5
    assert baseline < RANDOM_POLICY_MAX, baseline
    assert final > THRESHOLD, (baseline, final)
    assert history[-1]["Episode/reached"] > 0.9
    assert (tmp_path / f"model_{NUM_ITERATIONS - 1}.pt").is_file()
