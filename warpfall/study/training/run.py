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

The paper counts PPO iterations as "episodes"; here they are iterations of 24 steps per env.
Poses are always symmetric (the left arm mirrors the right).

Names (:func:`method_name`): ``multi/cluster_<K>``, ``single_cluster_info``, ``single``,
``curriculum`` (``_k<k>`` appended for another ``k`` than 12). Run directory (``runs/<name>`` by
default): ``config.json`` (the resolved :class:`TrainArgs`, the scenario data,
:class:`~warpfall.sim.config.EnvConfig`, :class:`~warpfall.ppo.TrainConfig`, the model id and
provenance), the runner's ``model_<it>.pt`` checkpoints (``it`` counted from 0, so a run of ``n``
iterations ends with ``model_<n-1>.pt``) and TensorBoard events, ``curriculum.json`` (curriculum
only), and after training ``policy.pt`` (TorchScript) and ``policy.onnx``. The policy file
(:func:`write_policy_file`) goes to ``<run_dir>/policy_file.pt`` (``<run_dir>/policies/`` for a
set), never into the committed ``policies/`` unless ``--policy-out`` says so; ``--all-clusters`` adds
``manifest.json`` to its folder: the layout ``evaluate.py`` reads (``policies/multi/``).

Resuming (``--resume RUN_DIR``) takes every setting from ``RUN_DIR/config.json``. Only
``--iterations`` (a new total), ``--device``, ``--save-interval`` and ``--policy-out`` may change;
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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from warpfall import distributed
from warpfall.ppo import (
    CheckpointError,
    OnPolicyRunner,
    TorchDistributed,
    TrainConfig,
    find_latest_checkpoint,
    read_checkpoint,
)
from warpfall.ppo.concurrent import ConcurrentRunner
from warpfall.ppo.parallel import RANK_SEED_STRIDE
from warpfall.provenance import provenance
from warpfall.sim import robot
from warpfall.sim.config import WORLD_OPTIONS
from warpfall.sim.env import FallEnv
from warpfall.sim.robot import ModelFileError
from warpfall.study.clustering import Clustering, ClusteringFileError, UnknownClusterError
from warpfall.study.training.args import (
    CONFIG_FILE,
    MODES,
    MOTIVATING_ITERATIONS,
    RESUMABLE,
    RUNS,
    TrainArgs,
    TrainError,
    TrainingInterrupted,
    check_args,
    jsonable,
    log,
    method_name,
    refuse_changes,
    uses_clustering,
)
from warpfall.study.training.curriculum import (
    Curriculum,
    curriculum_callback,
    load_curriculum,
    save_curriculum,
    settle_iterations,
)
from warpfall.study.training.resolve import load_args_clustering, resolve_args, train_device
from warpfall.study.training.rundir import (
    config_record,
    env_config_from,
    final_checkpoint,
    finish,
    last_iteration,
    prepare_run_dir,
    read_config,
    write_config,
    write_manifest,
)
from warpfall.study.training.scenario import apply_scenario, make_env, pose_boxes, run_configs, scenario_data

USER_ERRORS = (TrainError, ClusteringFileError, UnknownClusterError, CheckpointError, ModelFileError)
"""Errors that ``train.py`` reports as ``error: <message>`` with exit code 2 (no traceback)."""


def args_from_cli(given: dict[str, Any]) -> TrainArgs:
    """:class:`TrainArgs` from the flags given on the command line (absent flags are not keys).

    ``resume`` holds the run directory to resume; the stored config is used, see :func:`resume_args`.
    """
    given = dict(given)
    if given.get("cluster") is not None or given.get("all_clusters"):
        given.setdefault("mode", "cluster")
    if given.get("motivating"):
        given.setdefault("mode", "single")
    resume_dir = given.pop("resume", None)
    if resume_dir is None:
        if "mode" not in given:
            raise TrainError(
                "choose a method: --cluster K, --all-clusters or --mode "
                f"{{{','.join(MODES[1:])}}} (or --resume RUN_DIR)"
            )
        return TrainArgs(**given)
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
    if args.all_clusters or args.motivating:
        try:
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
    folder = args.policy_out or (args.run_dir or RUNS / method_name(root)) / "policies"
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


