"""``RunnerConfig.graph_update`` (warpfall/ppo/graphed.py, issue 18): the update as replays of one
captured mini-batch step computes the default update.

On the CPU the same steps run uncaptured: bit-identical to the default path, which checks the
bookkeeping (indices, accumulated losses, the per-epoch schedule). On CUDA (the device machine:
``pytest tests/ppo/test_graphed_update.py``) the captured graph matches the default up to float
rounding, and checkpoints move between the two ways.
"""

from __future__ import annotations

import pytest
import torch
from ppo_toy import PointMassEnv

from warpfall.ppo import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
from warpfall.ppo.graphed import load_capturable_state_dict, portable_state_dict

CUDA = torch.cuda.is_available()


def toy_cfg(graph: bool, device: str = "cpu", **ppo) -> TrainConfig:
    return TrainConfig(
        policy=PolicyConfig(hidden_dims=(64, 64)),
        ppo=PPOConfig(mini_batch_size=32 * 24 // 4, **ppo),
        runner=RunnerConfig(seed=3, save_interval=1000, graph_update=graph, device=device),
    )


def train(tmp_path, graph: bool, iterations: int, device: str = "cpu"):
    runner = OnPolicyRunner(
        PointMassEnv(num_envs=32, seed=2, device=device),
        toy_cfg(graph, device),
        run_dir=tmp_path / f"{graph}_{device}",
        device=device,
    )
    return runner, runner.learn(iterations)


def test_uncaptured_steps_are_the_default_update_bit_for_bit(tmp_path):
    torch.set_num_threads(2)
    (a, ha), (b, hb) = train(tmp_path, False, 3), train(tmp_path, True, 3)
    assert a.alg.graphed is None and b.alg.graphed is not None and b.alg.graphed.graph is None
    for name, value in a.policy.state_dict().items():
        assert torch.equal(b.policy.state_dict()[name], value), name
    for key in ("Loss/value", "Loss/surrogate", "Policy/kl", "Policy/lr", "Policy/lr_mean"):
        assert [h[key] for h in hb] == [h[key] for h in ha], key
    # the learning rate moved (the per-epoch schedule was exercised), identically
    assert len({h["Policy/lr"] for h in ha}) > 1
    a.close(), b.close()


def test_refuses_what_a_captured_step_cannot_do():
    with pytest.raises(ValueError, match="lr_update='mini_batch'"):
        OnPolicyRunner(PointMassEnv(num_envs=32), toy_cfg(True, lr_update="mini_batch"), run_dir="unused")


def test_state_dicts_move_between_capturable_and_default_adam():
    torch.manual_seed(0)
    params = [torch.nn.Parameter(torch.randn(3, 2))]
    default = torch.optim.Adam(params, lr=1e-3)
    params[0].grad = torch.randn(3, 2)
    default.step()
    default.param_groups[0]["lr"] = 2.5e-4
    saved = default.state_dict()
    # a capturable Adam (as graph_update builds it on CUDA) keeps its learning-rate tensor
    lr = torch.tensor(1e-3)
    capturable = torch.optim.Adam([torch.nn.Parameter(torch.zeros(3, 2))], lr=lr, capturable=True)
    load_capturable_state_dict(capturable, saved)
    group = capturable.param_groups[0]
    assert group["lr"] is lr and lr.item() == pytest.approx(2.5e-4) and group["capturable"] is True
    state = next(iter(capturable.state.values()))
    assert state["step"].item() == 1.0 and torch.equal(state["exp_avg"], default.state[params[0]]["exp_avg"])
    # and writes what the default writes
    out = portable_state_dict(capturable)
    written = out["param_groups"][0]
    assert written["lr"] == pytest.approx(2.5e-4) and written["capturable"] is False
    assert written.keys() == saved["param_groups"][0].keys()
    assert out["state"][0]["step"].device.type == "cpu" and out["state"][0]["step"].dtype == torch.float32
    assert isinstance(group["lr"], torch.Tensor)  # portable_state_dict changed nothing in place
    assert portable_state_dict(default) == default.state_dict()  # nothing to convert


@pytest.mark.skipif(not CUDA, reason="CUDA graphs need a GPU")
def test_captured_update_matches_the_default_to_rounding(tmp_path):
    (a, ha), (b, hb) = train(tmp_path, False, 3, "cuda"), train(tmp_path, True, 3, "cuda")
    assert b.alg.graphed.graph is not None
    for name, value in a.policy.state_dict().items():
        torch.testing.assert_close(b.policy.state_dict()[name], value, rtol=1e-4, atol=1e-5, msg=name)
    for key in ("Loss/value", "Policy/kl", "Policy/lr"):
        assert [h[key] for h in hb] == pytest.approx([h[key] for h in ha], rel=1e-3), key
    # a checkpoint of either way resumes in the other, and the graph is captured again after a load
    a.load(b.save())
    a.learn(1)
    b.load(a.save())
    assert b.alg.graphed.graph is None
    assert b.alg.optimizer.param_groups[0]["lr"].item() == pytest.approx(a.alg.learning_rate)
    for name, value in a.policy.state_dict().items():
        assert torch.equal(b.policy.state_dict()[name], value), name
    b.learn(1)
    assert b.alg.graphed.graph is not None and torch.isfinite(b.policy.log_std).all()
    a.close(), b.close()
