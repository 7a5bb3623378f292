"""Deterministic policy loading and export to TorchScript / ONNX; the observation normaliser."""

import numpy as np
import onnxruntime as ort
import pytest
import torch
from ppo_toy import PointMassEnv

from warpfall.ppo import (
    ActorCritic,
    CheckpointError,
    EmpiricalNormalization,
    OnPolicyRunner,
    PolicyConfig,
    PPOConfig,
    RunnerConfig,
    TrainConfig,
    export_checkpoint,
    load_policy,
)


def trained_checkpoint(tmp_path):
    cfg = TrainConfig(
        policy=PolicyConfig(hidden_dims=(32, 16)),
        ppo=PPOConfig(mini_batch_size=192),
        runner=RunnerConfig(seed=0, save_interval=1000),
    )
    runner = OnPolicyRunner(PointMassEnv(num_envs=16, seed=0), cfg, run_dir=tmp_path)
    runner.learn(2)
    runner.close()
    return runner, tmp_path / "model_1.pt"


def test_load_policy_is_normaliser_plus_mean(tmp_path):
    runner, path = trained_checkpoint(tmp_path)
    policy = load_policy(path)
    obs = torch.randn(9, 6) * 3.0
    runner.policy.eval()
    with torch.no_grad():
        expected = runner.policy.act_inference(runner.policy.obs_normalizer(obs))
        torch.testing.assert_close(policy(obs), expected, rtol=0, atol=0)
        torch.testing.assert_close(policy(obs), expected, rtol=0, atol=0)  # normaliser frozen


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
def test_torchscript_and_onnx_match_torch(tmp_path):
    _, path = trained_checkpoint(tmp_path)
    policy = load_policy(path)
    ts_path, onnx_path = export_checkpoint(path, tmp_path / "export")

    obs = torch.randn(37, 6, generator=torch.Generator().manual_seed(0)) * 2.0
    with torch.no_grad():
        expected = policy(obs)
    scripted = torch.jit.load(str(ts_path))
    torch.testing.assert_close(scripted(obs), expected, rtol=0, atol=1e-6)

    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    for batch in (obs, obs[:1]):  # dynamic batch axis
        (actions,) = session.run(None, {"obs": batch.numpy()})
        np.testing.assert_allclose(actions, policy(batch).detach().numpy(), rtol=0, atol=1e-5)


def test_empirical_normalization_matches_batch_statistics():
    norm = EmpiricalNormalization(3)
    batches = [torch.randn(n, 3, dtype=torch.float32) * 4.0 + 2.0 for n in (5, 17, 64)]
    for b in batches:
        norm(b)
    everything = torch.cat(batches).double()
    assert norm.count.item() == 86
    torch.testing.assert_close(norm.mean.double(), everything.mean(0), rtol=0, atol=1e-5)
    torch.testing.assert_close(norm.var.double(), everything.var(0, unbiased=False), rtol=1e-5, atol=1e-5)

    norm.eval()
    before = {k: v.clone() for k, v in norm.state_dict().items()}
    x = torch.randn(8, 3) * 100.0
    y = norm(x)
    assert all(torch.equal(before[k], v) for k, v in norm.state_dict().items())
    torch.testing.assert_close(y, (x - before["mean"]) / (before["var"].sqrt() + norm.eps))
    assert set(ActorCritic(3, 1, PolicyConfig(hidden_dims=(4,))).state_dict()) >= {
        "obs_normalizer.mean",
        "obs_normalizer.var",
        "obs_normalizer.count",
    }


def test_exported_files_passed_as_policies_say_which_file_to_pass(tmp_path):
    """evaluate.py --method with a run's policy.pt (TorchScript) or policy.onnx: not "corrupt", but
    which file to pass; random bytes: corrupt, without torch's advice to unpickle arbitrary code."""
    from warpfall.study.protocol.methods import load_actor, save_policy_file

    _, ckpt = trained_checkpoint(tmp_path)
    scripted, onnx = export_checkpoint(ckpt, tmp_path)
    for path, kind in ((scripted, "TorchScript"), (onnx, "ONNX")):
        with pytest.raises(CheckpointError, match=f"exported {kind} actor.*policy_file.pt"):
            load_actor(path)
    save_policy_file(ckpt, tmp_path / "policy_file.pt")
    with pytest.raises(CheckpointError, match=f"pass {tmp_path / 'policy_file.pt'}, the policy file"):
        load_actor(scripted)
    load_actor(tmp_path / "policy_file.pt")  # the file it names loads
    noise = tmp_path / "noise.pt"
    noise.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(CheckpointError, match="truncated or corrupt") as err:
        load_actor(noise)
    assert "weights_only" not in str(err.value)
