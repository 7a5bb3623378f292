"""Does training's end rule ever end a free fall before its largest impact?

    python -m warpfall.study.evaluation.end_rule                 # GPU: 625 poses x 20 episodes
    python -m warpfall.study.evaluation.end_rule --device cpu    # small: every 25th pose x 1 episode

The same paired free falls (zero actions, the study's seeds) run three times: to the 5 s time limit
(``end_rule="time"``, the reference), with training's ``"ground"`` rule and with the evaluation's
``"rest"`` rule. Per episode it compares Mcf measured up to each rule's end with the full 5 s one.
Acceptance (docs/LEARNING.md): the ground rule's Mcf equals the full Mcf on at least 99 % of the
episodes and is within 1 % on the others. Writes ``<out>/end_rule.{md,json}`` (default
``runs/end_rule``, ignored by git; a committed folder such as ``results/end_rule_cpu`` is replaced
only with ``--overwrite``). The options are checked before the simulator loads. Committed results
record it as ``python scripts/check_end_rule.py``, which runs this module.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from warpfall import paper, paths
from warpfall.committed import refuse_to_replace
from warpfall.io import atomic_write_text, check_writable_dir
from warpfall.provenance import provenance
from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid

RULES = ("time", "ground", "rest")
EXACT = 1e-6  # relative: the same float, up to the device's summation order
ACCEPT_EXACT, ACCEPT_OFF = 0.99, 0.01


def compare(full: np.ndarray, ended: np.ndarray) -> dict[str, float]:
    """Mcf of each episode up to a rule's end against the full one: the fraction equal (to
    :data:`EXACT`), the largest relative shortfall of the others, and how many fall short by 1 %."""
    rel = (full - ended) / full
    exact = rel <= EXACT
    return {
        "exact_fraction": float(exact.mean()),
        "episodes": int(full.size),
        "worst_shortfall": float(rel.max(initial=0.0)),
        "off_by_1pct": int((rel > ACCEPT_OFF).sum()),
    }


def short_episodes(full: dict[str, np.ndarray], ended: dict[str, np.ndarray]) -> list[dict[str, float]]:
    """The episodes whose Mcf a rule cut by more than :data:`ACCEPT_OFF`: pose, episode, both Mcf,
    the rule's end and the time of the full episode's largest force (what to look at)."""
    cut = (full["mcf"] - ended["mcf"]) / full["mcf"] > ACCEPT_OFF
    return [
        {
            "pose": int(full["pose_id"][i]),
            "episode": int(full["episode"][i]),
            "mcf_full": float(full["mcf"][i]),
            "mcf_ended": float(ended["mcf"][i]),
            "length_s": float(ended["length"][i]),
            "impact_time_full_s": float(full["impact_time"][i]),
        }
        for i in np.flatnonzero(cut)
    ]


def short_episodes_table(shorts: list[tuple[str, dict]]) -> list[str]:
    """Markdown rows of the episodes an end rule cut short: ``(rule, record)`` pairs, each record one of
    :func:`short_episodes`' (also the report's, :mod:`warpfall.study.report.learning`)."""
    return [
        "| end rule | pose | episode | Mcf full [N] | Mcf to the rule's end [N] | ended at [s] | "
        "full Mcf at [s] |",
        "|---|---:|---:|---:|---:|---:|---:|",
        *(
            f"| {rule} | {e['pose']} | {e['episode']} | {e['mcf_full']:.0f} | {e['mcf_ended']:.0f} | "
            f"{e['length_s']:.2f} | {e['impact_time_full_s']:.2f} |"
            for rule, e in shorts
        ),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument(
        "--episodes", type=int, help=f"episodes per pose (default {paper.EPISODES_PER_POSE}; 1 on the CPU)"
    )
    ap.add_argument("--every", type=int, help="every N-th grid pose (default 1; 25 on the CPU)")
    ap.add_argument("--poses", type=int, nargs="+", help="only these grid pose ids (instead of --every)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--batch-worlds",
        type=int,
        help="worlds per batch (default: all episodes at once; a batch size changes no fall)",
    )
    ap.add_argument(
        "--out", type=Path, default=paths.RUNS / "end_rule", help="folder (default runs/end_rule)"
    )
    ap.add_argument("--overwrite", action="store_true", help="replace committed results in --out")
    args = ap.parse_args(argv)
    counts = {"--episodes": args.episodes, "--every": args.every, "--batch-worlds": args.batch_worlds}
    bad = {k: v for k, v in counts.items() if v is not None and v <= 0}
    if bad:  # told before the simulator loads
        got = ", ".join(f"{k} {v}" for k, v in bad.items())
        print(
            f"error: --episodes, --every and --batch-worlds must be positive integers, got {got}",
            file=sys.stderr,
        )
        return 2
    n_poses = pose_grid().num_poses
    if args.poses is not None and (min(args.poses) < 0 or max(args.poses) >= n_poses):
        print(f"error: --poses must be grid pose ids 0..{n_poses - 1}, got {args.poses}", file=sys.stderr)
        return 2
    from warpfall.sim.env import resolve_device
    from warpfall.study.protocol import episodes as measured

    try:
        device = resolve_device(args.device)
        check_writable_dir(args.out, "--out")  # before the falls, not after them
        refuse_to_replace([args.out / "end_rule.md", args.out / "end_rule.json"], args.overwrite)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cpu = device == "cpu"
    episodes = args.episodes if args.episodes is not None else (1 if cpu else paper.EPISODES_PER_POSE)
    every = args.every if args.every is not None else (25 if cpu else 1)
    ids = np.arange(0, n_poses, every) if args.poses is None else np.unique(args.poses)
    cfg = EnvConfig(seed=args.seed)
    runs, wall = {}, {}
    for rule in RULES:
        t0 = time.perf_counter()
        runs[rule] = measured.run_fixed_episodes(
            pose_grid(),
            ids,
            episodes,
            cfg,
            device,
            batch_worlds=args.batch_worlds or len(ids) * episodes,
            progress=False,
            end_rule=rule,
        )
        wall[rule] = time.perf_counter() - t0
    ok = ~np.any([runs[r]["fault"] for r in RULES], axis=0)
    ref = {k: v[ok] for k, v in runs["time"].items()}
    full = ref["mcf"]
    result = {
        "command": provenance(device)["command"],
        "poses": len(ids),
        "episodes_per_pose": episodes,
        "faulted": int((~ok).sum()),
        "ground_rule": {
            k: getattr(cfg, k)
            for k in ("ground_lin_speed", "ground_ang_speed", "ground_com_height", "quiet_time", "rest_steps")
        },
        "rules": {
            r: {
                **compare(full, runs[r]["mcf"][ok]),
                "mean_length_s": float(runs[r]["length"][ok].mean()),
                "wall_s": wall[r],
                "short_episodes": short_episodes(ref, {k: v[ok] for k, v in runs[r].items()}),
            }
            for r in RULES
        },
        "provenance": provenance(device),
    }
    g = result["rules"]["ground"]
    result["accepted"] = bool(g["exact_fraction"] >= ACCEPT_EXACT and g["worst_shortfall"] < ACCEPT_OFF)
    lines = [
        f"# End rules on free falls ({len(ids)} poses x {episodes} episodes, "
        f"{result['provenance']['device_name']})",
        "",
        f"`{result['command']}`",
        "",
        "| end rule | Mcf = full-5 s Mcf | worst shortfall | episodes short by > 1 % | mean length [s] |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in RULES:
        x = result["rules"][r]
        lines.append(
            f"| {r} | {100 * x['exact_fraction']:.2f} % | {100 * x['worst_shortfall']:.2f} % | "
            f"{x['off_by_1pct']} | {x['mean_length_s']:.2f} |"
        )
    lines += [
        "",
        f"Ground rule {result['ground_rule']}: "
        f"{'accepted' if result['accepted'] else 'NOT accepted'} (needs >= {100 * ACCEPT_EXACT:.0f} % "
        f"equal and every other episode within {100 * ACCEPT_OFF:.0f} %). Faulted episodes left out: "
        f"{result['faulted']}.",
        "",
    ]
    shorts = [(r, e) for r in RULES for e in result["rules"][r]["short_episodes"]]
    if shorts:
        lines += [
            "Episodes whose Mcf a rule cut by more than 1 % (times from the episode's start):",
            "",
            *short_episodes_table(shorts),
            "",
        ]
    atomic_write_text(args.out / "end_rule.json", json.dumps(result, indent=1) + "\n")
    atomic_write_text(args.out / "end_rule.md", "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