def run_state(resolved: TrainArgs, overwrite: bool, context: str) -> str:
    """``"new"``, ``"started"`` or ``"finished"``: the state of one run of a set in its run directory
    (a started one must have the settings asked for now, else :class:`TrainError`)."""
    if not (resolved.run_dir / CONFIG_FILE).is_file() or overwrite:
        return "new"
    stored = TrainArgs.from_json(read_config(resolved.run_dir)["train_args"])
    refuse_changes(stored, resolved, f"{context}: {resolved.run_dir}")
    if final_checkpoint(resolved).is_file() and resolved.policy_out.is_file():
        return "finished"
    return "started"


def train_members_concurrently(
    args: TrainArgs, root: TrainArgs, clustering: Clustering, folder: Path
) -> list[Path]:
    """``--all-clusters --concurrent``: the ``k`` members in one simulation of ``k x num_envs``
    worlds (:func:`train_concurrently`), block ``K`` drawing member ``K``'s poses."""
    runs = [member_run(args, root, clustering, folder, m) for m in range(root.k)]
    return train_concurrently(runs, [f"member {m}" for m in range(root.k)], "members", "--concurrent")


def train_motivating(args: TrainArgs) -> list[Path]:
    """§IV-D's motivating experiment: the single policy with only the first pose joint randomised
    (``single_j1``) and with all four (``single_j4``), 500 iterations each by default, trained
    together in one simulation of ``2 x num_envs`` worlds (:func:`train_concurrently`), both with
    ``seed``, so that they start from the same weights and differ only in their poses.

    Run directories ``<run_dir>/single_j<N>`` (default ``runs/motivating``); policy files
    ``<policy_out>/single_j<N>.pt`` (default ``<run_dir>/policies``; ``--policy-out
    policies/motivating`` replaces the committed ones). Running it again continues both runs from
    their checkpoints.
    ``motivating_joints`` picks some of the two settings. ``variants`` (the learning ablation,
    :mod:`warpfall.study.variants`) trains every setting in each of these variants, all side by side, in
    ``<run_dir>/<variant>/single_j<N>`` with policy files ``<policy_out>/<variant>/single_j<N>.pt``.
    """
    if distributed.dist_info(args.device).distributed:
        raise TrainError("--motivating runs both settings in one process; start it without torchrun")
    check_args(args)
    base = args.run_dir or RUNS / "motivating"
    folder = args.policy_out or base / "policies"
    runs, names = [], []
    for variant in args.variants or (args.variant,):
        sub = "" if args.variants is None else f"{variant}/"
        for joints in args.motivating_joints:
            one = dataclasses.replace(
                args,
                motivating=False,
                randomized_joints=joints,
                variant=variant,
                variants=None,
                iterations=args.iterations or MOTIVATING_ITERATIONS,
                run_dir=base / f"{sub}single_j{joints}",
                policy_out=folder / f"{sub}single_j{joints}.pt",
            )
            resolved = resolve_args(one)
            runs.append((resolved, run_state(resolved, args.overwrite, "--motivating")))
            names.append(f"{sub}single_j{joints}")
    return train_concurrently(runs, names, "runs", "--motivating")


