"""Benchmark: physics world-steps/s (arms still and moving), PPO iterations alone and in sets, GPU
memory, and the GPU time of the paper's whole study.

    python -m warpfall.study.evaluation.bench --worlds 1024 4096 8192            # on the GPU
    python -m warpfall.study.evaluation.bench --worlds 4096 --members --baselines  # + the concurrent sets
    python -m warpfall.study.evaluation.bench --worlds 16 --device cpu --steps 4  # a look on the CPU

For each world count it times ``--steps`` control steps (16 physics substeps each, ground contact,
damage kernels, reset and observation kernels included) eagerly and as a CUDA graph with zero
actions (``physics_world_steps_per_s``) and, graph only, with a seeded stream of uniform random
actions in ``[-1, 1]`` drawn before the timing, so that the arms move as in training
(``moving_physics_world_steps_per_s``). Then ``--ppo-iterations`` PPO iterations (24 steps x worlds,
paper Table I; the policy's actions) split into collection and learning (``ppo_iteration_s``);
with ``--members [K]`` the K = 12 members of a clustering in one simulation of K x worlds
(``members_iteration_s``, collection + every member's update, ``train.py --all-clusters
--concurrent``), with ``--baselines`` the three baselines in one simulation of 3 x worlds
(``baselines_iteration_s``, ``train.py --baselines``, built by the same code). Each timing is the
median after one warm-up iteration.

``study_gpu_hours`` (:func:`study_gpu_hours`) is the paper's budget at the measured rates::

    hours = (300 x T_members + 5200 x T_baselines) / 3600

300 iterations per member (§IV-A), all 12 per iteration ``T_members``; 5200 iterations of the
three baselines, all three per iteration ``T_baselines``. The curriculum counts its 5200 like the
others: scenarios 1-3 take at most 1200 iterations each (``CURRICULUM_MAX_ITERATIONS``), scenario 4
the rest, so its total is 5200 whatever its switching. Without ``--members`` (``--baselines``),
``T_members = 12 x ppo_iteration_s`` (``T_baselines = 3 x ppo_iteration_s``): one run after the
other; a set of K != 12 members counts ``12 / K x members_iteration_s``. Start-up, evaluation and
exports are not counted.

``--checked-sampler`` times everything with the sampler of before the collection lost its host
syncs: ``torch.normal(mean, std)``, which reads ``std.min()`` back to the host twice per call (2 per
run and control step); run the bench with and without it in one call for the before/after.

It prints a table and, with ``--out``, writes ``bench.json`` (one row per world count and mode) and
``bench.md`` with the GPU, commit and command. Figures are measured, never stored.

Torch and the simulator are imported inside the functions that time, so that ``--help`` and a bad
value answer before either loads.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from contextlib import contextmanager, nullcontext
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from warpfall import paper
from warpfall.committed import refuse_to_replace
from warpfall.io import atomic_write_text
from warpfall.provenance import device_name, git_commit
from warpfall.sim.config import EnvConfig
from warpfall.study.evaluation.bench_tables import bench_markdown, summary_line
from warpfall.study.evaluation.variants import BASELINE, parse_variants
from warpfall.study.training.args import (
    DEFAULT_CLUSTERING,
)

if TYPE_CHECKING:
    import torch

    from warpfall.sim.env import FallEnv

SETS = ("members", "baselines")
SPLIT = ("collection_s", "learning_s", "physics_s")
"""The concurrent sets, and the parts of their iteration written as ``<set>_<part>`` (the whole is
``<set>_iteration_s``): the collection, the members' updates, and the physics of the collection
alone (its control steps with moving arms), which bounds the collection from below."""


@contextmanager
def checked_sampler():
    """Within the block, the PPO draws its actions with ``torch.normal(mean, std)`` (its ``std >= 0``
    check syncs the host twice per call) instead of :func:`warpfall.ppo.model.sample_gaussian`,
    which gives the same numbers without the check: the "before" of the host-sync change."""
    import torch

    from warpfall.ppo import algorithm, model

    def torch_normal(mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.normal(mean, std.expand_as(mean))

    saved = (algorithm.sample_gaussian, model.sample_gaussian)
    algorithm.sample_gaussian = model.sample_gaussian = torch_normal
    try:
        yield
    finally:
        algorithm.sample_gaussian, model.sample_gaussian = saved


def _sync(device: str) -> None:
    import torch
    import warp as wp

    if device.startswith("cuda"):
        wp.synchronize_device(device)
        torch.cuda.synchronize(device)


def step_times(env: FallEnv, stream: list[torch.Tensor]) -> list[float]:
    """Seconds of each control step of ``stream[1:]`` from a reset, in order, after a warm-up step
    with ``stream[0]`` that compiles the kernels and captures the graph."""
    env.reset()
    env.step(stream[0])
    times = []
    for actions in stream[1:]:
        _sync(env.wp_device)
        t0 = time.perf_counter()
        env.step(actions)
        _sync(env.wp_device)
        times.append(time.perf_counter() - t0)
    return times


def time_action_stream(env: FallEnv, stream: list[torch.Tensor]) -> float:
    """Seconds per control step: the median of :func:`step_times`."""
    return statistics.median(step_times(env, stream))


def zero_action_stream(env: FallEnv, steps: int) -> list[torch.Tensor]:
    """``steps`` control steps of zero actions (the arms hold their targets)."""
    import torch

    return [torch.zeros(env.world_count, env.num_actions, device=env.device)] * steps


def moving_action_stream(env: FallEnv, steps: int, seed: int = 0) -> list[torch.Tensor]:
    """``steps`` control steps of actions that keep the arms moving: uniform random in ``[-1, 1]``,
    ``(world_count, num_actions)`` each, from a ``seed``-ed CPU generator (the same on any device)."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    return [
        (2.0 * torch.rand(env.world_count, env.num_actions, generator=gen) - 1.0).to(env.device)
        for _ in range(steps)
    ]


