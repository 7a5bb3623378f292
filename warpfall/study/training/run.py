"""Training of the paper's four methods (§III-A, §IV, Table I): the engine of ``train.py``.

Methods (``TrainArgs.mode``):

* ``cluster`` -- multi-policy approach (§IV-A): one policy per member ``K`` of the ``k``-cluster
  clustering (default ``k`` = the clustering's "medium" size, 12), 300 iterations each. Every reset
  draws one of the member's grid poses and uniform noise inside that pose's midpoint intervals.
* ``single-cluster-info`` -- one policy, every reset a uniform random 4-joint pose, the cluster id
  of its nearest grid pose appended to the observation as a ``k``-wide one-hot (§IV-B), 5200 its.
* ``single`` -- one policy, uniform random 4-joint poses, no cluster id (§IV-C), 5200 iterations.
  ``randomized_joints`` < 4 draws only the first joints (the rest at 0): §IV-D's motivating
  experiment (500 iterations with 1 joint against 4), named ``single_j<N>``. ``motivating`` trains
  both settings of that experiment together (:func:`train_motivating`).
* ``curriculum`` -- one policy over scenarios 1..4 that randomise the first 1..4 pose joints (§IV-D),
  5200 iterations; see :class:`Curriculum` for the switching rule and its threshold.

``finetune`` (``--finetune RUN_DIR``, a finished ``--distill`` run's directory) is the ``single``
method's PPO started from that student's network (:mod:`~warpfall.study.training.finetune`), named
``student_ft``.

The paper counts PPO iterations as "episodes"; here they are iterations of 24 steps per env.
Poses are always symmetric (the left arm mirrors the right).

Names (:func:`method_name`): ``multi/cluster_<K>``, ``single_cluster_info``, ``single``,
``curriculum`` (``_k<k>`` appended for another ``k`` than 12). Run directory (``runs/<name>`` by
default): ``config.json`` (the resolved :class:`TrainArgs`, the scenario data,
:class:`~warpfall.sim.config.EnvConfig`, :class:`~warpfall.ppo.TrainConfig`, the model id and
provenance), the runner's ``model_<it>.pt`` checkpoints (``it`` counted from 0, so a run of ``n``
iterations ends with ``model_<n-1>.pt``) and TensorBoard events, ``curriculum.json`` (curriculum
only), ``policy_<it>.pt`` (``--snapshots``: the policy at fractions of the run,
:mod:`~warpfall.study.training.snapshots`), and after training ``policy.pt`` (TorchScript) and
``policy.onnx``. The policy file (:func:`write_policy_file`) goes to ``<run_dir>/policy_file.pt``
(``<run_dir>/policies/`` for a set), never into the committed ``policies/`` unless ``--policy-out``
says so; ``--all-clusters`` adds ``manifest.json`` to its folder: the layout ``evaluate.py`` reads
(``policies/multi/``).

Resuming (``--resume RUN_DIR``) takes every setting from ``RUN_DIR/config.json``. Only
``--iterations`` (a new total), ``--device``, ``--save-interval``, ``--policy-out``,
``--snapshots`` and ``--graph-update`` (float rounding only) may change;
any other flag whose value differs from the stored one is refused (exit code 2), a flag repeating the
stored value is accepted. The resumed env is reseeded with ``seed + first iteration`` so that
its episodes do not replay the random stream of the first iterations (the runner's RNG states are
restored from the checkpoint).

Errors a user can cause raise :class:`TrainError` (or one of :data:`USER_ERRORS`); ``train.py``
prints them and exits with code 2.

Several processes (``torchrun --nproc-per-node N train.py ...``, :mod:`warpfall.distributed`):
``--all-clusters`` splits the members over the ranks (round-robin), each rank training its members
exactly as a sequential run does, and rank 0 writes the manifest after a barrier; every other
method trains data-parallel (one policy, ``N x num_envs`` worlds, env seed ``seed + rank *
RANK_SEED_STRIDE``, gradients and KL averaged), rank 0 alone writing the run directory and the
policy file. A data-parallel ``config.json`` records ``world_size``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from warpfall import distributed
from warpfall.ppo import (
    CheckpointError,
    OnPolicyRunner,
    TorchDistributed,
    TrainConfig,
)
from warpfall.ppo.parallel import RANK_SEED_STRIDE
from warpfall.sim.robot import ModelFileError
from warpfall.study.clustering import Clustering, ClusteringFileError, UnknownClusterError
from warpfall.study.training.args import (
    TrainArgs,
    TrainError,
    TrainingInterrupted,
    check_args,
    default_run_dir,
    log,
    method_name,
    new_args_from_cli,
    refuse_changes,
)
from warpfall.study.training.curriculum import (
    Curriculum,
    curriculum_callback,
    load_curriculum,
    save_curriculum,
    settle_iterations,
)
from warpfall.study.training.finetune import resolve_finetune_args, start_from_student
from warpfall.study.training.resolve import load_args_clustering, resolve_args, train_device
from warpfall.study.training.rundir import (
    continue_run,
    env_config_from,
    finish,
    last_iteration,
    new_run,
    read_config,
    write_manifest,
)
from warpfall.study.training.scenario import apply_scenario, make_env
from warpfall.study.training.snapshots import attach as attach_snapshots
from warpfall.study.training.together import run_state, train_baselines, train_concurrently, train_motivating

USER_ERRORS = (TrainError, ClusteringFileError, UnknownClusterError, CheckpointError, ModelFileError)
"""Errors that ``train.py`` reports as ``error: <message>`` with exit code 2 (no traceback)."""


def args_from_cli(given: dict[str, Any]) -> TrainArgs:
    """:class:`TrainArgs` from the flags given on the command line (absent flags are not keys).

    ``resume`` holds the run directory to resume; the stored config is used, see :func:`resume_args`.
    """
    given = dict(given)
    resume_dir = given.pop("resume", None)
    if resume_dir is None:
        return new_args_from_cli(given)
    if given.get("cluster") is not None or given.get("all_clusters"):
        given.setdefault("mode", "cluster")
    if (
        given.get("motivating")
        or given.get("baselines")
        or given.get("distill") is not None
        or given.get("finetune") is not None  # a stored fine-tune's mode
    ):
        given.setdefault("mode", "single")
    run_dir = given.pop("run_dir", None)
    if run_dir is not None and Path(run_dir) != Path(resume_dir):
        raise TrainError(f"--run-dir {run_dir} contradicts --resume {resume_dir}; give only --resume")
    return resume_args(Path(resume_dir), given)


def resume_args(run_dir: Path, overrides: dict[str, Any]) -> TrainArgs:
    """The stored :class:`TrainArgs` of ``run_dir`` with the allowed ``overrides`` applied."""
    stored = TrainArgs.from_json(read_config(run_dir)["train_args"])
    wanted = dataclasses.replace(stored, **overrides)
    refuse_changes(stored, wanted, f"--resume {run_dir}")
    if "policy_out" not in overrides and stored.policy_out is not None and stored.run_dir is not None:
        # a policy file inside the run directory moves with it (a copied run writes into the copy)
        if stored.policy_out.is_relative_to(stored.run_dir):
            wanted.policy_out = run_dir / stored.policy_out.relative_to(stored.run_dir)
    return dataclasses.replace(wanted, run_dir=run_dir, resume=True, overwrite=False)


# ---------------------------------------------------------------------------- training


def train(args: TrainArgs) -> list[Path]:
    """Train what ``args`` asks for; returns the policy file(s) written.

    Under ``torchrun`` with several processes, ``--all-clusters`` splits the members over the ranks
    and every other method trains data-parallel (see the module docstring).
    """
    if args.distill is not None:
        from warpfall.study.training.distill import train_distill  # the DAgger runner only here

        return [train_distill(args)]
    if args.all_clusters or args.motivating or args.baselines:
        try:
            if args.baselines:
                return train_baselines(args)
            return train_all_clusters(args) if args.all_clusters else train_motivating(args)
        except TrainingInterrupted:
            raise
        except KeyboardInterrupt as exc:  # a set resumes every unfinished run by itself
            raise TrainingInterrupted("the same command again (it resumes every unfinished run)") from exc
    owns_group = not distributed.active()
    info = distributed.init_distributed(args.device)  # no-op in a single process
    if info.distributed:
        args = dataclasses.replace(args, device=info.device)
    with distributed.owned_group(owns_group):  # on success, every rank done (rank 0 exported) first
        if args.resume:  # the stored arguments are resolved already; only the device may be new
            check_args(args)
            return [
                train_run(dataclasses.replace(args, device=train_device(args.device)), fresh=False, info=info)
            ]
        if args.finetune is not None:  # PPO from a distilled student (training.finetune)
            resolved, extra = resolve_finetune_args(args)
            return [train_run(resolved, fresh=True, info=info, extra=extra)]
        return [train_run(resolve_args(args), fresh=True, info=info)]


def train_all_clusters(args: TrainArgs) -> list[Path]:
    """Every member ``K`` of the clustering in turn: ``<run_dir>/cluster_<K>``, seed ``seed + K``.

    A finished member (final checkpoint and policy file there) is skipped unless ``overwrite``; a
    started one is resumed, provided its stored settings are the ones asked for now. The policy
    files go to one folder, ``policy_out`` (default ``policies/multi``, or ``<run_dir>/policies``
    for a given ``run_dir``), as ``cluster_<K>.pt`` with a ``manifest.json`` written at the end.

    Under ``torchrun``, rank ``r`` of ``W`` trains the members ``r, r + W, ...``
    (:func:`warpfall.distributed.split_members`) on ``cuda:LOCAL_RANK`` (or the CPU), each as an
    independent single-process training (no collectives), so every member equals a sequential run's;
    rank 0 writes the manifest after every rank has finished (barrier + gather).
    """
    info = distributed.dist_info(args.device)
    if info.distributed:
        if args.concurrent:
            raise TrainError("--concurrent runs every member in one process; start it without torchrun")
        args = dataclasses.replace(args, device=info.device)
        distributed.select_device(info)
    check_args(args)
    clustering = load_args_clustering(args)
    root = resolve_args(args, clustering)
    folder = args.policy_out or (args.run_dir or default_run_dir(root)) / "policies"
    if args.concurrent:
        policies = train_members_concurrently(args, root, clustering, folder)
        log(f"multi-policy set: {write_manifest(folder, root.k)}")
        return policies
    policies = []
    members = distributed.split_members(root.k, info.world_size, info.rank)
    if info.distributed:
        log(f"members {members} of {root.k} on {root.device}", every_rank=True)
    for member in members:
        resolved, state = member_run(args, root, clustering, folder, member)
        if state == "finished":
            log(f"cluster {member}/{root.k}: finished, skipped ({resolved.run_dir})", every_rank=True)
            policies.append(resolved.policy_out)
            continue
        started = state == "started"
        log(
            f"cluster {member}/{root.k}: {'resuming' if started else 'training'} in {resolved.run_dir}",
            every_rank=True,
        )
        policies.append(train_run(dataclasses.replace(resolved, resume=started), fresh=not started))
    if not info.distributed:
        log(f"multi-policy set: {write_manifest(folder, root.k)}")
        return policies
    # The process group only now (the normaliser all-reduces under any group): barrier + gather.
    owns_group = not distributed.active()
    distributed.init_distributed(args.device, timeout=distributed.MEMBERS_TIMEOUT)
    with distributed.owned_group(owns_group):  # on success, after rank 0 wrote the manifest
        gathered = distributed.gather_to_main(dict(zip(members, policies, strict=True)))
        if info.is_main:
            done = {m: p for part in gathered for m, p in part.items()}
            if sorted(done) != list(range(root.k)):
                raise TrainError(f"--all-clusters: members {sorted(set(range(root.k)) - set(done))} missing")
            policies = [done[m] for m in range(root.k)]
            log(f"multi-policy set: {write_manifest(folder, root.k)}")
    return policies


def member_run(
    args: TrainArgs, root: TrainArgs, clustering: Clustering, folder: Path, member: int
) -> tuple[TrainArgs, str]:
    """Member ``member``'s resolved arguments (seed ``seed + member``, ``<run_dir>/cluster_<member>``,
    ``<folder>/cluster_<member>.pt``) and its state: ``"new"``, ``"started"`` or ``"finished"``."""
    member_args = dataclasses.replace(
        root,
        all_clusters=False,
        concurrent=False,
        cluster=member,
        seed=args.seed + member,
        run_dir=None if args.run_dir is None else args.run_dir / f"cluster_{member}",
        policy_out=folder / f"cluster_{member}.pt",
    )
    resolved = resolve_args(member_args, clustering)
    return resolved, run_state(resolved, args.overwrite, "--all-clusters")


def train_members_concurrently(
    args: TrainArgs, root: TrainArgs, clustering: Clustering, folder: Path
) -> list[Path]:
    """``--all-clusters --concurrent``: the ``k`` members in one simulation of ``k x num_envs``
    worlds (:func:`train_concurrently`), block ``K`` drawing member ``K``'s poses."""
    runs = [member_run(args, root, clustering, folder, m) for m in range(root.k)]
    return train_concurrently(runs, [f"member {m}" for m in range(root.k)], "members", "--concurrent")


