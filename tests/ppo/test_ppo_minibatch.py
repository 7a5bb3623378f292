"""Mini-batch sampling and the mini-batch size check."""

import pytest
import torch

from warpfall.ppo.algorithm import PPO
from warpfall.ppo.config import PolicyConfig, PPOConfig
from warpfall.ppo.model import ActorCritic
from warpfall.ppo.storage import RolloutStorage


def test_every_sample_used_exactly_once_per_epoch():
    num_steps, num_envs, num_mini_batches, num_epochs = 4, 6, 3, 5
    storage = RolloutStorage(num_steps, num_envs, num_obs=1, num_actions=1, device="cpu")
    ids = torch.arange(num_steps * num_envs, dtype=torch.float32).view(num_steps, num_envs)
    for t in range(num_steps):
        storage.add_transition(
            ids[t, :, None], ids[t, :, None], ids[t], torch.zeros(num_envs), ids[t], ids[t],
            ids[t, :, None], torch.ones(num_envs, 1),
        )  # fmt: skip
    batches = [storage.gather(i) for i in storage.mini_batch_indices(num_mini_batches, num_epochs)]
    assert len(batches) == num_mini_batches * num_epochs
    for epoch in range(num_epochs):
        epoch_batches = batches[epoch * num_mini_batches : (epoch + 1) * num_mini_batches]
        assert all(b.obs.shape == (8, 1) for b in epoch_batches)
        seen = torch.cat([b.obs[:, 0] for b in epoch_batches])
        assert torch.equal(seen.sort().values, torch.arange(24, dtype=torch.float32))
        for b in epoch_batches:  # fields of a sample stay together
            assert torch.equal(b.obs[:, 0], b.values) and torch.equal(b.obs[:, 0], b.log_probs)
    first_epoch = torch.cat([b.obs[:, 0] for b in batches[:num_mini_batches]])
    second_epoch = torch.cat([b.obs[:, 0] for b in batches[num_mini_batches : 2 * num_mini_batches]])
    assert not torch.equal(first_epoch, second_epoch)  # reshuffled each epoch


def test_num_mini_batches_derived_from_sample_count():
    assert PPOConfig(mini_batch_size=384).num_mini_batches(num_envs=64) == 4  # 64 * 24 / 384


def test_non_dividing_mini_batch_size_is_refused():
    cfg = PPOConfig(mini_batch_size=1000)
    with pytest.raises(ValueError) as err:
        cfg.num_mini_batches(num_envs=64)
    message = str(err.value)
    for value in ("mini_batch_size=1000", "64", "24", "1536"):
        assert value in message
    with pytest.raises(ValueError, match="mini_batch_size=16384"):  # default size, too few envs
        PPO(ActorCritic(3, 2, PolicyConfig(hidden_dims=(8,))), PPOConfig(), num_envs=16, device="cpu")