def time_moving_steps(env: FallEnv, steps: int, seed: int = 0) -> float:
    """Seconds per control step with the arms moving: a :func:`moving_action_stream` of ``steps + 1``
    control steps, drawn before the timing."""
    return time_action_stream(env, moving_action_stream(env, steps + 1, seed))


def study_gpu_hours(
    ppo_iteration_s: float,
    members_iteration_s: float | None = None,
    baselines_iteration_s: float | None = None,
    members: int = paper.K,
) -> float:
    """GPU-hours of the paper's study at these rates (the module docstring's formula):
    ``(300 T_members + 5200 T_baselines) / 3600``, ``T_members`` = ``12 / members x
    members_iteration_s`` (default ``12 x ppo_iteration_s``), ``T_baselines`` = ``baselines_iteration_s``
    (default ``3 x ppo_iteration_s``)."""
    t_members = (
        paper.K * ppo_iteration_s if members_iteration_s is None else paper.K / members * members_iteration_s
    )
    t_baselines = 3 * ppo_iteration_s if baselines_iteration_s is None else baselines_iteration_s
    return (paper.MEMBER_ITERATIONS * t_members + paper.BASELINE_ITERATIONS * t_baselines) / 3600.0


def _mini_batch(batch: int) -> int:
    """Table I's 16384 where it divides the rollout, else a sixth of it (1024 worlds: 4096), else all."""
    return 16384 if batch % 16384 == 0 else (batch // 6 if batch % 6 == 0 else batch)


def _concurrent_iteration_s(
    runner, iterations: int, steps_per_env: int, profile: Path | None = None
) -> dict[str, float]:
    """Median seconds of a whole concurrent iteration (shared collection + every member's update),
    and where it goes: the collection, the members' updates, and the physics alone (``physics_s``:
    ``steps_per_env`` control steps of the same ``K x N`` worlds with a recorded stream of moving
    arms, timed before the training starts, which resets the env). With ``profile``, one more
    iteration runs under :mod:`torch.profiler` and its table of operators (by CPU time, then by
    CUDA time) is written there: what the rest of the collection and the updates are made of."""
    from warpfall.study.evaluation.profiling import write_profile

    physics_s = steps_per_env * time_moving_steps(runner.env, 3)
    history = runner.learn(iterations + 1)  # [member][iteration]; the first iteration warms up
    if profile is not None:
        write_profile(lambda: runner.learn(1), runner.device, profile)
    runner.close()
    collection = [records[0]["Perf/concurrent_collection_s"] for records in zip(*history, strict=True)]
    learning = [sum(r["Perf/learning_s"] for r in records) for records in zip(*history, strict=True)]
    per_it = [c + u for c, u in zip(collection, learning, strict=True)]
    return {
        "iteration_s": statistics.median(per_it[1:]),
        "collection_s": statistics.median(collection[1:]),
        "learning_s": statistics.median(learning[1:]),
        "physics_s": physics_s,
    }


def time_members(
    env_cfg: EnvConfig,
    device: str,
    iterations: int,
    members: int,
    steps_per_env: int,
    clustering: Path,
    options: dict[str, bool] | None = None,
    profile: Path | None = None,
) -> dict[str, float]:
    """Seconds per iteration of ``members`` cluster members in one simulation of ``members x
    env_cfg.world_count`` worlds (``--all-clusters --concurrent``: stacked networks), block ``K``
    drawing member ``K``'s poses of the clustering's k = ``members`` (uniform 4-joint boxes if it has
    no such k), split as :func:`_concurrent_iteration_s` splits it."""
    from warpfall.ppo import TrainConfig
    from warpfall.ppo.concurrent import ConcurrentRunner
    from warpfall.sim.env import FallEnv
    from warpfall.sim.scenarios import cluster_pose_boxes, pose_grid, random_pose_box
    from warpfall.study.clustering import load_clustering

    w, grid = env_cfg.world_count, pose_grid()
    env = FallEnv(replace(env_cfg, world_count=members * w), device=device)
    try:
        c = load_clustering(clustering)
        boxes = [cluster_pose_boxes(grid, c.poses_of(members, m)) for m in range(members)]
    except Exception:  # noqa: BLE001 - timing only: any boxes of the 4 joints will do
        boxes = [random_pose_box(grid, 4)] * members
    env.set_block_pose_boxes(boxes, symmetric=True)
    cfgs = []
    for m in range(members):
        cfg = TrainConfig()
        cfg.runner.seed, cfg.runner.device, cfg.runner.save_interval = 1 + m, device, 10**9
        _apply_options(cfg, options)
        cfg.ppo.num_steps_per_env = steps_per_env
        cfg.ppo.mini_batch_size = _mini_batch(w * steps_per_env)
        cfgs.append(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        runner = ConcurrentRunner(env, cfgs, [Path(tmp) / f"cluster_{m}" for m in range(members)])
        return _concurrent_iteration_s(runner, iterations, steps_per_env, profile)


def time_baselines(
    worlds: int,
    device: str,
    iterations: int,
    steps_per_env: int,
    clustering: Path,
    options: dict[str, bool] | None = None,
) -> dict[str, float]:
    """Seconds per iteration of the three baselines in one simulation of ``3 x worlds`` worlds,
    built as ``train.py --baselines`` builds it (:func:`~warpfall.study.training.together.baselines_runner`,
    the training's env settings), split as :func:`_concurrent_iteration_s` splits it."""
    from warpfall.study.training import TrainArgs
    from warpfall.study.training.together import baselines_runner

    with tempfile.TemporaryDirectory() as tmp:
        args = TrainArgs(
            baselines=True,
            num_envs=worlds,
            mini_batch_size=_mini_batch(worlds * steps_per_env),
            device=device,
            run_dir=Path(tmp),
            clustering=clustering,
            save_interval=10**9,
        )
        runner = baselines_runner(args, num_steps_per_env=steps_per_env, runner_options=options)
        return _concurrent_iteration_s(runner, iterations, steps_per_env)


def _apply_options(cfg, options: dict[str, bool] | None) -> None:
    """Set the learning step's speed options (``RunnerConfig.fused_adam``, ``graph_update``)."""
    for name, value in (options or {}).items():
        setattr(cfg.runner, name, value)


def time_ppo(
    env: FallEnv,
    iterations: int,
    mini_batch: int | None,
    steps_per_env: int = 24,
    options: dict[str, bool] | None = None,
) -> tuple[float, float]:
    """Median (collection, learning) seconds of PPO iterations at the paper's settings."""
    from warpfall.ppo import OnPolicyRunner, TrainConfig

    cfg = TrainConfig()
    cfg.runner.device = str(env.device)
    _apply_options(cfg, options)
    cfg.ppo.num_steps_per_env = steps_per_env
    if mini_batch is not None:
        cfg.ppo.mini_batch_size = mini_batch
    with tempfile.TemporaryDirectory() as tmp:
        cfg.runner.save_interval = 10**9
        runner = OnPolicyRunner(env, cfg, run_dir=tmp)
        hist = runner.learn(iterations + 1)[1:]  # the first iteration warms up
        runner.close()
    return (
        statistics.median(h["Perf/collection_s"] for h in hist),
        statistics.median(h["Perf/learning_s"] for h in hist),
    )


def gpu_memory_gb(device: str) -> float:
    if not device.startswith("cuda"):
        return float("nan")
    import torch

    free, total = torch.cuda.mem_get_info(torch.device(device))
    return (total - free) / 2**30


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", type=int, nargs="+", default=[1024, paper.WORLD_COUNT, 8192])
    ap.add_argument("--device", default=None)
    ap.add_argument("--steps", type=int, default=20, help="timed control steps per mode")
    ap.add_argument("--ppo-iterations", type=int, default=3, help="timed PPO iterations (0: skip)")
    ap.add_argument("--no-eager", action="store_true", help="skip the eager (no graph) timing")
    ap.add_argument(
        "--members",
        type=int,
        nargs="?",
        const=paper.K,
        default=None,
        metavar="K",
        help=f"also time K (default {paper.K}) members in one simulation of K x worlds (big)",
    )
    ap.add_argument(
        "--baselines", action="store_true", help="also time the three baselines in one simulation"
    )
    ap.add_argument("--clustering", type=Path, default=DEFAULT_CLUSTERING, help="for --members/--baselines")
    ap.add_argument(
        "--fused-adam", action="store_true", help="RunnerConfig.fused_adam: Adam as one fused kernel"
    )
    ap.add_argument(
        "--graph-update",
        action="store_true",
        help="RunnerConfig.graph_update: each mini-batch step as the replay of one CUDA graph",
    )
    ap.add_argument(
        "--tf32", action="store_true", help="TF32 matmuls in the networks (changes rounding: measure only)"
    )
    ap.add_argument(
        "--rollout-steps",
        type=int,
        default=24,
        help="PPO steps per env per iteration (Table I: 24; fewer only for a quick look on the CPU)",
    )
    ap.add_argument(
        "--jacobian",
        default=None,
        choices=["dense", "sparse"],
        help="MuJoCo constraint Jacobian (default: auto)",
    )
    ap.add_argument(
        "--contact-gap",
        type=float,
        default=EnvConfig.contact_gap,
        help=f"EnvConfig.contact_gap [m] (default {EnvConfig.contact_gap}; Newton's own: 0.1)",
    )
    ap.add_argument("--njmax", type=int, default=EnvConfig.njmax, help="constraint rows per world")
    ap.add_argument("--nconmax", type=int, default=None, help="contacts per world (default: MuJoCo Warp's)")
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for bench.json and bench.md (--out results --overwrite replaces the committed ones)",
    )
    ap.add_argument("--overwrite", action="store_true", help="replace committed results in --out")
    ap.add_argument(
        "--variant",
        action="append",
        default=[],
        help="also time EnvConfig overrides key=value[;key=value] (repeatable), e.g. "
        "exclude_pairs=left_right or 'njmax=160;nconmax=32' (warpfall/study/evaluation/variants.py)",
    )
    ap.add_argument(
        "--checked-sampler",
        action="store_true",
        help="draw the PPO's actions with torch.normal, whose std check syncs the host twice per call "
        "(the collection before it lost its host syncs): the before of a before/after",
    )
    ap.add_argument(
        "--step-series",
        action="store_true",
        help="also record each timed control step after the reset, zero and moving actions "
        "(step_ms_zero, step_ms_moving in bench.json; a table in bench.md)",
    )
    ap.add_argument(
        "--profile",
        action="store_true",
        help="with --members and --out: one more members iteration under torch.profiler, its operator "
        "tables in OUT/members_profile_<worlds>.txt",
    )
    args = ap.parse_args(argv)
    for name in ("steps", "rollout_steps"):
        if getattr(args, name) <= 0:
            ap.error(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}")
    if min(args.worlds) <= 0:
        ap.error(f"--worlds takes positive world counts (e.g. --worlds 1024 4096), got {args.worlds}")
    if args.members is not None and args.members <= 0:
        ap.error(f"--members must be a positive number of members, got {args.members}")
    if (args.members or args.baselines) and args.ppo_iterations <= 0:
        ap.error("--members and --baselines time PPO iterations: give --ppo-iterations 1 or more")
    if args.baselines and not args.clustering.is_file():
        ap.error(f"--baselines needs a clustering file (the cluster id): {args.clustering} is missing")
    if args.profile and not (args.members and args.out):
        ap.error("--profile profiles a members iteration into --out: give --members and --out too")
    try:
        variants = [BASELINE, *parse_variants(args.variant)]
    except ValueError as exc:
        ap.error(str(exc))
    if args.out is not None:
        try:
            refuse_to_replace([args.out / "bench.json", args.out / "bench.md"], args.overwrite)
        except ValueError as exc:
            ap.error(str(exc))
        args.out.mkdir(parents=True, exist_ok=True)
    import torch

    from warpfall.sim.env import FallEnv, resolve_device

    device = resolve_device(args.device)
    if args.tf32:
        torch.backends.cuda.matmul.allow_tf32 = True
    gpu, commit = device_name(device), git_commit()
    options = {"fused_adam": args.fused_adam, "graph_update": args.graph_update}
    rows = []
    modes = [True] if args.no_eager or not device.startswith("cuda") else [False, True]
    base = replace(
        EnvConfig(),
        jacobian=args.jacobian,
        contact_gap=args.contact_gap,
        njmax=args.njmax,
        nconmax=args.nconmax,
    )
    with checked_sampler() if args.checked_sampler else nullcontext():  # the before of the host syncs
        for w in args.worlds:
            for variant, graph in ((v, g) for v in variants for g in modes):  # a row each
                env_cfg = replace(variant.config(base), world_count=w, use_graph=graph)
                env = FallEnv(env_cfg, device=device)
                # each step of a zero-action stream (the arms hold their targets) and, where a row
                # reports it, of a moving one, from a reset; the rates are their medians
                zero_s = step_times(env, zero_action_stream(env, args.steps + 1))
                moving_s = []
                if graph or args.step_series:
                    moving_s = step_times(env, moving_action_stream(env, args.steps + 1))
                t = statistics.median(zero_s)
                row = {
                    "gpu": gpu,
                    "commit": commit,
                    "worlds": w,
                    "mode": "graph" if graph else "eager",
                    "variant": variant.label,
                    "overrides": {
                        k: list(v) if isinstance(v, tuple) else v for k, v in variant.overrides.items()
                    },
                    "jacobian": args.jacobian or "auto",
                    "contact_gap": args.contact_gap,
                    "njmax": env_cfg.njmax,
                    "nconmax": env_cfg.nconmax,
                    "physics_world_steps_per_s": w * env.cfg.substeps / t,
                    "control_steps_per_s": 1.0 / t,
                    "ppo_iteration_s": None,
                    "collection_s": None,
                    "learning_s": None,
                    "moving_physics_world_steps_per_s": None,
                    "rollout_steps": args.rollout_steps,
                    "fused_adam": args.fused_adam,
                    "graph_update": args.graph_update,
                    "tf32": args.tf32,
                    "sampler": "torch.normal (checked)" if args.checked_sampler else "sample_gaussian",
                    "members": args.members,
                    "members_iteration_s": None,
                    "baselines_iteration_s": None,
                    **{f"{s}_{k}": None for s in SETS for k in SPLIT},
                    "ppo_physics_s": None,
                    "study_gpu_hours": None,
                }
                if args.step_series:  # the step times behind the medians, in the order they ran
                    row["step_ms_zero"] = [1e3 * x for x in zero_s]
                    row["step_ms_moving"] = [1e3 * x for x in moving_s]
                if graph:
                    moving = statistics.median(moving_s)
                    row["moving_physics_world_steps_per_s"] = w * env.cfg.substeps / moving
                    row["ppo_physics_s"] = args.rollout_steps * moving  # a rollout's physics alone
                if graph and args.ppo_iterations > 0:
                    mb = _mini_batch(w * args.rollout_steps)
                    col, lea = time_ppo(env, args.ppo_iterations, mb, args.rollout_steps, options)
                    row.update(ppo_iteration_s=col + lea, collection_s=col, learning_s=lea)
                row["gpu_memory_gb"] = gpu_memory_gb(device)
                del env
                if graph and args.members:
                    split = time_members(
                        env_cfg,
                        device,
                        args.ppo_iterations,
                        args.members,
                        args.rollout_steps,
                        args.clustering,
                        options,
                        args.out / f"members_profile_{w}.txt" if args.profile and args.out else None,
                    )
                    row.update({f"members_{k}": v for k, v in split.items()})
                if graph and args.baselines and variant is BASELINE:  # built from the default config
                    split = time_baselines(
                        w, device, args.ppo_iterations, args.rollout_steps, args.clustering, options
                    )
                    row.update({f"baselines_{k}": v for k, v in split.items()})
                if row["ppo_iteration_s"] is not None and device.startswith("cuda"):  # not from CPU timings
                    row["study_gpu_hours"] = study_gpu_hours(
                        row["ppo_iteration_s"],
                        row["members_iteration_s"],
                        row["baselines_iteration_s"],
                        args.members or paper.K,
                    )
                rows.append(row)
                print(summary_line(row, args.contact_gap, device), flush=True)
    if args.out is not None:
        atomic_write_text(args.out / "bench.json", json.dumps(rows, indent=2) + "\n")
        cli = " ".join(sys.argv[1:] if argv is None else argv)
        command = f"python -m warpfall.study.evaluation.bench {cli}"
        lines = bench_markdown(rows, args, command, gpu, commit, device)
        atomic_write_text(args.out / "bench.md", "\n".join(lines) + "\n")
        print(f"wrote {args.out / 'bench.json'} and {args.out / 'bench.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
