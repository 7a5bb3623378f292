"""K independent PPO learners trained together in one simulation of K x N worlds.

The members of a multi-policy set are independent trainings that differ only in their initial poses
(and so are §IV-D's two single policies, ``train.py --motivating``).
One simulation of ``K * N`` worlds keeps the GPU busier than K simulations of ``N`` worlds run one
after the other, and the K policies act through one batched forward pass per step.

Layout: member ``k`` owns the worlds ``k*N .. (k+1)*N - 1`` (a block). Each member is an ordinary
:class:`~warpfall.ppo.runner.OnPolicyRunner` over a :class:`MemberBlock` (its share of the env: sizes
only), so it keeps its own networks, observation normaliser, optimiser, adaptive learning rate,
rollout storage, episode statistics, TensorBoard events and checkpoints, all exactly as in a
training of its own. What is shared is the stepping:

1. per step, the actors and critics of all members run as one :class:`~warpfall.ppo.batched.StackedMLP`
   pass on the ``(K, N, num_obs)`` observations; each member samples its actions from its own
   Gaussian (:meth:`~warpfall.ppo.algorithm.PPO.act_from`);
2. one ``env.step`` advances all ``K * N`` worlds;
3. each member stores its block's rewards, dones and timeouts and normalises its block's
   observations with its own statistics;
4. after the rollout, each member computes its GAE returns and runs its own PPO update on its own
   ``N x num_steps`` samples.

Equivalence with one-by-one training: every member sees the same number of samples per iteration
from the same pose distribution, starts from the same initial weights (its runner is seeded with its
own seed before its networks are built) and follows the same update rule, so its curve matches a
member trained alone in distribution. By default the random streams differ (the action noise of all
members comes from one generator, the env's pose noise from the block's world keys), so the runs are
not bit-identical.

Exact mode (``own_rng=True, stack_networks=False``, the three baselines of ``train.py
--baselines``): each member draws its action noise and mini-batch permutations from its own torch
RNG state (swapped in around its draws, :func:`~warpfall.ppo.seeding.set_torch_rng`), and acts
through its own networks (``addmm``, not ``baddbmm``, which rounds differently). With an env whose
blocks draw the episodes of a lone env (the same seed, world keys tiled per block) each member then
computes what it computes alone, bit for bit where the physics of a world does not depend on the
others (the CPU; tests/study/test_baselines.py).

Observation sizes may differ (``num_obs``): member ``k`` reads the first ``num_obs[k]`` columns of
its block (e.g. a one-hot cluster id appended last is read by the member that uses it only). With
``stack_networks`` the members are stacked per observation size.

Logged per member: ``Perf/collection_s`` is the shared collection time divided by K (the member's
share), ``Perf/learning_s`` its own update. ``Perf/concurrent_collection_s`` is the whole
collection.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from warpfall.ppo.batched import StackedMLP
from warpfall.ppo.checkpoint import CheckpointError
from warpfall.ppo.config import TrainConfig
from warpfall.ppo.loop import IterationLoop
from warpfall.ppo.runner import ExtraLog, OnPolicyRunner
from warpfall.ppo.seeding import get_torch_rng, set_torch_rng
from warpfall.ppo.vecenv import VecEnv


class MemberBlock:
    """Member ``k``'s view of a ``K x N``-world env: its sizes (a :class:`VecEnv` without stepping).

    The :class:`ConcurrentRunner` steps the shared env; a member's runner only needs the sizes to
    build its networks and storage, and the device. ``num_obs``: the member reads the first
    ``num_obs`` columns of the env's observation (default: all).
    """

    def __init__(self, env: VecEnv, index: int, num_members: int, num_obs: int | None = None) -> None:
        if env.num_envs % num_members:
            raise ValueError(f"{env.num_envs} worlds do not split into {num_members} equal member blocks")
        self.num_envs = env.num_envs // num_members
        self.num_obs = env.num_obs if num_obs is None else int(num_obs)
        if not 0 < self.num_obs <= env.num_obs:
            raise ValueError(
                f"member {index}: num_obs={self.num_obs} must be in 1..{env.num_obs} (the env's columns)"
            )
        self.num_actions = env.num_actions
        self.device = env.device
        self.index = index
        self.rows = slice(index * self.num_envs, (index + 1) * self.num_envs)

    def view(self, obs: torch.Tensor) -> torch.Tensor:
        """This member's rows and columns of the env's ``(K*N, num_obs)`` observation; a contiguous
        copy when columns are cut, so that reductions over it round as over a lone env's buffer."""
        rows = obs[self.rows]
        return rows if self.num_obs == rows.shape[1] else rows[:, : self.num_obs].contiguous()

    def reset(self) -> torch.Tensor:
        raise RuntimeError("a member block is stepped by its ConcurrentRunner, not on its own")

    def step(self, actions: torch.Tensor):
        raise RuntimeError("a member block is stepped by its ConcurrentRunner, not on its own")