def train_run(
    args: TrainArgs,
    fresh: bool,
    info: distributed.DistInfo | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Train one resolved run (fresh or resumed) to ``args.iterations``; returns its policy file.

    ``info`` with several ranks (and their process group): data-parallel training, rank 0 writing
    the run directory and the policy file, rank ``r`` simulating with ``seed + r * RANK_SEED_STRIDE``.
    ``extra``: entries of a new run's ``config.json`` (:func:`new_run`); a record with ``finetune``
    starts from that student when the run has no checkpoint yet.
    """
    info = info or distributed.DistInfo()
    dp = info.distributed  # --- data-parallel
    record = distributed.run_on_main(new_run if fresh else continue_run, args, info.world_size, extra)
    if last_iteration(args.run_dir) == args.iterations - 1:
        log(f"{args.run_dir} has finished its {args.iterations} iterations")
        return distributed.run_on_main(finish, args, record)
    if not fresh and last_iteration(args.run_dir) < 0:
        log(f"{args.run_dir} has no checkpoint yet: starting at iteration 0 with its stored config")
    seed_offset = info.rank * RANK_SEED_STRIDE  # 0 in a single process
    scenario, env_cfg = record["scenario"], env_config_from(record)
    env_cfg = dataclasses.replace(env_cfg, seed=env_cfg.seed + seed_offset)
    train_cfg = TrainConfig.from_dict(record["train"])
    env = make_env(args, env_cfg, scenario)
    curriculum = Curriculum(
        args.curriculum_threshold,
        args.curriculum_max_iterations,
        settle_iterations(env_cfg, train_cfg.ppo.num_steps_per_env),
    )
    extra_log = curriculum_callback(env, args.run_dir, curriculum, dp) if args.mode == "curriculum" else None
    runner = OnPolicyRunner(
        env,
        train_cfg,
        run_dir=args.run_dir,
        device=env.device,
        extra_log=extra_log,
        data_parallel=TorchDistributed() if dp else False,
    )  # the group of train()
    if last_iteration(args.run_dir) >= 0:
        log(f"resuming from {runner.resume(args.run_dir)}")
        env.cfg.seed = args.seed + runner.iteration + seed_offset  # new episodes, not a replay
    elif "finetune" in record:
        start = start_from_student(runner, record["finetune"])
        log(f"starting from the student {start}, action noise σ = {record['finetune']['noise_std']:g}")
    if args.mode == "curriculum":
        curriculum.transitions = load_curriculum(args.run_dir, runner.iteration - 1, curriculum).transitions
        apply_scenario(env, args, scenario, curriculum.scenario)
        distributed.run_on_main(save_curriculum, args.run_dir, curriculum)
    attach_snapshots(runner, [(args.run_dir, record)], args.iterations, args.snapshots, main=info.is_main)
    log(
        f"{method_name(args)}: iterations {runner.iteration}..{args.iterations - 1} with {args.num_envs} "
        f"envs on {args.device} -> {args.run_dir}"
    )
    learn_to_the_end(runner, args)
    return distributed.run_on_main(finish, args, record)


def learn_to_the_end(runner, args: TrainArgs) -> None:
    """``runner.learn`` up to ``args.iterations``; Ctrl-C after a checkpoint names the command that
    continues the run (:class:`TrainingInterrupted`), and the writer is closed whatever happens."""
    try:
        runner.learn(args.iterations - runner.iteration)
    except KeyboardInterrupt as exc:
        if last_iteration(args.run_dir) < 0:
            raise
        raise TrainingInterrupted(f"`python train.py --resume {args.run_dir}`") from exc
    finally:
        runner.close()
