"""Free fall and several methods as blocks of one simulation: the evaluation's passes, joint.

The evaluation runs free fall and every method on the same (pose, episode) pairs
(:mod:`warpfall.study.protocol.episodes`). One pass of ``len(pose_ids) x episodes`` worlds is often far
below what a GPU steps at full rate (the robustness table: 1250 worlds a pass, docs/SPEED.md), so
:func:`run_joint_episodes` stacks the passes into the batches of one env instead of running them
one after the other.

Layout. A pass's pairs split into *chunks* of ``min(batch_worlds, pairs)`` worlds, the batches a
lone pass runs (:func:`~warpfall.study.protocol.episodes.run_fixed_episodes`: pairs in order, the last
chunk padded with copies of its first pair). A batch of the joint env holds up to
``batch_worlds // chunk`` chunks, of any passes, side by side; free fall's rows and those of no
chunk get zero actions, a method's rows its ``act`` on exactly its chunk: the same ``(chunk, num_obs)`` input
(a fresh contiguous copy, the one-hot columns cut for a method without them), pose ids and
routing (``on_batch`` with the chunk's poses) as alone. The CPU forward pass of an actor rounds
differently for another batch size (a row of a 2-world batch differs from the same row in a
64-world batch by ~1e-6), which a chaotic fall would amplify; keeping each method's batches as
they were makes the joint results the separate passes' bit for bit on the CPU, where a world does
not depend on what its neighbours do (tests/study/test_joint.py). When one chunk fills a batch
(``pairs >= batch_worlds / 2``), each batch is one chunk and the joint run does the separate
passes' work in the same batches (in one env).

The world count itself matters to the solver, though: MuJoCo Warp's Newton solver (3.17) sums the
Hessian ``J^T D J`` of a world in ``max(1, 6 x device warps // nworld)`` atomic groups
(``solver._jtdaj_groups_per_world``), so its rounding, and then the fall, change with the number of
worlds while that count of groups is above 1: on the CPU (one "warp") for 1, 2 and 3 worlds (6, 3,
2 groups); on a GPU (thousands of warps), by the formula, up to tens of thousands of worlds (where
float atomics reorder sums anyway). The joint env has more worlds than a lone pass, so on the CPU a
pass of fewer than 4 worlds (e.g. 2 poses x 1 episode) gives what it gives alone in any env of 4
worlds or more, not what it gave in its own smaller env; from 4 worlds a pass, the same numbers.

Every world of the env gets the one-hot cluster id when one pass needs it (the env's
``num_clusters``); passes without it read the first :data:`NUM_BASE_OBS` columns (as
:mod:`warpfall.ppo.concurrent` does in training). Passes with another one-hot size cannot share
an env (:func:`warpfall.study.evaluation.run.evaluate_methods` groups them).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from warpfall.sim.config import NUM_BASE_OBS, EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.poses import PoseGrid
from warpfall.study.protocol.episodes import (
    EPISODE_COLUMNS,
    MEASURE_END_RULE,
    Policy,
    episode_output,
    episode_pairs,
    measure_config,
    padded_batch,
    run_batch,
    start_fixed_episodes,
)
from warpfall.study.protocol.progress import BatchProgress


@dataclass(frozen=True)
class EpisodePass:
    """One pass of a joint simulation: what acts on its worlds and what it reads.

    ``act(obs, pose_ids)``: deterministic actions (``None``: free fall, zero actions).
    ``num_clusters``: the one-hot size it reads after the base observation (0, or the env's).
    ``on_batch(pose_ids)``: called with the poses of its worlds of a batch before the reset (a
    multi-policy's routing of those worlds to its members).
    """

    name: str
    act: Policy | None
    num_clusters: int
    on_batch: Callable[[np.ndarray], None] | None


Block = tuple[int, slice, range]
"""A chunk in a joint batch: the index of its pass, its rows of the env, the pairs it runs (in order)."""


def joint_layout(pairs: int, num_passes: int, batch_worlds: int) -> tuple[int, int]:
    """``(chunk, chunks per batch)`` of :func:`run_joint_episodes`: the env has their product worlds.

    ``chunk`` is a lone pass's batch, ``min(batch_worlds, pairs)``; a batch holds as many chunks
    as ``batch_worlds`` allows, spread evenly over the fewest batches (5 chunks that fit 4 at a
    time run as 3 + 2, not 4 + 1 with 3 idle chunks of padding). A pass of several chunks fills a
    batch with each, so no batch holds two chunks of one pass.
    """
    if pairs <= 0 or num_passes <= 0 or batch_worlds <= 0:
        raise ValueError(
            f"pairs, passes and batch_worlds must be positive: {pairs}, {num_passes}, {batch_worlds}"
        )
    chunk = min(batch_worlds, pairs)
    chunks = num_passes * math.ceil(pairs / chunk)
    fit = max(1, batch_worlds // chunk)
    return chunk, math.ceil(chunks / math.ceil(chunks / fit))


def run_joint_episodes(
    grid: PoseGrid,
    pose_ids: np.ndarray,
    episodes: int,
    cfg: EnvConfig,
    device: str | None,
    passes: list[EpisodePass],
    batch_worlds: int,
    progress: bool = True,
    desc: str = "episodes",
    env: FallEnv | None = None,
    cluster_lookup: tuple[np.ndarray, np.ndarray] | None = None,
    end_rule: str = MEASURE_END_RULE,
    boxes: tuple[np.ndarray, ...] | None = None,
    symmetric: bool = True,
) -> list[dict[str, np.ndarray]]:
    """:func:`~warpfall.study.protocol.episodes.run_fixed_episodes` of every pass of ``passes``, run as
    blocks of one env (module docstring); returns each pass's output, in order.

    ``cfg.num_clusters`` is the one-hot size of the env (0 or that of the passes that read one);
    ``env``, when given, must have :func:`joint_layout`'s worlds (chunk x chunks per batch).
    ``cluster_lookup``, ``end_rule``, ``boxes``, ``symmetric``: as ``run_fixed_episodes``. Each
    batch steps until every world of it has ended.
    """
    if not passes:
        raise ValueError("run_joint_episodes needs at least one pass")
    bad = [p.name for p in passes if p.num_clusters not in (0, cfg.num_clusters)]
    if bad:
        raise ValueError(
            f"passes {bad} read a one-hot cluster id of another size than the env's {cfg.num_clusters}"
        )
    pairs_pose, pairs_ep = episode_pairs(pose_ids, episodes)
    total = len(pairs_pose)
    chunk, per = joint_layout(total, len(passes), batch_worlds)
    if env is None:
        env = FallEnv(measure_config(cfg, chunk * per, end_rule), device=device)
    if env.world_count != chunk * per or env.num_obs != NUM_BASE_OBS + cfg.num_clusters:
        raise ValueError(
            f"the env has {env.world_count} worlds of {env.num_obs} observations; this joint run needs "
            f"{chunk * per} of {NUM_BASE_OBS + cfg.num_clusters}"
        )
    env.set_block_options([{"end_rule": end_rule}])
    if cluster_lookup is not None:
        env.set_cluster_lookup(*cluster_lookup)
    # (pass, first pair) of every chunk, pass-major
    chunks = [(p, start) for p in range(len(passes)) for start in range(0, total, chunk)]
    stats = [np.zeros((total, EPISODE_COLUMNS), np.float32) for _ in passes]
    bar = BatchProgress(total * len(passes), desc, disable=not progress)  # compilation: its own step
    for first in range(0, len(chunks), per):
        idx = np.zeros(chunk * per, np.int64)  # rows of no chunk: copies of pair 0, zero actions
        blocks: list[Block] = []
        for j, (p, start) in enumerate(chunks[first : first + per]):
            stop = min(start + chunk, total)
            rows = slice(j * chunk, (j + 1) * chunk)
            idx[rows] = padded_batch(start, stop, chunk)
            blocks.append((p, rows, range(start, stop)))
        poses_b = pairs_pose[idx]
        obs = start_fixed_episodes(
            env, grid, poses_b, pairs_ep[idx], episodes, cfg.seed, _routing(passes, blocks), boxes, symmetric
        )
        act = _joint_acting(passes, blocks, torch.as_tensor(poses_b, device=env.device), env.num_actions)
        s = run_batch(env, cfg, obs, act)
        for p, rows, pairs in blocks:
            stats[p][pairs.start : pairs.stop] = s[rows][: len(pairs)]
            bar.update(len(pairs))
        bar.batch_done()
    bar.close()
    return [episode_output(pairs_pose, pairs_ep, s) for s in stats]


def _routing(passes: list[EpisodePass], blocks: list[Block]) -> Callable[[np.ndarray], None]:
    """``on_batch(poses)`` of a joint batch: each pass's ``on_batch`` with the poses of its rows."""

    def route(poses: np.ndarray) -> None:
        for p, rows, _ in blocks:
            if passes[p].on_batch is not None:
                passes[p].on_batch(poses[rows])

    return route


def _joint_acting(
    passes: list[EpisodePass], blocks: list[Block], pose_t: torch.Tensor, num_actions: int
) -> Callable[[torch.Tensor], torch.Tensor]:
    """``act(obs)`` for :func:`~warpfall.study.protocol.episodes.run_batch` over a joint batch: each
    method's rows from its ``act`` on a contiguous copy of its rows and columns, zero elsewhere."""
    with torch.inference_mode():
        actions = torch.zeros(len(pose_t), num_actions, device=pose_t.device)
    acting = [(passes[p], rows) for p, rows, _ in blocks if passes[p].act is not None]

    def act(obs: torch.Tensor) -> torch.Tensor:
        for ps, rows in acting:
            x = obs[rows, : NUM_BASE_OBS + ps.num_clusters].clone(memory_format=torch.contiguous_format)
            actions[rows] = ps.act(x, pose_t[rows])
        return actions

    return act


Lookup = tuple[np.ndarray, np.ndarray]
"""A cluster lookup ``(grid values, labels)`` (:meth:`warpfall.sim.env.FallEnv.set_cluster_lookup`)."""


def share_envs(needs: list[tuple[int, Lookup | None]]) -> list[tuple[int, Lookup | None, list[int]]]:
    """Which passes can share one env, from each pass's ``(one-hot size, cluster lookup)``:
    ``(k, lookup, pass indices)`` per env; free fall (which reads nothing) joins the first.

    Passes that read a one-hot cluster id share an env when its size k and its lookup are the
    same; those without one (size 0) join the first env (k = 0 where no pass reads a one-hot),
    whose columns past :data:`NUM_BASE_OBS` they do not read.
    """
    groups: list[tuple[int, Lookup | None, list[int]]] = []
    for i, (k, lookup) in enumerate(needs):
        if k:
            group = next((g for g in groups if g[0] == k and _same_lookup(g[1], lookup)), None)
            if group is None:
                groups.append((k, lookup, [i]))
            else:
                group[2].append(i)
    k, lookup, members = groups[0] if groups else (0, None, [])
    plain = [i for i, (k_i, _) in enumerate(needs) if not k_i]
    return [(k, lookup, sorted(members + plain)), *groups[1:]]


def _same_lookup(a: Lookup | None, b: Lookup | None) -> bool:
    """Whether two cluster lookups are the same table."""
    if a is None or b is None:
        return a is b
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
