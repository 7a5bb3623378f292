"""The bench's printed line and its ``bench.md``: the rows of :mod:`warpfall.study.evaluation.bench`
as text. Apart from the timing so that each can be read, and tested, on its own."""

from __future__ import annotations

import argparse

from warpfall import paper
from warpfall.sim.config import EnvConfig


def step_series_table(rows: list[dict], control_dt: float) -> list[str]:
    """Markdown lines: each row's timed control steps after its reset (``--step-series``), ms,
    zero / moving actions, one line per step with the simulated time at its end."""
    series = [r for r in rows if "step_ms_zero" in r]
    if not series:
        return []
    head = " | ".join(f"{r['worlds']} {r['variant']} {r['mode']}" for r in series)
    lines = [
        "",
        "Step time after a reset, ms, zero / moving actions (`--step-series`; the first step, "
        "the warm-up, not timed):",
        "",
        f"| t (s) | {head} |",
        "|---:|" + "---:|" * len(series),
    ]
    for i in range(len(series[0]["step_ms_zero"])):
        cells = " | ".join(f"{r['step_ms_zero'][i]:.2f} / {r['step_ms_moving'][i]:.2f}" for r in series)
        lines.append(f"| {(i + 2) * control_dt:.2f} | {cells} |")
    return lines


def summary_line(row: dict, gap: float, device: str) -> str:
    """One printed line per row."""

    def part(key: str, text: str) -> str:
        return text.format(row[key]) if row.get(key) is not None else ""

    return (
        f"{row['worlds']:6d} worlds {row['mode']:5s} [{row.get('variant', 'baseline')}] gap {gap}: "
        f"{steps_per_s(row['physics_world_steps_per_s'])} world-steps/s"
        + part("moving_physics_world_steps_per_s", " ({:,.0f} arms moving)")
        + f", {row['control_steps_per_s']:7.2f} control steps/s"
        + (
            f", PPO iteration {row['ppo_iteration_s']:.3f} s (collection {row['collection_s']:.3f}"
            f" + learning {row['learning_s']:.3f})"
            if row["ppo_iteration_s"]
            else ""
        )
        + part("members_iteration_s", f", {row['members']} members {{:.3f}} s")
        + part("baselines_iteration_s", ", 3 baselines {:.3f} s")
        + (
            part("study_gpu_hours", ", study {:.2f} GPU-hours")
            if device.startswith("cuda")
            else ", no GPU-hours estimate from CPU timings"
        )
        + (f", GPU memory {row['gpu_memory_gb']:.1f} GB" if device.startswith("cuda") else "")
    )


def steps_per_s(rate: float) -> str:
    """A rate in millions where it is one (a GPU's), else whole (a CPU's: not ``0.000 M``)."""
    return f"{rate / 1e6:7.3f} M" if rate >= 1e5 else f"{rate:,.0f}"


def split_table(rows: list[dict]) -> list[str]:
    """Markdown lines: where each timed iteration goes (physics with moving arms, the rest of the
    collection, learning); ``[]`` when no row timed a PPO iteration."""
    out = []
    for r in rows:
        parts = [
            (
                "PPO iteration",
                r.get("ppo_iteration_s"),
                r.get("collection_s"),
                r.get("learning_s"),
                r.get("ppo_physics_s"),
                r["worlds"],
            )
        ]
        k = r.get("members") or paper.K
        for name, label, n in (("members", f"{k} members", k), ("baselines", "3 baselines", 3)):
            parts.append(
                (
                    label,
                    r.get(f"{name}_iteration_s"),
                    r.get(f"{name}_collection_s"),
                    r.get(f"{name}_learning_s"),
                    r.get(f"{name}_physics_s"),
                    n * r["worlds"],
                )
            )
        for label, total, col, lea, phys, worlds in parts:
            if total is None or col is None or phys is None:
                continue
            if not out:
                out = [
                    "",
                    "Where an iteration goes [s]: the physics of its collection alone (its control "
                    "steps with moving arms, timed apart), the rest of the collection (policy forward, "
                    "sampling, storage, normalisers, statistics) and learning (every update).",
                    "",
                    "| worlds | mode | iteration | simulated worlds | total [s] | physics [s] | "
                    "rest of collection [s] | learning [s] |",
                    "|---:|---|---|---:|---:|---:|---:|---:|",
                ]
            out.append(
                f"| {r['worlds']} | {r['mode']} | {label} | {worlds} | {total:.3f} | {phys:.3f} | "
                f"{col - phys:.3f} | {lea:.3f} |"
            )
    return out


def bench_markdown(
    rows: list[dict], args: argparse.Namespace, command: str, gpu: str, commit: str, device: str
) -> list[str]:
    """``bench.md``'s lines: the run's header (command, commit, device, the settings), one table row
    per bench row, where each iteration goes and the step series, and what the sets were."""
    lines = [
        f"# warpfall benchmark on {gpu}",
        "",
        f"Command: `{command}`  ",
        f"Commit: `{commit}`  ",
        f"Device: {gpu} (`{device}`)  ",
        f"Contact gap: {args.contact_gap} m, njmax {args.njmax}, nconmax {args.nconmax or 'auto'}, "
        f"Jacobian {args.jacobian or 'auto'}  ",
        "Action sampler: " + ("`torch.normal`" if args.checked_sampler else "`sample_gaussian`"),
        "",
        "| worlds | variant | mode | physics world-steps/s | moving arms | control steps/s | "
        "PPO iteration [s] | collection [s] | learning [s] | members iteration [s] | "
        "baselines iteration [s] | study [GPU-h] | GPU memory [GB] |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def f(v):
        return "-" if v is None else f"{v:.3f}"

    for r in rows:
        moving = r["moving_physics_world_steps_per_s"]
        lines.append(
            f"| {r['worlds']} | {r['variant']} | {r['mode']} | {r['physics_world_steps_per_s']:,.0f} | "
            f"{'-' if moving is None else f'{moving:,.0f}'} | "
            f"{r['control_steps_per_s']:.2f} | {f(r['ppo_iteration_s'])} | "
            f"{f(r['collection_s'])} | {f(r['learning_s'])} | {f(r['members_iteration_s'])} | "
            f"{f(r['baselines_iteration_s'])} | {f(r['study_gpu_hours'])} | {r['gpu_memory_gb']:.1f} |"
        )
    lines += split_table(rows)
    lines += step_series_table(rows, EnvConfig().control_dt)
    lines += [
        "",
        "Members: "
        + (f"{args.members} in one simulation" if args.members else "not timed (12 x PPO iteration)")
        + "; baselines: "
        + ("3 in one simulation" if args.baselines else "not timed (3 x PPO iteration)")
        + f"; {args.rollout_steps} steps per env per iteration; fused Adam {args.fused_adam}, "
        f"graph update {args.graph_update}, TF32 {args.tf32}. "
        "Study = (300 x members + 5200 x baselines iteration) / 3600 "
        "(warpfall/study/evaluation/bench.py).",
    ]
    return lines
