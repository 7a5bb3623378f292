"""Accuracy of simulation variants: do they change the damage the study measures?

    python -m warpfall.study.evaluation.accuracy --device cuda:0 --variant exclude_pairs=left_right \\
        --episodes 1 --policy policies/single.pt --policy-episodes 4 --out "$OUT/accuracy"
    python -m warpfall.study.evaluation.accuracy --device cpu --variant joint_friction=damping

The baseline (the default :class:`EnvConfig`) and every ``--variant`` (EnvConfig overrides, see
:mod:`warpfall.study.evaluation.variants`) run the same paired free falls: the grid poses x
``--episodes``, keyed as :func:`~warpfall.study.protocol.episodes.run_fixed_episodes` keys them, so
each episode meets the same tilt in every config. Per variant against the baseline: the per-episode
Mcf ratio (median, median and largest |change|) and the share of episodes with the same impact
body. With ``--policy``, the policy and free fall also run ``--policy-episodes`` per pose in each
config, and TΔM (paper eq. 6, per-pose means) of the variant is set against the baseline's.

The budget (docs/SPEED.md): median |Mcf change| < 1 %, largest < 5 %, impact body agrees on >= 99 %
of the episodes, |TΔM difference| < 0.5 points. Writes ``accuracy.md`` and ``accuracy.json`` under
``--out`` (default ``runs/accuracy``). On the CPU the default is every 125th pose (5 poses).
Arguments are checked before torch or Warp loads.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from warpfall import paths
from warpfall.committed import refuse_to_replace
from warpfall.io import atomic_write_text, check_writable_dir, file_sha256
from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid
from warpfall.study.evaluation.variants import BASELINE, Variant, parse_variants

BUDGET = {"mcf_median": 0.01, "mcf_max": 0.05, "impact_body": 0.99, "tdm_points": 0.5}
"""Accuracy budget: median and largest |relative Mcf change|, the least share of episodes with the
same impact body, and the largest |TΔM difference| in percentage points."""
DEFAULT_POLICY = paths.POLICIES / "single.pt"


def compare_free_falls(base: dict[str, np.ndarray], var: dict[str, np.ndarray]) -> dict:
    """Per-episode comparison of two :func:`run_fixed_episodes` outputs of the same pairs: Mcf ratio
    variant/baseline (median), median and largest |ratio - 1|, the impact-body agreement share,
    and the episodes left out because either faulted."""
    ok = ~(base["fault"] | var["fault"])
    ratio = var["mcf"][ok] / base["mcf"][ok]
    change = np.abs(ratio - 1.0)
    return {
        "episodes": int(ok.sum()),
        "faulted": int((~ok).sum()),
        "mcf_ratio_median": float(np.median(ratio)) if ratio.size else float("nan"),
        "mcf_change_median": float(np.median(change)) if change.size else float("nan"),
        "mcf_change_max": float(change.max()) if change.size else float("nan"),
        "impact_body_agree": float(np.mean(base["impact_body"][ok] == var["impact_body"][ok]))
        if ok.any()
        else float("nan"),
    }


def tdm(free: dict[str, np.ndarray], policy: dict[str, np.ndarray], ids: np.ndarray) -> float:
    """TΔM (a fraction) of a policy's episodes against free fall's, over the poses ``ids``."""
    from warpfall.study.protocol.metrics import compare_to_free_fall, pose_mean_mcf

    n = pose_grid().num_poses

    def per_pose(ep):
        ok = ~ep["fault"]
        return pose_mean_mcf(ep["pose_id"][ok], ep["mcf"][ok], n, allow_missing=True)[ids]

    return compare_to_free_fall(per_pose(free), per_pose(policy), bootstrap=0).TdM


def verdict(row: dict) -> bool:
    """Whether a variant's comparison with the baseline is within :data:`BUDGET`."""
    ok = (
        row["mcf_change_median"] < BUDGET["mcf_median"]
        and row["mcf_change_max"] < BUDGET["mcf_max"]
        and row["impact_body_agree"] >= BUDGET["impact_body"]
    )
    if row.get("tdm_points") is not None:
        ok = ok and abs(row["tdm_points"]) < BUDGET["tdm_points"]
    return bool(ok)


def run_config(
    variant: Variant, ids: np.ndarray, episodes: int, device: str, actor, policy_episodes: int, seed: int
) -> dict:
    """The free falls (and, with ``actor``, the policy's episodes and their free falls) of one config."""
    from warpfall.study.protocol.episodes import run_fixed_episodes

    cfg = variant.config(EnvConfig(seed=seed))
    grid = pose_grid()
    t0 = time.perf_counter()

    def run(count: int, policy=None) -> dict[str, np.ndarray]:
        n = len(ids) * count
        return run_fixed_episodes(grid, ids, count, cfg, device, policy, batch_worlds=n, progress=False)

    out = {"free": run(episodes)}
    if actor is not None:
        out["free_p"] = run(policy_episodes)
        out["policy"] = run(policy_episodes, lambda obs, pose: actor(obs))
        out["tdm"] = tdm(out["free_p"], out["policy"], ids)
    out["wall_s"] = time.perf_counter() - t0
    return out


