"""From resolved :class:`~warpfall.study.training.args.TrainArgs` to a run's configs, pose boxes and env."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from warpfall.ppo import (
    PPOConfig,
    RunnerConfig,
    TrainConfig,
)
from warpfall.sim.config import EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.scenarios import cluster_pose_boxes, pose_grid, random_pose_box
from warpfall.study.clustering import (
    Clustering,
)
from warpfall.study.training.args import TrainArgs
from warpfall.study.training.randomize import parse_randomize
from warpfall.study.training.variants import apply_variant

# ---------------------------------------------------------------------------- configs and scenario


def scenario_data(args: TrainArgs, clustering: Clustering | None) -> dict[str, Any]:
    """What the scenario takes from the clustering, stored in ``config.json`` (resumes reuse it)."""
    if args.mode == "cluster":
        return {"pose_ids": clustering.poses_of(args.k, args.cluster).tolist()}
    if args.mode == "single-cluster-info":
        return {"cluster_labels": clustering.result(args.k).labels.tolist()}
    return {}


def run_configs(args: TrainArgs) -> tuple[EnvConfig, TrainConfig]:
    """The paper's env and Table I's PPO (the config defaults) with the learning variant's settings:
    ``num_envs`` worlds, one-hot cluster ids if needed, this run's mini-batch, learning-rate cap,
    seed, device and length, the fixed overrides of ``--regime`` and the perturbations of
    ``--randomize`` (drawn per episode; the two are never combined, check_args)."""
    from warpfall.study.regimes import overrides

    num_clusters = args.k if args.mode == "single-cluster-info" else 0
    env_cfg = EnvConfig(world_count=args.num_envs, seed=args.seed, num_clusters=num_clusters)
    train_cfg = TrainConfig(
        ppo=PPOConfig(mini_batch_size=args.mini_batch_size, max_learning_rate=args.max_learning_rate),
        runner=RunnerConfig(
            max_iterations=args.iterations,
            save_interval=args.save_interval,
            log_dir=str(args.run_dir.parent),
            seed=args.seed,
            device=args.device,
            graph_update=args.graph_update,
        ),
    )
    env_cfg, train_cfg = apply_variant(args.variant, env_cfg, train_cfg)
    env_cfg = dataclasses.replace(env_cfg, **overrides(args.regime))
    return dataclasses.replace(env_cfg, **parse_randomize(args.randomize)), train_cfg


def pose_boxes(
    args: TrainArgs, scenario: dict[str, Any], curriculum_stage: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """The initial-pose boxes ``lo``/``hi`` ``(P, 14)`` [rad] of ``args.mode``'s scenario."""
    grid = pose_grid()
    if args.mode == "cluster":
        return cluster_pose_boxes(grid, np.asarray(scenario["pose_ids"], np.int64))
    if args.mode == "curriculum":
        return random_pose_box(grid, curriculum_stage)
    return random_pose_box(grid, args.randomized_joints if args.mode == "single" else 4)


def apply_scenario(
    env: FallEnv, args: TrainArgs, scenario: dict[str, Any], curriculum_stage: int = 1
) -> None:
    """Set the initial-pose boxes (and the cluster lookup) of ``env`` for ``args.mode``."""
    if args.mode == "single-cluster-info":
        env.set_cluster_lookup(pose_grid().values, np.asarray(scenario["cluster_labels"], np.int64))
    env.set_pose_boxes(*pose_boxes(args, scenario, curriculum_stage), symmetric=True)


_ENVS: dict[str, FallEnv] = {}


def make_env(args: TrainArgs, cfg: EnvConfig, scenario: dict[str, Any], curriculum_stage: int = 1) -> FallEnv:
    """The run's environment; runs of one process with the same settings but the seed share it.

    Building thousands of worlds and capturing their CUDA graph takes longer than a short training
    run, so ``--all-clusters`` builds one simulation for its members. The runner resets it (with
    this run's seed) before its first iteration, so no state leaks from one member to the next.
    """
    key = f"{args.device}|{dataclasses.replace(cfg, seed=0)!r}"
    env = _ENVS.get(key)
    if env is None:
        env = _ENVS[key] = FallEnv(cfg, device=args.device)
    env.cfg.seed = cfg.seed
    apply_scenario(env, args, scenario, curriculum_stage)
    return env
