"""Fixed-pose episodes in batches: the engine of the free-fall study and of the evaluation.

Every (pose, episode) pair is one world for one episode, keyed ``pose * episodes + episode`` so
that its tilt is the same whatever the batch and whatever acts on the arms: free fall and every
policy meet paired perturbations (paper §III-C, §V). :mod:`warpfall.study.protocol.passes` runs the passes
of free fall and several methods as blocks of one env.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch

from warpfall import paper
from warpfall.sim import robot
from warpfall.sim.config import EPISODE_STATS, EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.poses import PoseGrid
from warpfall.sim.scenarios import grid_pose_boxes
from warpfall.study.protocol.progress import BatchProgress

MEASURE_END_RULE = "rest"
"""How a measured episode ends (free-fall study, evaluation, videos): at rest, or at the time limit."""

EPISODE_COLUMNS = len(EPISODE_STATS) + len(robot.LOADED_JOINTS)
"""Columns of one finished episode's row in :func:`run_batch`: its :data:`EPISODE_STATS`, then the
peak |torque| [N m] of every joint of :data:`~warpfall.sim.robot.LOADED_JOINTS`."""

# obs (W, num_obs), pose ids (W,) -> actions (W, 14); None means free fall (zero speed: targets held)
Policy = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def measure_config(cfg: EnvConfig, world_count: int, end_rule: str = MEASURE_END_RULE) -> EnvConfig:
    """``cfg`` for measured episodes: ``world_count`` worlds that end once (no auto-reset) by ``end_rule``."""
    return replace(cfg, world_count=world_count, auto_reset=False, end_rule=end_rule)


def step_limit(cfg: EnvConfig) -> int:
    """Control steps that bound one episode (its 5 s limit, plus the step that reports it)."""
    return int(np.ceil(cfg.max_substeps / cfg.substeps)) + 1


def start_fixed_episodes(
    env: FallEnv,
    grid: PoseGrid,
    poses: np.ndarray,
    episode_ids: np.ndarray,
    episodes: int,
    seed: int,
    on_batch: Callable[[np.ndarray], None] | None = None,
    boxes: tuple[np.ndarray, ...] | None = None,
    symmetric: bool = True,
) -> torch.Tensor:
    """Reset world ``w`` of ``env`` to grid pose ``poses[w]`` (exact values) with the random key
    ``poses[w] * episodes + episode_ids[w]``; returns the first observations ``(world_count, num_obs)``.

    The key fixes the episode's tilt whatever the batch and whatever acts on the arms, so free fall
    and every method meet the same perturbations. ``on_batch(poses)`` runs before the reset (e.g. to
    route worlds to the members of a multi-policy). ``boxes`` ``(P, 14)`` replace the grid's
    (``poses`` then index them, e.g. asymmetric samples with ``symmetric=False``); a third member
    ``(P,)`` names the grid pose or pose pair of each box, whose cluster the observation shows (a
    grid box is its pose's: a start moved out of its interval keeps its cluster).
    """
    if boxes is None:
        lo, hi = grid_pose_boxes(grid, noise=False)
        ids = np.arange(grid.num_poses)
    else:
        lo, hi, *rest = boxes
        ids = rest[0] if rest else None
    env.set_pose_boxes(lo, hi, choice=poses.astype(np.int32), symmetric=symmetric, pose_ids=ids)
    env.set_episode_keys(poses, episode_ids, episodes)
    if on_batch is not None:
        on_batch(poses)
    return env.reset(seed=seed)


def run_fixed_episodes(
    grid: PoseGrid,
    pose_ids: np.ndarray,
    episodes: int,
    cfg: EnvConfig,
    device: str | None,
    policy: Policy | None = None,
    batch_worlds: int = paper.WORLD_COUNT,
    progress: bool = True,
    desc: str = "episodes",
    env: FallEnv | None = None,
    cluster_lookup: tuple[np.ndarray, np.ndarray] | None = None,
    on_batch: Callable[[np.ndarray], None] | None = None,
    end_rule: str = MEASURE_END_RULE,
    boxes: tuple[np.ndarray, ...] | None = None,
    symmetric: bool = True,
) -> dict[str, np.ndarray]:
    """Run ``episodes`` episodes of each grid pose in ``pose_ids`` and return their statistics.

    Returns arrays of shape ``(len(pose_ids) * episodes,)``: ``pose_id``, ``episode`` and every
    :data:`warpfall.sim.config.EPISODE_STATS` column (SI units), ordered pose-major, ``joint_peak``
    ``(len(pose_ids) * episodes, 20)``, the peak |torque| [N m] of each joint of
    :data:`~warpfall.sim.robot.LOADED_JOINTS` over the episode, and ``fault`` (bool):
    the simulation state went non-finite and the env ended the episode with NaN statistics (see
    ``kernels.episode.detect_faults``); callers decide how to count those. Poses are exact grid
    values (no interval noise); each episode's perturbation comes from ``cfg.seed`` and its key.
    Whatever ``cfg.end_rule`` says, an episode here ends by ``end_rule``, by default the
    measurement's ``"rest"`` (the base at rest after a touch-down, or the 5 s limit): Mcf is
    measured over the whole fall.
    An ``env`` of ``batch_worlds`` worlds may be passed to reuse its compiled kernels and graph.
    ``cluster_lookup`` ``(grid values, labels)`` fills the one-hot cluster id of the observation
    (``cfg.num_clusters`` > 0); ``on_batch(pose_ids)`` is called before each batch with the pose of
    every world (e.g. to route worlds to the members of a multi-policy). ``boxes`` and
    ``symmetric``: see :func:`start_fixed_episodes` (``pose_ids`` then index the boxes).
    """
    pairs_pose, pairs_ep = episode_pairs(pose_ids, episodes)
    total = len(pairs_pose)
    batch = min(batch_worlds, total) if env is None else env.world_count
    if env is None:
        env = FallEnv(measure_config(cfg, batch, end_rule), device=device)
    env.set_block_options([{"end_rule": end_rule}])
    if cluster_lookup is not None:
        env.set_cluster_lookup(*cluster_lookup)
    stats = np.zeros((total, EPISODE_COLUMNS), np.float32)
    zero = torch.zeros(batch, env.num_actions, device=env.device)
    bar = BatchProgress(total, desc, disable=not progress)  # compilation: its own step
    for start in range(0, total, batch):
        stop = min(start + batch, total)
        idx = padded_batch(start, stop, batch)
        poses_b = pairs_pose[idx]
        obs = start_fixed_episodes(
            env, grid, poses_b, pairs_ep[idx], episodes, cfg.seed, on_batch, boxes, symmetric
        )
        pose_t = torch.as_tensor(poses_b, device=env.device)
        stats[start:stop] = run_batch(env, cfg, obs, _acting(policy, zero, pose_t))[: stop - start]
        bar.update(stop - start)
        bar.batch_done()
    bar.close()
    return episode_output(pairs_pose, pairs_ep, stats)


def padded_batch(start: int, stop: int, size: int) -> np.ndarray:
    """The pair indices ``start..stop-1`` of a batch of ``size`` worlds, padded with copies of its
    first pair (whose results are dropped)."""
    return np.concatenate([np.arange(start, stop), np.full(size - (stop - start), start)])


def _acting(
    policy: Policy | None, zero: torch.Tensor, pose_t: torch.Tensor
) -> Callable[[torch.Tensor], torch.Tensor]:
    """``act(obs)`` for :func:`run_batch`: ``policy(obs, pose_t)``, or ``zero`` for free fall."""
    if policy is None:
        return lambda obs: zero
    return lambda obs: policy(obs, pose_t)


def run_batch(
    env: FallEnv, cfg: EnvConfig, obs: torch.Tensor, act: Callable[[torch.Tensor], torch.Tensor]
) -> np.ndarray:
    """Step the started episodes of ``env`` (first observations ``obs``) until every world's has
    ended, with ``act(obs)`` (under ``torch.inference_mode``) giving each step's actions; returns
    every world's :data:`EPISODE_STATS` and joint peaks ``(world_count, EPISODE_COLUMNS)``.

    A world's statistics are those of the step that ends its episode; the batch runs on until its
    last world has ended (checked every 8 steps, a host sync) or :func:`step_limit` is reached, which
    no episode outlasts (else a RuntimeError: a bug).
    """
    finished = torch.zeros(env.world_count, dtype=torch.bool, device=env.device)
    stats = torch.zeros(env.world_count, EPISODE_COLUMNS, device=env.device)
    n = len(EPISODE_STATS)
    for step in range(step_limit(cfg)):
        with torch.inference_mode():
            actions = act(obs)
        obs, _, done, _, _ = env.step(actions)
        new = done & ~finished
        stats[new, :n] = env.episode_stats[new]
        stats[new, n:] = env.episode_joint_peak[new]
        finished |= done
        if step % 8 == 7 and bool(finished.all()):
            break
    if not bool(finished.all()):
        raise RuntimeError("some episodes did not end within the episode length; this is a bug")
    return stats.cpu().numpy()


def episode_pairs(pose_ids: np.ndarray, episodes: int) -> tuple[np.ndarray, np.ndarray]:
    """The pose and the episode index of every (pose, episode) pair, pose-major ``(len(pose_ids) *
    episodes,)`` each: the order of :func:`run_fixed_episodes`' output."""
    if episodes <= 0:
        raise ValueError(f"episodes must be a positive integer, got {episodes}")
    pose_ids = np.asarray(pose_ids, np.int64)
    return np.repeat(pose_ids, episodes), np.tile(np.arange(episodes), len(pose_ids))


def episode_output(pairs_pose: np.ndarray, pairs_ep: np.ndarray, stats: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`run_fixed_episodes`' output from the pairs and their rows ``(pairs, EPISODE_COLUMNS)``:
    float64 columns, ``joint_peak`` ``(pairs, 20)``, and ``fault`` where a statistic is non-finite."""
    out = {k: stats[:, i].astype(np.float64) for i, k in enumerate(EPISODE_STATS)}
    out["joint_peak"] = stats[:, len(EPISODE_STATS) :].astype(np.float64)
    out["pose_id"] = pairs_pose
    out["episode"] = pairs_ep
    out["fault"] = ~np.isfinite(np.stack([out[k] for k in EPISODE_STATS])).all(axis=0)
    return out


def drop_faulted(
    ep: dict[str, np.ndarray], pose_ids: np.ndarray, what: str
) -> tuple[dict[str, np.ndarray], list[list[int]]]:
    """The episodes of :func:`run_fixed_episodes` output ``ep`` that did not fault, and the faulted
    ``[pose_id, episode]`` pairs.

    Raises:
        RuntimeError: a pose of ``pose_ids`` has no episode left (named with ``what``).
    """
    ok = ~ep["fault"]
    faults = [[int(p), int(e)] for p, e in zip(ep["pose_id"][~ok], ep["episode"][~ok], strict=True)]
    left = np.isin(np.asarray(pose_ids), ep["pose_id"][ok])
    if not left.all():
        bad = np.asarray(pose_ids)[~left]
        raise RuntimeError(
            f"{what}: every episode of pose(s) {bad.tolist()} ended in a simulation fault "
            "(non-finite state), so they have no Mcf; faulted [pose, episode]: "
            f"{faults[:20]}{' ...' if len(faults) > 20 else ''}"
        )
    return {k: v[ok] for k, v in ep.items()}, faults