def _block_info(info: Mapping[str, Any], rows: slice) -> dict[str, Any]:
    """The ``(K*N,)`` tensors of an env ``info`` dict restricted to one member's rows (views)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, Mapping):
            out[key] = {name: v[rows] for name, v in value.items()}
        elif isinstance(value, torch.Tensor):
            out[key] = value[rows]
    return out


class ConcurrentRunner(IterationLoop):
    """Trains ``len(cfgs)`` PPO members on the blocks of one env (see the module docstring).

    The loop is :meth:`IterationLoop.learn`; collecting is shared, everything else is each member's
    own :class:`OnPolicyRunner` step (:meth:`~OnPolicyRunner.record_step`, ``update``, ``save``).

    Args:
        env: the shared env of ``K * N`` worlds; block ``k`` must already hold member ``k``'s
            scenario (e.g. :meth:`warpfall.sim.env.FallEnv.set_block_pose_boxes`).
        cfgs: one :class:`TrainConfig` per member (its seed, iterations, checkpoint interval).
        run_dirs: one run directory per member.
        device: device of the policies and the storage (default: the env's).
        num_obs: per member, the observation columns it reads (default: all; see :class:`MemberBlock`).
        extra_logs: per member, its runner's ``extra_log`` callback (or ``None``).
        own_rng: each member draws from its own torch RNG state, as when trained alone.
        stack_networks: the members act through one stacked pass per observation size (faster for
            many members); ``False``: through their own networks, as when trained alone.
    """

    def __init__(
        self,
        env: VecEnv,
        cfgs: Sequence[TrainConfig],
        run_dirs: Sequence[str | os.PathLike[str]],
        device: str | torch.device | None = None,
        *,
        num_obs: Sequence[int | None] | None = None,
        extra_logs: Sequence[ExtraLog | None] | None = None,
        own_rng: bool = False,
        stack_networks: bool = True,
    ) -> None:
        if len(cfgs) != len(run_dirs) or not cfgs:
            raise ValueError(
                f"one config and one run directory per member: got {len(cfgs)} and {len(run_dirs)}"
            )
        self.env = env
        self.num_members = K = len(cfgs)
        num_obs = list(num_obs) if num_obs is not None else [None] * K
        extra_logs = list(extra_logs) if extra_logs is not None else [None] * K
        if len(num_obs) != K or len(extra_logs) != K:
            raise ValueError(f"num_obs and extra_logs need one entry per member ({K})")
        self.device = torch.device(device if device is not None else env.device)
        self.own_rng = own_rng
        self.stack_networks = stack_networks
        # each runner seeds the RNGs with its member's seed before building its networks: with
        # own_rng, what the RNG holds then is the member's stream, as in a lone training
        self.members, self._rng = [], []
        for k, (cfg, d) in enumerate(zip(cfgs, run_dirs, strict=True)):
            block = MemberBlock(env, k, K, num_obs[k])
            self.members.append(
                OnPolicyRunner(block, cfg, run_dir=Path(d), device=self.device, extra_log=extra_logs[k])
            )
            self._rng.append(get_torch_rng(self.device) if own_rng else None)
        sizes: dict[int, list[int]] = {}
        for k, m in enumerate(self.members):
            sizes.setdefault(m.env.num_obs, []).append(k)
        self._groups = list(sizes.values())  # members of one observation size, stacked together
        self.block = self.members[0].env.num_envs
        self.progress_label = f"PPO x{K}"
        self._obs: list[torch.Tensor] | None = None  # each member's normalised block observation
        self._actions: torch.Tensor | None = None  # (K*N, num_actions): all members' actions of a step

    @property
    def iteration(self) -> int:
        """Index of the next iteration (the same for every member)."""
        its = {m.iteration for m in self.members}
        if len(its) != 1:
            raise RuntimeError(f"members are at different iterations {sorted(its)}")
        return its.pop()

    @property
    def save_interval(self) -> int:
        return self.members[0].cfg.runner.save_interval

    @property
    def max_iterations(self) -> int:
        return self.members[0].cfg.runner.max_iterations

    def resume(self) -> list[Path]:
        """Load every member's latest checkpoint; they must all be at the same iteration."""
        paths = []
        for k, m in enumerate(self.members):
            paths.append(m.resume())  # restores the global RNG from the member's checkpoint
            if self.own_rng:
                self._rng[k] = get_torch_rng(self.device)
        its = sorted({m.iteration for m in self.members})
        if len(its) != 1:
            raise CheckpointError(
                f"the members' latest checkpoints are from different iterations "
                f"{[i - 1 for i in its]}; resume each member on its own, or start again"
            )
        self._obs = None  # the shared env restarts its episodes
        return paths

    def learn(self, num_iterations: int | None = None) -> list[list[dict[str, float]]]:
        """Run ``num_iterations`` more iterations for every member; returns each member's history."""
        per_iteration = super().learn(num_iterations)  # [iteration][member]
        return [[records[k] for records in per_iteration] for k in range(self.num_members)]

    @contextlib.contextmanager
    def member_rng(self, k: int) -> Iterator[None]:
        """With ``own_rng``: member ``k``'s RNG state in the global generators for the block."""
        if not self.own_rng:
            yield
            return
        set_torch_rng(self._rng[k], self.device)
        try:
            yield
        finally:
            self._rng[k] = get_torch_rng(self.device)

    # ------------------------------------------------------------------ the steps of an iteration
    def start_learning(self) -> None:
        for m in self.members:
            m.policy.train()
            m.get_writer()
        if self._obs is None:
            with torch.inference_mode():
                raw = self.env.reset().to(self.device)
                self._obs = [m.policy.obs_normalizer(m.env.view(raw)) for m in self.members]
        self._actions = torch.zeros(self.num_members * self.block, self.env.num_actions, device=self.device)

    def collect(self) -> None:
        """``num_steps_per_env`` steps of all ``K x N`` worlds, then each member's GAE returns."""
        members, obs, actions = self.members, self._obs, self._actions
        for m in members:
            m.episode_stats.reset_iteration()
        # this iteration's networks of the members of one observation size, stacked (they change
        # only in the update)
        stacks = (
            [
                (
                    g,
                    StackedMLP([members[k].policy.actor for k in g]),
                    StackedMLP([members[k].policy.critic for k in g]),
                )
                for g in self._groups
            ]
            if self.stack_networks
            else []
        )
        with torch.inference_mode():
            for _ in range(members[0].cfg.ppo.num_steps_per_env):
                for group, actors, critics in stacks:
                    x = torch.stack([obs[k] for k in group])  # (G, N, num_obs)
                    means, values = actors(x), critics(x).squeeze(-1)  # (G, N, A), (G, N)
                    for j, k in enumerate(group):
                        m = members[k]
                        value = m.policy.denormalize_values(values[j])  # reward units
                        with self.member_rng(k):
                            actions[m.env.rows] = m.alg.act_from(obs[k], means[j], value)
                if not self.stack_networks:
                    for k, m in enumerate(members):
                        with self.member_rng(k):
                            actions[m.env.rows] = m.alg.act(obs[k])
                next_obs, rewards, dones, timeouts, info = self.env.step(actions.to(self.env.device))
                for k, m in enumerate(members):
                    rows = m.env.rows
                    obs[k] = m.record_step(
                        m.env.view(next_obs),
                        rewards[rows],
                        dones[rows],
                        timeouts[rows],
                        _block_info(info, rows),
                    )
            # each member's returns, bootstrapped with its V(obs after the last step)
            for k, m in enumerate(members):
                m.alg.compute_returns(obs[k])

    def update(self, it: int, collection_s: float) -> list[dict[str, float]]:
        """Each member's PPO update on its own block's samples; a member is charged ``1/K`` of the
        shared collection (``Perf/collection_s``) and logs the whole (``Perf/concurrent_collection_s``)."""
        shared = {"Perf/concurrent_collection_s": collection_s}
        records = []
        for k, m in enumerate(self.members):
            with self.member_rng(k):  # the mini-batch permutations
                records.append(m.update(it, collection_s / self.num_members, shared))
        return records

    def progress_postfix(self, record: list[dict[str, float]]) -> dict[str, str]:
        learning_s = sum(r["Perf/learning_s"] for r in record)
        return {"collect": f"{record[0]['Perf/concurrent_collection_s']:.2f}s", "learn": f"{learning_s:.2f}s"}

    def save(self) -> list[Path]:
        """Every member's checkpoint of the last completed iteration (with ``own_rng``, its RNG state)."""
        paths = []
        for k, m in enumerate(self.members):
            with self.member_rng(k):
                paths.append(m.save())
        return paths

    def flush(self) -> None:
        for m in self.members:
            m.flush()

    def close(self) -> None:
        for m in self.members:
            m.close()
