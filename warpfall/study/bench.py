"""Benchmark: physics world-steps/s, control steps/s, one PPO iteration, GPU memory.

    python -m warpfall.study.bench --worlds 1024 4096 8192            # on the GPU
    python -m warpfall.study.bench --worlds 16 --device cpu --steps 4  # a look on the CPU

For each world count it times ``--steps`` control steps (16 physics substeps each, ground contact,
damage kernels, reset and observation kernels included) eagerly and as a CUDA graph, then
``--ppo-iterations`` PPO iterations (24 steps x worlds, paper Table I) split into collection and
learning. It prints a table and, with ``--out``, writes ``bench.json`` (one row per world count and
mode) and ``bench.md`` with the GPU, commit and command. Figures are measured, never stored.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch
import warp as wp

from warpfall.io import atomic_write_text
from warpfall.provenance import device_name, git_commit
from warpfall.sim.config import EnvConfig
from warpfall.sim.env import FallEnv, resolve_device


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        wp.synchronize_device(device)
        torch.cuda.synchronize(device)


def time_control_steps(env: FallEnv, steps: int) -> float:
    """Seconds per control step (median over ``steps`` single-step timings after one warm-up step)."""
    actions = torch.zeros(env.world_count, env.num_actions, device=env.device)
    env.reset()
    env.step(actions)  # compiles / captures the graph
    times = []
    for _ in range(steps):
        _sync(env.wp_device)
        t0 = time.perf_counter()
        env.step(actions)
        _sync(env.wp_device)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_ppo(env: FallEnv, iterations: int, mini_batch: int | None) -> tuple[float, float]:
    """Median (collection, learning) seconds of PPO iterations at the paper's settings."""
    import tempfile

    from warpfall.ppo import OnPolicyRunner, TrainConfig

    cfg = TrainConfig()
    cfg.runner.device = str(env.device)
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
    free, total = torch.cuda.mem_get_info(torch.device(device))
    return (total - free) / 2**30


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096, 8192])
    ap.add_argument("--device", default=None)
    ap.add_argument("--steps", type=int, default=20, help="timed control steps per mode")
    ap.add_argument("--ppo-iterations", type=int, default=3, help="timed PPO iterations (0: skip)")
    ap.add_argument("--no-eager", action="store_true", help="skip the eager (no graph) timing")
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
    ap.add_argument("--out", type=Path, default=None, help="folder for bench.json and bench.md")
    args = ap.parse_args(argv)
    device = resolve_device(args.device)
    gpu, commit = device_name(device), git_commit()
    rows = []
    for w in args.worlds:
        modes = [True] if args.no_eager or not device.startswith("cuda") else [False, True]
        for graph in modes:
            env = FallEnv(
                replace(
                    EnvConfig(),
                    world_count=w,
                    use_graph=graph,
                    jacobian=args.jacobian,
                    contact_gap=args.contact_gap,
                    njmax=args.njmax,
                    nconmax=args.nconmax,
                ),
                device=device,
            )
            t = time_control_steps(env, args.steps)
            row = {
                "gpu": gpu,
                "commit": commit,
                "worlds": w,
                "mode": "graph" if graph else "eager",
                "jacobian": args.jacobian or "auto",
                "contact_gap": args.contact_gap,
                "njmax": args.njmax,
                "nconmax": args.nconmax,
                "physics_world_steps_per_s": w * env.cfg.substeps / t,
                "control_steps_per_s": 1.0 / t,
                "ppo_iteration_s": None,
                "collection_s": None,
                "learning_s": None,
            }
            if graph and args.ppo_iterations > 0:
                mb = None if (w * 24) % 16384 == 0 else w * 24 // 6
                col, lea = time_ppo(env, args.ppo_iterations, mb)
                row.update(ppo_iteration_s=col + lea, collection_s=col, learning_s=lea)
            row["gpu_memory_gb"] = gpu_memory_gb(device)
            rows.append(row)
            print(
                f"{w:6d} worlds {row['mode']:5s} gap {args.contact_gap}: "
                f"{row['physics_world_steps_per_s'] / 1e6:7.3f} M "
                f"world-steps/s, {row['control_steps_per_s']:7.2f} control steps/s"
                + (
                    f", PPO iteration {row['ppo_iteration_s']:.3f} s (collection {row['collection_s']:.3f}"
                    f" + learning {row['learning_s']:.3f})"
                    if row["ppo_iteration_s"]
                    else ""
                )
                + (f", GPU memory {row['gpu_memory_gb']:.1f} GB" if device.startswith("cuda") else ""),
                flush=True,
            )
            del env
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "bench.json", json.dumps(rows, indent=2) + "\n")
        cli = " ".join(sys.argv[1:] if argv is None else argv)
        lines = [
            f"# warpfall benchmark on {gpu}",
            "",
            f"Command: `python -m warpfall.study.bench {cli}`  ",
            f"Commit: `{commit}`  ",
            f"Device: {gpu} (`{device}`)  ",
            f"Contact gap: {args.contact_gap} m, njmax {args.njmax}, nconmax {args.nconmax or 'auto'}, "
            f"Jacobian {args.jacobian or 'auto'}",
            "",
            "| worlds | mode | physics world-steps/s | control steps/s | PPO iteration [s] | "
            "collection [s] | learning [s] | GPU memory [GB] |",
            "|---:|---|---:|---:|---:|---:|---:|---:|",
        ]

        def f(v):
            return "-" if v is None else f"{v:.3f}"

        for r in rows:
            lines.append(
                f"| {r['worlds']} | {r['mode']} | {r['physics_world_steps_per_s']:,.0f} | "
                f"{r['control_steps_per_s']:.2f} | {f(r['ppo_iteration_s'])} | "
                f"{f(r['collection_s'])} | {f(r['learning_s'])} | {r['gpu_memory_gb']:.1f} |"
            )
        atomic_write_text(args.out / "bench.md", "\n".join(lines) + "\n")
        print(f"wrote {args.out / 'bench.json'} and {args.out / 'bench.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
