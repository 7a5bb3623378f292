"""Free fall and the methods as blocks of one simulation (:mod:`warpfall.study.protocol.passes`): the same
results as one pass each, bit for bit on the CPU.

The equality is exact, not to float rounding: a method acts on exactly the batches it acts on alone
(:func:`~warpfall.study.protocol.passes.joint_layout`'s chunks), so its actor's forward pass rounds the same
way, and a CPU world does not depend on its neighbours. It does depend on the world count below 4
(the solver's note in :mod:`warpfall.study.protocol.passes`), so every pass here has at least 4 worlds.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from warpfall import paths
from warpfall.ppo import DeterministicPolicy
from warpfall.ppo.model import mlp
from warpfall.sim.config import NUM_BASE_OBS, EnvConfig
from warpfall.sim.scenarios import pose_grid
from warpfall.study.clustering import load_clustering
from warpfall.study.evaluation.run import evaluate_methods, load_method
from warpfall.study.protocol.methods import Method
from warpfall.study.protocol.passes import joint_layout, share_envs

GRID = pose_grid()


def assert_same_evaluation(a: dict, b: dict) -> None:
    """Two :func:`evaluate_methods` results hold the same numbers, in the same layout."""
    assert list(a) == list(b) and list(a["methods"]) == list(b["methods"])
    assert a["faults"] == b["faults"]
    np.testing.assert_array_equal(a["pose_ids"], b["pose_ids"])
    np.testing.assert_array_equal(a["free_fall"], b["free_fall"])
    pairs = [(a["free_episodes"], b["free_episodes"])]
    for name, ra in a["methods"].items():
        rb = b["methods"][name]
        assert list(ra) == list(rb) and ra["sources"] == rb["sources"]
        np.testing.assert_array_equal(ra["pose_mcf"], rb["pose_mcf"])
        assert ra["comparison"].summary() == rb["comparison"].summary()
        np.testing.assert_array_equal(ra["comparison"].delta, rb["comparison"].delta)
        pairs.append((ra["episodes"], rb["episodes"]))
    for ea, eb in pairs:
        assert list(ea) == list(eb)
        for key in ea:
            assert ea[key].dtype == eb[key].dtype, key
            np.testing.assert_array_equal(ea[key], eb[key], err_msg=key)


def test_layout_packs_passes_into_as_few_even_batches_as_fit():
    assert joint_layout(1250, 7, 12500) == (1250, 7)  # the robustness table: one batch of 8750
    assert joint_layout(12500, 5, 12500) == (12500, 1)  # a full pass fills a batch: as before
    assert joint_layout(3000, 5, 12500) == (3000, 3)  # 5 chunks, 4 fit: 3 + 2, not 4 + 1
    assert joint_layout(15000, 2, 12500) == (12500, 1)  # passes of 2 chunks: one chunk a batch
    assert joint_layout(4, 5, 12) == (4, 3)
    with pytest.raises(ValueError, match="positive"):
        joint_layout(0, 2, 64)


def test_methods_share_an_env_unless_their_one_hots_differ():
    grid4 = (GRID.values, np.arange(625) % 4)
    other4 = (GRID.values, np.arange(625) % 3)
    grid2 = (GRID.values, np.arange(625) % 2)
    assert share_envs([]) == [(0, None, [])]
    assert share_envs([(0, None), (0, None)]) == [(0, None, [0, 1])]
    groups = share_envs([(0, None), (4, grid4), (2, grid2), (0, None), (4, grid4), (4, other4)])
    assert [(k, members) for k, _, members in groups] == [(4, [0, 1, 3, 4]), (2, [2]), (4, [5])]
    assert groups[0][1] is grid4 and groups[2][1] is other4


def test_joint_evaluation_equals_one_pass_each_on_the_committed_policies():
    """The multi-policy (routed per world), the single policy with its one-hot cluster id, the one
    without and the curriculum, 2 poses x 2 episodes: 5 passes of 4 worlds, one by one or as
    3 + 2 chunks (and one idle) of two batches of one env."""
    clustering = load_clustering(paths.RESULTS / "clusters.json")
    rels = ["multi", "single_cluster_info.pt", "single.pt", "curriculum.pt"]
    methods = [load_method(rel, paths.POLICIES / rel, "cpu", clustering) for rel in rels]
    assert methods[0].route is not None and methods[1].num_clusters > 0
    ids, episodes, batch_worlds = np.array([10, 135]), 2, 12
    cfg = EnvConfig(seed=2, episode_length_s=1.2)  # past the impacts: the bookkeeping, not the rest
    assert joint_layout(len(ids) * episodes, 1 + len(methods), batch_worlds) == (4, 3)
    runs = [
        evaluate_methods(methods, GRID, ids, episodes, cfg, "cpu", clustering, batch_worlds, False, joint=j)
        for j in (False, True)
    ]
    assert_same_evaluation(*runs)
    np.testing.assert_array_equal(runs[1]["free_episodes"]["pose_id"], [10, 10, 135, 135])


def random_actor(num_obs: int, seed: int) -> DeterministicPolicy:
    """A tiny actor with random weights, whose actions depend on every observation column."""
    torch.manual_seed(seed)
    actor = mlp(num_obs, (8,), 14, "elu")
    with torch.no_grad():
        for m in actor:
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=1.0)
    return DeterministicPolicy(nn.Identity(), actor)


def test_one_hots_of_two_sizes_run_in_two_envs_with_the_same_results(clustering_file):
    """Tiny actors reading a one-hot of k = 2 and of k = 4 (the fixture's clustering) and one
    without: free fall, k = 0 and k = 2 share one env, k = 4 gets its own; each actor sees its own
    columns, the cluster of its pose, and acts as in its own pass."""
    clustering = load_clustering(clustering_file)
    ids = np.array([260, 400])
    cfg = EnvConfig(seed=1, episode_length_s=1.2)  # past the impact (~0.85 s): a shorter test
    seen: dict[str, set] = {}

    def method(name: str, k: int) -> Method:
        actor = random_actor(NUM_BASE_OBS + k, seed=k)

        def act(obs: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
            assert obs.shape[1] == NUM_BASE_OBS + k and obs.is_contiguous()
            if k:
                label = clustering.result(k).labels[pose.numpy()]
                np.testing.assert_array_equal(obs[:, NUM_BASE_OBS:].argmax(1).numpy(), label)
                assert (obs[:, NUM_BASE_OBS:].sum(1) == 1).all()
            seen.setdefault(name, set()).add(len(obs))
            return actor(obs)

        return Method(name, act, num_clusters=k)

    methods = [method("k2", 2), method("plain", 0), method("k4", 4)]
    assert [(k, m) for k, _, m in share_envs([(m.num_clusters, None) for m in methods])] == [
        (2, [0, 1]),
        (4, [2]),
    ]
    runs = [
        evaluate_methods(methods, GRID, ids, 2, cfg, "cpu", clustering, 16, False, joint=j)
        for j in (False, True)
    ]
    assert_same_evaluation(*runs)
    assert seen == {"k2": {4}, "plain": {4}, "k4": {4}}  # every batch of a method: its 4 worlds
