"""GAE and timeout bootstrapping against numbers worked out by hand."""

import pytest
import torch

from warpfall.ppo.storage import RolloutStorage, bootstrap_timeouts

GAMMA, LAM = 0.9, 0.8


def test_gae_with_termination_and_timeout():
    # 3 steps x 2 envs. Env 0 terminates at t=1 (no bootstrap across it); env 1 times out at t=2
    # (its reward gets + γ V(s_2), then the episode is cut like any done).
    rewards = torch.tensor([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]])
    values = torch.tensor([[0.5, 1.0], [1.0, 2.0], [1.5, 3.0]])
    dones = torch.tensor([[False, False], [True, False], [False, True]])
    timeouts = torch.tensor([[False, False], [False, False], [False, True]])
    last_values = torch.tensor([2.0, 4.0])

    storage = RolloutStorage(num_steps=3, num_envs=2, num_obs=1, num_actions=1, device="cpu")
    for t in range(3):
        storage.add_transition(
            obs=torch.zeros(2, 1),
            actions=torch.zeros(2, 1),
            rewards=bootstrap_timeouts(rewards[t], values[t], timeouts[t], GAMMA),
            dones=dones[t],
            values=values[t],
            log_probs=torch.zeros(2),
            mu=torch.zeros(2, 1),
            sigma=torch.ones(2, 1),
        )
    storage.compute_returns(last_values, GAMMA, LAM)

    # δ_t = r_t + γ V(s_{t+1})(1-d_t) − V(s_t);  A_t = δ_t + γλ(1-d_t) A_{t+1};  γλ = 0.72
    # env 0:
    #   t=2: δ = 3 + 0.9*2.0 - 1.5 = 3.3                       A = 3.3
    #   t=1: done, δ = 2 + 0 - 1.0 = 1.0                        A = 1.0 (A_2 not carried)
    #   t=0: δ = 1 + 0.9*1.0 - 0.5 = 1.4                        A = 1.4 + 0.72*1.0 = 2.12
    # env 1 (timeout at t=2: r_2 ← 1 + 0.9*V(s_2) = 1 + 0.9*3 = 3.7; last value 4.0 is not used):
    #   t=2: done, δ = 3.7 + 0 - 3.0 = 0.7                      A = 0.7
    #   t=1: δ = 1 + 0.9*3.0 - 2.0 = 1.7                        A = 1.7 + 0.72*0.7 = 2.204
    #   t=0: δ = 1 + 0.9*2.0 - 1.0 = 1.8                        A = 1.8 + 0.72*2.204 = 3.38688
    expected_adv = torch.tensor([[2.12, 3.38688], [1.0, 2.204], [3.3, 0.7]])
    expected_ret = expected_adv + values  # R_t = A_t + V(s_t)
    assert storage.rewards[2, 1].item() == pytest.approx(3.7)
    torch.testing.assert_close(storage.advantages, expected_adv, rtol=0, atol=1e-5)
    torch.testing.assert_close(storage.returns, expected_ret, rtol=0, atol=1e-5)
    torch.testing.assert_close(storage.returns[:, 0], torch.tensor([2.62, 2.0, 4.8]), rtol=0, atol=1e-5)
    torch.testing.assert_close(storage.returns[:, 1], torch.tensor([4.38688, 4.204, 3.7]), rtol=0, atol=1e-5)

    storage.normalize_advantages()
    assert storage.advantages.mean().item() == pytest.approx(0.0, abs=1e-6)
    assert storage.advantages.std().item() == pytest.approx(1.0, abs=1e-5)


def test_storage_copies_inputs():
    storage = RolloutStorage(num_steps=1, num_envs=2, num_obs=3, num_actions=1, device="cpu")
    obs = torch.ones(2, 3)
    storage.add_transition(
        obs, torch.zeros(2, 1), torch.zeros(2), torch.zeros(2), torch.zeros(2), torch.zeros(2),
        torch.zeros(2, 1), torch.ones(2, 1),
    )  # fmt: skip
    obs.fill_(7.0)  # the simulator overwrites its buffer on the next step
    assert torch.equal(storage.obs[0], torch.ones(2, 3))
    with pytest.raises(RuntimeError, match="full"):
        storage.add_transition(
            obs, torch.zeros(2, 1), torch.zeros(2), torch.zeros(2), torch.zeros(2), torch.zeros(2),
            torch.zeros(2, 1), torch.ones(2, 1),
        )  # fmt: skip