def train_concurrently(
    runs: list[tuple[TrainArgs, str]], names: list[str], what: str, flag: str
) -> list[Path]:
    """Train the resolved runs ``runs`` (with their :func:`run_state`) together in one simulation of
    ``len(runs) x num_envs`` worlds (:class:`~warpfall.ppo.concurrent.ConcurrentRunner`), block ``b``
    drawing the poses of the ``b``-th unfinished run (:func:`pose_boxes`); returns every run's policy
    file. The runs must share their env settings but the seed (cluster members, or single policies
    of different pose scenarios). Each keeps its own run directory, checkpoints and policy file, as
    when trained alone; its ``config.json`` records ``"concurrent": {"members": n, "block": b,
    "member": m}`` (``m``: its index in ``runs``). Finished runs are skipped; the unfinished ones
    resume together when all have started (they then stand at the same checkpoint).
    """
    todo = [(m, a, state) for m, (a, state) in enumerate(runs) if state != "finished"]
    if not todo:
        log(f"all {len(runs)} {what} have finished")
        return [a.policy_out for a, _ in runs]
    states = {state for _, _, state in todo}
    if len(states) > 1:
        raise TrainError(
            f"{flag}: some unfinished {what} have started and others not "
            f"({[names[m] for m, _, s in todo if s == 'started']} started); continue them "
            "one by one, or pass --overwrite"
        )
    started = states == {"started"}
    root = todo[0][1]
    records = []
    for m, a, _ in todo:
        extra = {"concurrent": {"members": len(todo), "block": len(records), "member": m}}
        records.append(continue_run(a, extra=extra) if started else new_run(a, extra=extra))
    if started and all(last_iteration(a.run_dir) == a.iterations - 1 for _, a, _ in todo):
        log(f"{len(todo)} {what} have run their {root.iterations} iterations")  # e.g. a new, smaller total
    else:
        _learn_concurrently(todo, records, names, what, started)
    for (_, a, _), record in zip(todo, records, strict=True):
        finish(a, record)
    return [a.policy_out for a, _ in runs]


def _learn_concurrently(
    todo: list[tuple[int, TrainArgs, str]],
    records: list[dict[str, Any]],
    names: list[str],
    what: str,
    started: bool,
) -> None:
    """The simulation of ``len(todo)`` blocks and the runners of :func:`train_concurrently`, trained
    (or resumed, ``started``) to the runs' ``iterations``."""
    root = todo[0][1]
    cfgs = [env_config_from(r) for r in records]
    shared = [dataclasses.replace(c, seed=0, **{k: getattr(cfgs[0], k) for k in WORLD_OPTIONS}) for c in cfgs]
    if any(c != shared[0] for c in shared):
        raise TrainError(
            f"the {what} differ in env settings other than {WORLD_OPTIONS} and the seed; "
            "they cannot share one simulation"
        )
    env_cfg = dataclasses.replace(cfgs[0], world_count=len(todo) * root.num_envs, seed=root.seed)
    env = FallEnv(env_cfg, device=root.device)
    blocks = [pose_boxes(a, r["scenario"]) for (_, a, _), r in zip(todo, records, strict=True)]
    env.set_block_pose_boxes(blocks, symmetric=True)
    env.set_block_options([{k: getattr(c, k) for k in WORLD_OPTIONS} for c in cfgs])
    runner = ConcurrentRunner(
        env,
        [TrainConfig.from_dict(r["train"]) for r in records],
        [a.run_dir for _, a, _ in todo],
        device=env.device,
    )
    if started:
        runner.resume()
        env.cfg.seed = root.seed + runner.iteration  # new episodes, not a replay
    log(
        f"{len(todo)} {what} concurrently ({', '.join(names[m] for m, _, _ in todo)}): iterations "
        f"{runner.iteration}..{root.iterations - 1}, {len(todo)} x {root.num_envs} worlds on {root.device}"
    )
    try:
        runner.learn(root.iterations - runner.iteration)
    finally:
        runner.close()


