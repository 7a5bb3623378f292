"""Every default of :class:`~warpfall.study.training.args.TrainArgs` filled in: device, k, sizes, paths.

This is where the clustering file and the device are first looked at, after the cheap checks of
``args`` (which need neither).
"""

from __future__ import annotations

import dataclasses

from warpfall import paper
from warpfall.ppo import PPOConfig
from warpfall.sim import robot
from warpfall.sim.device import resolve_device
from warpfall.sim.scenarios import pose_grid
from warpfall.study.clustering import Clustering, load_clustering
from warpfall.study.training.args import (
    CPU_MINI_BATCH,
    CPU_NUM_ENVS,
    POLICY_FILE,
    TrainArgs,
    TrainError,
    check_args,
    default_run_dir,
    log,
    uses_clustering,
)


def load_args_clustering(args: TrainArgs) -> Clustering:
    """The clustering file of ``args``, checked against the current robot model and pose grid."""
    if args.regime is not None:
        from warpfall.study.regimes import check_clustering_exists

        check_clustering_exists(args.regime, args.clustering)
    return load_clustering(args.clustering, expected_model_id=robot.model_id(), expected_grid=pose_grid())


def resolve_args(args: TrainArgs, clustering: Clustering | None = None) -> TrainArgs:
    """A copy of ``args`` with every default filled in and checked (:class:`TrainError` if wrong).

    ``clustering`` is loaded from ``args.clustering`` when the mode needs it and none is given.
    """
    check_args(args)
    out = dataclasses.replace(args, device=train_device(args.device))
    if uses_clustering(args.mode):
        clustering = clustering or load_args_clustering(args)
        out.k = args.k if args.k is not None else clustering.chosen_sizes.get("medium", paper.K)
        clustering.result(out.k)  # UnknownClusterError names the accepted values of k
        if args.cluster is not None:
            clustering.poses_of(out.k, args.cluster)  # UnknownClusterError names the accepted ids
    if out.iterations is None:
        out.iterations = paper.MEMBER_ITERATIONS if args.mode == "cluster" else paper.BASELINE_ITERATIONS
    if out.num_envs is None:
        cpu = out.device == "cpu"
        out.num_envs = CPU_NUM_ENVS if cpu else paper.WORLD_COUNT
        if cpu and args.mini_batch_size is None:
            out.mini_batch_size = CPU_MINI_BATCH
            log(
                f"no CUDA device: a small CPU run with {CPU_NUM_ENVS} envs and mini-batches of "
                f"{CPU_MINI_BATCH} (the paper: {paper.WORLD_COUNT} envs, 16384; "
                "pass --num-envs and --mini-batch-size)"
            )
    if out.mini_batch_size is None:
        out.mini_batch_size = default_mini_batch(out.num_envs)
    _check_mini_batch(out)
    if out.run_dir is None:
        out.run_dir = default_run_dir(out)
    # never into policies/ unless asked: the committed policies are not replaced by a default run
    if out.policy_out is None and not out.all_clusters:
        out.policy_out = out.run_dir / POLICY_FILE
    return out


def default_mini_batch(num_envs: int) -> int:
    """Table I's 16384 samples where it divides the rollout ``num_envs x 24``, else a quarter of it
    (the CPU's 16 envs: 96), else the whole rollout."""
    batch = PPOConfig().batch_size(num_envs)
    paper = PPOConfig().mini_batch_size
    return paper if batch % paper == 0 else (batch // 4 if batch % 4 == 0 else batch)


def train_device(device: str | None) -> str:
    """:func:`resolve_device` with its refusal as a :class:`TrainError` naming ``--device``."""
    try:
        return resolve_device(device)
    except ValueError as exc:
        raise TrainError(f"--device: {exc}") from None


def _check_mini_batch(args: TrainArgs) -> None:
    try:
        PPOConfig(mini_batch_size=args.mini_batch_size).num_mini_batches(args.num_envs)
    except ValueError as exc:
        batch = PPOConfig().batch_size(args.num_envs)
        example = batch // 4 if batch % 4 == 0 else batch
        raise TrainError(
            f"{exc}. On the command line: --mini-batch-size {example} (any divisor of "
            f"{batch}; the paper's 16384 fits --num-envs {paper.WORLD_COUNT})"
        ) from None
