"""Runs trained together in one simulation (:class:`~warpfall.ppo.concurrent.ConcurrentRunner`):
§IV-D's motivating experiment, the members of ``--all-clusters --concurrent`` and the three baselines
of ``--baselines``; and :func:`run_state`, the state of one run of a set.

The three baselines (``single-cluster-info``, ``single``, ``curriculum``; §IV-B..D) train **exactly
as alone** (:func:`train_baselines`): block ``b`` of the simulation draws the episodes that run
``b``'s own env would draw (the one seed they share, the world keys ``0..N-1`` in every block), each
run acts through its own networks and draws from its own RNG stream (the exact mode of
:class:`~warpfall.ppo.concurrent.ConcurrentRunner`). Their observation sizes differ: the
simulation appends the one-hot cluster id (``EnvConfig.num_clusters`` = k) to every world, and the
runs without it read the first 52 columns. The curriculum's block switches its pose boxes between
iterations, when the curriculum advances (:func:`~warpfall.study.training.curriculum.curriculum_callback`
with the block's ``apply``). On the CPU the three runs then compute bit for bit what they compute
alone (tests/study/test_baselines.py); on a GPU up to the float reordering of GPU atomics.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from warpfall import distributed, paper
from warpfall.ppo import TrainConfig
from warpfall.ppo.concurrent import ConcurrentRunner
from warpfall.sim.config import NUM_BASE_OBS, WORLD_OPTIONS
from warpfall.sim.env import FallEnv
from warpfall.sim.scenarios import pose_grid, random_pose_box
from warpfall.study.training.args import (
    BASELINE_MODES,
    CONFIG_FILE,
    POLICY_FILE,
    RUNS,
    TrainArgs,
    TrainError,
    check_args,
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
from warpfall.study.training.resolve import load_args_clustering, resolve_args
from warpfall.study.training.rundir import (
    check_policy_out,
    continue_run,
    env_config_from,
    final_checkpoint,
    finish,
    last_iteration,
    new_run,
    read_config,
)
from warpfall.study.training.scenario import pose_boxes
from warpfall.study.training.snapshots import attach as attach_snapshots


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
    :mod:`warpfall.study.training.variants`) trains every setting in each of these variants, all side by
    side, in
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
                iterations=args.iterations or paper.MOTIVATING_ITERATIONS,
                run_dir=base / f"{sub}single_j{joints}",
                policy_out=folder / f"{sub}single_j{joints}.pt",
            )
            resolved = resolve_args(one)
            runs.append((resolved, run_state(resolved, args.overwrite, "--motivating")))
            names.append(f"{sub}single_j{joints}")
    return train_concurrently(runs, names, "runs", "--motivating")


def train_baselines(args: TrainArgs) -> list[Path]:
    """``--baselines``: single-cluster-info, single and curriculum in one simulation of ``3 x
    num_envs`` worlds, each exactly as when trained alone (module docstring), with ``seed``.

    Run directories ``<run_dir>/<name>`` (default ``runs/<name>``, where a lone run goes: a run
    started here may be resumed alone, and the reverse); policy files ``<policy_out>/<name>.pt``
    (default: each run's ``policy_file.pt``). Running it again continues the three.
    """
    if distributed.dist_info(args.device).distributed:
        raise TrainError("--baselines runs the three baselines in one process; start it without torchrun")
    runs, names = baseline_runs(args)
    return train_concurrently(runs, names, "baselines", "--baselines", exact=True)


def baseline_runs(args: TrainArgs) -> tuple[list[tuple[TrainArgs, str]], list[str]]:
    """The three baselines' resolved arguments with their :func:`run_state`, and their names."""
    check_args(args)
    clustering = load_args_clustering(args)
    runs, names = [], []
    for mode in BASELINE_MODES:
        one = dataclasses.replace(args, baselines=False, mode=mode, run_dir=None, policy_out=None)
        resolved = resolve_args(one, clustering if uses_clustering(mode) else None)
        name = method_name(resolved)
        if args.run_dir is not None:
            resolved.run_dir = args.run_dir / name
        resolved.policy_out = (
            args.policy_out / f"{name}.pt" if args.policy_out is not None else resolved.run_dir / POLICY_FILE
        )
        runs.append((resolved, run_state(resolved, args.overwrite, "--baselines")))
        names.append(name)
    return runs, names


def baselines_runner(
    args: TrainArgs, num_steps_per_env: int | None = None, runner_options: dict[str, bool] | None = None
) -> ConcurrentRunner:
    """The fresh runner of ``--baselines`` in ``args.run_dir`` (overwritten), as training builds it:
    what the benchmark times (:mod:`warpfall.study.evaluation.bench`). ``num_steps_per_env``: another rollout
    length than Table I's 24 (a quick look on the CPU); ``runner_options``: ``RunnerConfig``'s speed
    options (``fused_adam``, ``graph_update``)."""
    runs, _ = baseline_runs(dataclasses.replace(args, overwrite=True))
    todo = [(m, a, "new") for m, (a, _) in enumerate(runs)]
    records = []
    for m, a, _ in todo:
        record = new_run(a, extra={"concurrent": {"members": len(todo), "block": m, "member": m}})
        if num_steps_per_env is not None:
            record["train"]["ppo"]["num_steps_per_env"] = num_steps_per_env
        record["train"]["runner"].update(runner_options or {})
        records.append(record)
    return build_concurrently(todo, records, exact=True, started=False)


def train_concurrently(
    runs: list[tuple[TrainArgs, str]], names: list[str], what: str, flag: str, exact: bool = False
) -> list[Path]:
    """Train the resolved runs ``runs`` (with their :func:`run_state`) together in one simulation of
    ``len(runs) x num_envs`` worlds (:class:`~warpfall.ppo.concurrent.ConcurrentRunner`), block ``b``
    drawing the poses of the ``b``-th unfinished run (:func:`pose_boxes`); returns every run's policy
    file. The runs must share their env settings but the seed, the episode rules and the cluster id
    (cluster members, single policies of different pose scenarios, the baselines). Each keeps its own
    run directory, checkpoints and policy file, as when trained alone (``exact``: bit for bit, see
    :func:`_learn_concurrently`); its ``config.json`` records ``"concurrent": {"members": n, "block": b,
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
    for _, a, _ in todo:  # every policy file first: no run directory is touched for a bad one
        check_policy_out(a)
    records = []
    for m, a, _ in todo:
        extra = {"concurrent": {"members": len(todo), "block": len(records), "member": m}}
        records.append(continue_run(a, extra=extra) if started else new_run(a, extra=extra))
    if started and all(last_iteration(a.run_dir) == a.iterations - 1 for _, a, _ in todo):
        log(f"{len(todo)} {what} have run their {root.iterations} iterations")  # e.g. a new, smaller total
    else:
        _learn_concurrently(todo, records, names, what, started, exact)
    for (_, a, _), record in zip(todo, records, strict=True):
        finish(a, record)
    return [a.policy_out for a, _ in runs]


def _learn_concurrently(
    todo: list[tuple[int, TrainArgs, str]],
    records: list[dict[str, Any]],
    names: list[str],
    what: str,
    started: bool,
    exact: bool = False,
) -> None:
    """The runs of :func:`train_concurrently` (:func:`build_concurrently`) trained to their
    ``iterations``."""
    root = todo[0][1]
    runner = build_concurrently(todo, records, exact, started, what)
    runs = [(a.run_dir, r) for (_, a, _), r in zip(todo, records, strict=True)]
    attach_snapshots(runner, runs, root.iterations, root.snapshots)
    B = len(todo)
    log(
        f"{B} {what} concurrently ({', '.join(names[m] for m, _, _ in todo)}): iterations "
        f"{runner.iteration}..{root.iterations - 1}, {B} x {root.num_envs} worlds on {root.device}"
    )
    try:
        runner.learn(root.iterations - runner.iteration)
    finally:
        runner.close()


def build_concurrently(
    todo: list[tuple[int, TrainArgs, str]],
    records: list[dict[str, Any]],
    exact: bool,
    started: bool,
    what: str = "runs",
) -> ConcurrentRunner:
    """The simulation of ``len(todo)`` blocks and its :class:`ConcurrentRunner`, resumed from the
    runs' checkpoints if ``started``, every curriculum in the scenario it had reached.

    The runs may differ in their :data:`WORLD_OPTIONS`, the seed, and whether they read the one-hot
    cluster id (``num_clusters`` 0 or the others' k). ``exact``: every block draws the episodes of
    a lone env (one seed, tiled world keys) and every run acts and draws as alone."""
    root = todo[0][1]
    cfgs = [env_config_from(r) for r in records]
    clusters = {c.num_clusters for c in cfgs} - {0}
    same = {k: getattr(cfgs[0], k) for k in WORLD_OPTIONS}
    shared = [dataclasses.replace(c, seed=0, num_clusters=0, **same) for c in cfgs]
    if any(c != shared[0] for c in shared) or len(clusters) > 1:
        raise TrainError(
            f"the {what} differ in env settings other than {WORLD_OPTIONS}, the seed and the cluster "
            "id; they cannot share one simulation"
        )
    if exact and len({c.seed for c in cfgs}) > 1:
        raise TrainError(f"the {what} have seeds {[c.seed for c in cfgs]}; trained as alone they need one")
    num_clusters = max(clusters, default=0)
    B, N = len(todo), root.num_envs
    env = FallEnv(
        dataclasses.replace(cfgs[0], world_count=B * N, seed=root.seed, num_clusters=num_clusters),
        device=root.device,
    )
    if exact:
        env.set_rng_keys(np.tile(np.arange(N, dtype=np.int32), B))  # block b's worlds draw as alone
    for r in records:
        if "cluster_labels" in r["scenario"]:
            env.set_cluster_lookup(pose_grid().values, np.asarray(r["scenario"]["cluster_labels"], np.int64))
    blocks = [pose_boxes(a, r["scenario"]) for (_, a, _), r in zip(todo, records, strict=True)]
    env.set_block_pose_boxes(blocks, symmetric=True)
    env.set_block_options([{k: getattr(c, k) for k in WORLD_OPTIONS} for c in cfgs])
    train_cfgs = [TrainConfig.from_dict(r["train"]) for r in records]
    curricula: dict[int, Curriculum] = {}
    extra_logs = []
    for b, ((_, a, _), cfg, tcfg) in enumerate(zip(todo, cfgs, train_cfgs, strict=True)):
        if a.mode != "curriculum":
            extra_logs.append(None)
            continue
        curricula[b] = Curriculum(
            a.curriculum_threshold,
            a.curriculum_max_iterations,
            settle_iterations(cfg, tcfg.ppo.num_steps_per_env),
        )

        def apply(stage: int, b: int = b) -> None:  # block b's boxes: this curriculum's scenario
            blocks[b] = random_pose_box(pose_grid(), stage)
            env.set_block_pose_boxes(blocks, symmetric=True)

        extra_logs.append(curriculum_callback(env, a.run_dir, curricula[b], apply=apply))
    runner = ConcurrentRunner(
        env,
        train_cfgs,
        [a.run_dir for _, a, _ in todo],
        device=env.device,
        num_obs=[NUM_BASE_OBS + c.num_clusters for c in cfgs],
        extra_logs=extra_logs,
        own_rng=exact,
        stack_networks=not exact,
    )
    if started:
        runner.resume()
        env.cfg.seed = root.seed + runner.iteration  # new episodes, not a replay
    for b, curriculum in curricula.items():  # as train_run: the scenario of the last checkpoint
        run_dir = todo[b][1].run_dir
        curriculum.transitions = load_curriculum(run_dir, runner.iteration - 1, curriculum).transitions
        blocks[b] = random_pose_box(pose_grid(), curriculum.scenario)
        save_curriculum(run_dir, curriculum)
    env.set_block_pose_boxes(blocks, symmetric=True)
    return runner
