"""Checkpoint / resume: exact continuation, interrupted runs, and clear errors for bad files."""

import os
import signal

import pytest
import torch
from ppo_toy import PointMassEnv

from warpfall.ppo import (
    CheckpointError,
    OnPolicyRunner,
    PolicyConfig,
    PPOConfig,
    RunnerConfig,
    TrainConfig,
    find_latest_checkpoint,
    load_policy,
)

COMPARED = ("Loss/value", "Loss/surrogate", "Loss/entropy", "Policy/kl", "Policy/lr", "Train/mean_reward")


def make_runner(run_dir, save_interval=1000, extra_log=None):
    cfg = TrainConfig(
        policy=PolicyConfig(hidden_dims=(32, 32)),
        ppo=PPOConfig(mini_batch_size=96),  # 16 envs * 24 steps = 384 samples -> 4 mini-batches
        runner=RunnerConfig(seed=7, save_interval=save_interval),
    )
    env = PointMassEnv(num_envs=16, episode_length=30, seed=3)
    return OnPolicyRunner(env, cfg, run_dir=run_dir, extra_log=extra_log)


def test_resume_continues_exactly(tmp_path):
    uninterrupted = make_runner(tmp_path / "a")
    expected = uninterrupted.learn(4)[3]
    uninterrupted.close()

    first = make_runner(tmp_path / "b")
    first.learn(3)
    first.close()
    (tmp_path / "b" / ".model_9.pt.xyz.tmp").write_bytes(b"half-written")  # ignored by resume
    resumed = make_runner(tmp_path / "b")
    assert resumed.resume() == tmp_path / "b" / "model_2.pt"
    assert resumed.iteration == 3
    got = resumed.learn(1)[0]
    resumed.close()

    assert got["iteration"] == 3.0
    for key in COMPARED:
        assert got[key] == expected[key], key  # bit-identical on the CPU
    for name, tensor in uninterrupted.policy.state_dict().items():
        assert torch.equal(tensor, resumed.policy.state_dict()[name]), name


def test_sigint_writes_checkpoint_then_raises(tmp_path):
    def interrupt_at_1(runner, it, scalars):
        if it == 1:
            os.kill(os.getpid(), signal.SIGINT)
        return {"Custom/iteration_squared": float(it * it)}

    # the handler the process had (Python's default, or SIG_IGN in a shell's background job)
    before = signal.getsignal(signal.SIGINT)
    runner = make_runner(tmp_path, extra_log=interrupt_at_1)
    with pytest.raises(KeyboardInterrupt):
        runner.learn(10)
    runner.close()
    assert find_latest_checkpoint(tmp_path) == tmp_path / "model_1.pt"
    assert signal.getsignal(signal.SIGINT) is before  # learn() puts it back
    resumed = make_runner(tmp_path)
    resumed.resume()
    assert resumed.iteration == 2


def test_checkpoint_errors(tmp_path):
    runner = make_runner(tmp_path, save_interval=1)
    runner.learn(2)
    runner.close()
    good = tmp_path / "model_1.pt"
    data = good.read_bytes()

    truncated = tmp_path / "trunc" / "model_5.pt"
    truncated.parent.mkdir()
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="model_5.pt") as err:
        make_runner(truncated.parent).resume()
    assert "truncated or corrupt" in str(err.value)
    with pytest.raises(CheckpointError, match="model_5.pt"):
        load_policy(truncated)

    incomplete = tmp_path / "model_incomplete.pt"
    torch.save({"iteration": 1}, incomplete)
    with pytest.raises(CheckpointError, match="missing keys"):
        make_runner(tmp_path / "x").load(incomplete)

    with pytest.raises(CheckpointError, match="no model_"):
        make_runner(tmp_path / "empty").resume()

    class WiderEnv:  # same task sizes except one more observation
        num_envs, num_obs, num_actions, device = 16, 7, 2, torch.device("cpu")

    cfg = make_runner(tmp_path / "y").cfg
    with pytest.raises(CheckpointError) as err:
        OnPolicyRunner(WiderEnv(), cfg, run_dir=tmp_path / "z").load(good)
    message = str(err.value)
    assert "model_1.pt" in message and "num_obs=6" in message and "num_obs=7" in message