def markdown(result: dict) -> str:
    """The report: one row per variant against the baseline, and the verdict."""
    c = result["config"]
    lines = [
        f"# Accuracy of simulation variants ({c['poses']} poses x {c['episodes']} free falls, "
        f"{result['device']})",
        "",
        f"`{result['command']}`",
        "",
        f"Baseline TΔM: {_pct(result['baseline'].get('tdm'))} ({c['policy'] or 'no policy'}, "
        f"{c['policy_episodes']} episodes per pose). Budget: median |Mcf change| < "
        f"{100 * BUDGET['mcf_median']:g} %, largest < {100 * BUDGET['mcf_max']:g} %, impact body "
        f">= {100 * BUDGET['impact_body']:g} %, |TΔM difference| < {BUDGET['tdm_points']} points.",
        "",
        "| variant | Mcf ratio (median) | median |change| | largest |change| | impact body agrees | "
        "TΔM | TΔM difference [points] | faulted | within budget |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in result["variants"]:
        d = "-" if r.get("tdm_points") is None else f"{r['tdm_points']:+.2f}"
        lines.append(
            f"| `{r['variant']}` | {r['mcf_ratio_median']:.4f} | {100 * r['mcf_change_median']:.3f} % | "
            f"{100 * r['mcf_change_max']:.3f} % | {100 * r['impact_body_agree']:.1f} % | "
            f"{_pct(r.get('tdm'))} | {d} | {r['faulted']} | {'yes' if r['within_budget'] else 'NO'} |"
        )
    return "\n".join(lines) + "\n"


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.2f} %"


def _error(msg: str) -> int:
    print(f"accuracy: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variant", action="append", required=True, help="EnvConfig overrides (repeatable)")
    ap.add_argument("--device", help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument("--episodes", type=int, default=1, help="free falls per pose (default 1)")
    ap.add_argument("--policy", type=Path, help="a policy file: also compare its TΔM")
    ap.add_argument("--policy-episodes", type=int, default=4, help="policy episodes per pose (default 4)")
    ap.add_argument("--every", type=int, help="every N-th grid pose (default 1; 125 on the CPU)")
    ap.add_argument("--poses", type=int, nargs="+", help="only these grid pose ids (instead of --every)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=paths.RUNS / "accuracy", help="default runs/accuracy")
    ap.add_argument("--overwrite", action="store_true", help="replace committed results in --out")
    args = ap.parse_args(argv)
    n_poses = pose_grid().num_poses
    try:
        variants = parse_variants(args.variant)
    except ValueError as exc:
        return _error(str(exc))
    for name in ("episodes", "policy_episodes", "every"):
        value = getattr(args, name)
        if value is not None and value <= 0:
            return _error(f"--{name.replace('_', '-')} must be a positive integer, got {value}")
    if args.poses is not None and (min(args.poses) < 0 or max(args.poses) >= n_poses):
        return _error(f"--poses must be grid pose ids 0..{n_poses - 1}, got {args.poses}")
    if args.policy is not None and not args.policy.is_file():
        return _error(f"--policy {args.policy}: no such file")
    try:
        check_writable_dir(args.out, "--out")
        refuse_to_replace([args.out / "accuracy.md", args.out / "accuracy.json"], args.overwrite)
    except ValueError as exc:
        return _error(str(exc))
    from warpfall.provenance import provenance
    from warpfall.sim.config import NUM_BASE_OBS
    from warpfall.sim.env import resolve_device

    device = resolve_device(args.device)
    actor = None
    if args.policy is not None:
        from warpfall.study.protocol.methods import load_actor

        try:
            actor = load_actor(args.policy, device, num_obs=NUM_BASE_OBS)[0]
        except Exception as exc:  # a file that is no policy: say so, no traceback
            return _error(str(exc))
    every = args.every if args.every is not None else (125 if device == "cpu" else 1)
    ids = np.arange(0, n_poses, every) if args.poses is None else np.unique(args.poses)
    runs = {
        v.label: run_config(v, ids, args.episodes, device, actor, args.policy_episodes, args.seed)
        for v in (BASELINE, *variants)
    }
    base = runs[BASELINE.label]
    rows = []
    for v in variants:
        run = runs[v.label]
        row = {"variant": v.label, **compare_free_falls(base["free"], run["free"]), "wall_s": run["wall_s"]}
        if actor is not None:
            row["tdm"] = run["tdm"]
            row["tdm_points"] = 100.0 * (run["tdm"] - base["tdm"])
        row["within_budget"] = verdict(row)
        rows.append(row)
    prov = provenance(device)
    result = {
        "command": prov["command"],
        "device": prov["device_name"],
        "config": {
            "poses": len(ids),
            "pose_ids": ids.tolist(),
            "episodes": args.episodes,
            "policy": None if args.policy is None else str(args.policy),
            # which file it was: a committed policy can be replaced after the call
            "policy_sha256": None if args.policy is None else file_sha256(args.policy),
            "policy_episodes": args.policy_episodes if actor is not None else None,
            "seed": args.seed,
        },
        "budget": BUDGET,
        "baseline": {"tdm": base.get("tdm"), "wall_s": base["wall_s"]},
        "variants": rows,
        "provenance": prov,
    }
    atomic_write_text(args.out / "accuracy.json", json.dumps(result, indent=1) + "\n")
    text = markdown(result)
    atomic_write_text(args.out / "accuracy.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