def train_run(args: TrainArgs, fresh: bool, info: distributed.DistInfo | None = None) -> Path:
    """Train one resolved run (fresh or resumed) to ``args.iterations``; returns its policy file.

    ``info`` with several ranks (and their process group): data-parallel training, rank 0 writing
    the run directory and the policy file, rank ``r`` simulating with ``seed + r * RANK_SEED_STRIDE``.
    """
    info = info or distributed.DistInfo()
    dp = info.distributed  # --- data-parallel (issue 7)
    record = distributed.run_on_main(new_run if fresh else continue_run, args, info.world_size)
    if last_iteration(args.run_dir) == args.iterations - 1:
        log(f"{args.run_dir} has finished its {args.iterations} iterations")
        return distributed.run_on_main(finish, args, record)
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
    if args.mode == "curriculum":
        curriculum.transitions = load_curriculum(args.run_dir, runner.iteration - 1, curriculum).transitions
        apply_scenario(env, args, scenario, curriculum.scenario)
        distributed.run_on_main(save_curriculum, args.run_dir, curriculum)
    log(
        f"{method_name(args)}: iterations {runner.iteration}..{args.iterations - 1} with {args.num_envs} "
        f"envs on {args.device} -> {args.run_dir}"
    )
    try:
        runner.learn(args.iterations - runner.iteration)
    except KeyboardInterrupt as exc:
        if last_iteration(args.run_dir) < 0:
            raise
        raise TrainingInterrupted(f"`python train.py --resume {args.run_dir}`") from exc
    finally:
        runner.close()
    return distributed.run_on_main(finish, args, record)


def new_run(args: TrainArgs, world_size: int = 1, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Everything checked, then a fresh run directory with its ``config.json``; returns the record.

    ``world_size`` > 1 (data-parallel ranks) is recorded as ``world_size``; ``extra`` entries are
    added to the record (a concurrent run's ``concurrent``).
    """
    clustering = load_args_clustering(args) if uses_clustering(args.mode) else None
    scenario = scenario_data(args, clustering)
    record = config_record(args, scenario, *run_configs(args))
    if world_size > 1:
        record["world_size"] = world_size
    record.update(extra or {})
    prepare_run_dir(args.run_dir, args.overwrite)
    write_config(args.run_dir, record)
    return record


def continue_run(
    args: TrainArgs, world_size: int = 1, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The stored record of a run to resume, updated with the resumable settings of ``args`` and
    the ``extra`` entries (written only when something changed).

    A data-parallel run may be resumed with another number of ranks (``world_size``): a warning only.
    """
    record = read_config(args.run_dir)
    if last_iteration(args.run_dir) >= 0:  # a bad checkpoint is refused before config.json changes
        read_checkpoint(find_latest_checkpoint(args.run_dir))
    stored_ranks = record.get("world_size", 1)
    if stored_ranks != world_size:
        log(
            f"warning: {args.run_dir} was trained with {stored_ranks} process(es), now {world_size}: each "
            f"update sees {world_size} x {args.num_envs} worlds, not {stored_ranks} x {args.num_envs}"
        )
    if record["model_id"] != robot.model_id():
        raise TrainError(
            f"{args.run_dir} was trained on robot model {record['model_id']} but "
            f"models/miroki.usda is now {robot.model_id()}; start a new run"
        )
    last = last_iteration(args.run_dir)
    if last > args.iterations - 1:
        raise TrainError(
            f"{args.run_dir} has run {last + 1} iterations, more than --iterations "
            f"{args.iterations}; pass a larger --iterations"
        )
    changed = any(record.get(key) != value for key, value in (extra or {}).items())
    record.update(extra or {})
    if last < args.iterations - 1 or record["train_args"]["iterations"] != args.iterations:
        # a new total (also one that ends the run at its last checkpoint) is recorded
        runner = dict(
            record["train"]["runner"],
            max_iterations=args.iterations,
            save_interval=args.save_interval,
            device=args.device,
        )
        record["train"] = dict(record["train"], runner=runner)
        record["train_args"].update({k: jsonable(getattr(args, k)) for k in RESUMABLE})
        record["resumes"].append(
            provenance(args.device)
            if world_size == 1
            else {**provenance(args.device), "world_size": world_size}
        )
        if world_size > 1 or "world_size" in record:
            record["world_size"] = world_size
        changed = True
    if changed:
        write_config(args.run_dir, record)
    return record
