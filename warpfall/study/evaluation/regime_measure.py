"""Screening the regimes of the clustering study: which falls are harder to catch with one motion.

    python -m warpfall.study.regimes measure --policy policies/single.pt --out runs/regimes/measure
    python -m warpfall.study.regimes measure --regimes nominal push --poses 0 313 --episodes 1

For each regime (:data:`warpfall.study.regimes.REGIMES`, nominal always first: the reference) it
runs Table IV's paired protocol (:func:`~warpfall.study.evaluation.run.evaluate_methods`, as the
robustness table does) on a sample of grid poses: free fall and the given nominal single policy on
the same poses and seeds, under that regime's EnvConfig. Per regime: free fall's mean Mcf, its
paired ratio to the nominal free fall, the mean impact time, which bodies take the largest force
(share of episodes, each pose's most frequent one, and how many distinct ones), and the policy's
TΔM / TS against free fall in the regime (how far a policy trained nominally transfers).
docs/REGIMES.md says how to read it: a screening measure, not the study.

The default poses are an orthogonal array of 25 grid poses, grid indices ``(a, b, a + b, a + 2b)``
mod 5 for ``a, b`` in 0..4: every pair of the four pose joints takes each of its 25 value pairs
once. Writes ``regimes_measure.md`` and ``regimes_measure.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from warpfall import paths
from warpfall.study.evaluation.args import CPU_BATCH_WORLDS, GPU_BATCH_WORLDS, batch_worlds_error
from warpfall.study.regimes import NOMINAL, REGIMES, RUNS, check_regime

DEFAULT_EPISODES = 2
OUT = RUNS / "measure"
STEM = "regimes_measure"


def spread_pose_ids(grid) -> np.ndarray:
    """The 25 pose ids of the orthogonal array of the module docstring, sorted."""
    indices = np.asarray(grid.indices)  # (poses, 4) grid indices of each pose
    values = int(indices.max()) + 1
    lookup = {tuple(int(v) for v in row): p for p, row in enumerate(indices)}
    ids = [
        lookup[(a, b, (a + b) % values, (a + 2 * b) % values)] for a in range(values) for b in range(values)
    ]
    return np.asarray(sorted(ids), np.int64)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m warpfall.study.regimes measure",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--regimes", nargs="+", default=None, help=f"regime names (default all: {', '.join(REGIMES)})"
    )
    ap.add_argument(
        "--policy",
        type=Path,
        default=paths.POLICIES / "single.pt",
        help="a nominal single policy file, no cluster id (default policies/single.pt)",
    )
    ap.add_argument("--poses", type=int, nargs="+", default=None, help="pose ids (default: 25 spread)")
    ap.add_argument("--episodes", type=int, default=DEFAULT_EPISODES, help="per pose (default 2)")
    ap.add_argument("--device", default=None, help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--batch-worlds",
        type=int,
        default=None,
        help=f"worlds per batch ({GPU_BATCH_WORLDS} GPU, {CPU_BATCH_WORLDS} CPU)",
    )
    ap.add_argument("--out", type=Path, default=OUT, help="folder (default runs/regimes/measure)")
    ap.add_argument("--overwrite", action="store_true", help="replace committed results in --out")
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def check_values(args: argparse.Namespace) -> list[str]:
    """The regimes asked for (nominal first, added if missing), or a ValueError for a bad value,
    before torch and the simulator load."""
    if args.episodes <= 0:
        raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
    if args.batch_worlds is not None and args.batch_worlds <= 0:
        raise ValueError(batch_worlds_error(args.batch_worlds))
    names = list(dict.fromkeys(args.regimes or REGIMES))
    for name in names:
        check_regime(name, "--regimes")
    return [NOMINAL, *(n for n in names if n != NOMINAL)]


def impact_bodies(episodes: dict, pose_ids: np.ndarray, body_names) -> dict:
    """Which bodies take the episodes' largest force: each body's share of the episodes, each pose's
    most frequent one, and how many distinct ones (over the poses' modes, over all episodes)."""
    ok = ~np.asarray(episodes["fault"], bool)
    body = np.asarray(episodes["impact_body"])[ok].astype(np.int64)
    pose = np.asarray(episodes["pose_id"])[ok].astype(np.int64)

    def name(b: int) -> str:
        return body_names[b] if 0 <= b < len(body_names) else "none"

    counts = Counter(name(int(b)) for b in body)
    total = max(1, int(body.size))
    modal = {}
    for p in pose_ids.tolist():
        mine = body[pose == p]
        if mine.size:
            modal[str(p)] = name(int(Counter(mine.tolist()).most_common(1)[0][0]))
    return {
        "share": {k: round(v / total, 4) for k, v in counts.most_common()},
        "pose_modal": modal,
        "distinct_pose_modal": len(set(modal.values())),
        "distinct_all": len(counts),
    }


def measure(args: argparse.Namespace, names: list[str]) -> dict:
    """The measurement document of ``names`` (nominal first)."""
    from warpfall.io import file_sha256
    from warpfall.provenance import provenance
    from warpfall.sim import robot
    from warpfall.sim.config import EnvConfig
    from warpfall.sim.device import resolve_device
    from warpfall.sim.poses import PoseError
    from warpfall.sim.scenarios import pose_grid
    from warpfall.study.evaluation.robustness import free_fall_summary
    from warpfall.study.evaluation.run import evaluate_methods, single_method
    from warpfall.study.protocol.methods import load_actor
    from warpfall.study.regimes import regime_mismatch

    device = resolve_device(args.device)
    grid = pose_grid()
    ids = np.asarray(args.poses, np.int64) if args.poses is not None else spread_pose_ids(grid)
    if ids.min() < 0 or ids.max() >= grid.num_poses:
        raise PoseError(f"--poses must be pose ids in [0, {grid.num_poses - 1}], got {ids.tolist()}")
    why = regime_mismatch(load_actor(args.policy, "cpu")[1].get("run_config"), None)
    if why is not None:
        raise ValueError(f"--policy {args.policy}: {why}; measure with a policy trained without --regime")
    method = single_method("policy", args.policy, device, None)
    batch = args.batch_worlds or (CPU_BATCH_WORLDS if device == "cpu" else GPU_BATCH_WORLDS)
    doc = {
        "provenance": provenance(device, model_id=robot.model_id()),
        "poses": int(ids.size),
        "pose_ids": ids.tolist(),
        "episodes": args.episodes,
        "seed": args.seed,
        "policy": str(args.policy),
        "policy_sha256": file_sha256(args.policy),
        "regimes": [],
    }
    nominal = None
    t0 = time.perf_counter()
    for name in names:
        cfg = EnvConfig(seed=args.seed, **REGIMES[name].overrides)
        res = evaluate_methods(
            [method], grid, ids, args.episodes, cfg, device, None, batch, progress=not args.no_progress
        )
        if name == NOMINAL:
            nominal = res["free_fall"]
        comparison = res["methods"]["policy"]["comparison"].summary()
        keys = ("TdM", "TdM_ci_low", "TdM_ci_high", "TS", "TS_ci_low", "TS_ci_high", "mcf_ratio")
        doc["regimes"].append(
            {
                "name": name,
                "description": REGIMES[name].description,
                "overrides": {
                    k: list(v) if isinstance(v, tuple) else v for k, v in REGIMES[name].overrides.items()
                },
                "free_fall": {
                    **free_fall_summary(res["free_fall"], nominal, res["free_episodes"]),
                    "faults": len(res["faults"]["free fall"]),
                    "pose_mcf_N": res["free_fall"].tolist(),
                },
                "impact_bodies": impact_bodies(res["free_episodes"], ids, res["body_names"]),
                "policy": {
                    **{k: None if comparison[k] != comparison[k] else comparison[k] for k in keys},
                    "faults": len(res["faults"]["policy"]),
                },
            }
        )
        print(f"regimes measure: {name} done ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    doc["provenance"]["wall_s"] = round(time.perf_counter() - t0, 1)
    return doc


def _pct(v) -> str:
    return "n/a" if v is None else f"{100 * v:.1f}"


def format_markdown(doc: dict) -> str:
    p = doc["provenance"]
    lines = [
        f"# Regimes: a screening of {len(doc['regimes'])} regimes",
        "",
        f"Device {p['device_name']} ({p['device']}), {doc['poses']} poses x {doc['episodes']} episodes, "
        f"seed {doc['seed']}, commit {p['commit']}; policy `{doc['policy']}`. Free fall and the policy "
        "on the same poses and seeds in each regime (Table IV's paired protocol); docs/REGIMES.md.",
        "",
        "| regime | mean Mcf (kN) | Mcf / nominal | impact time (s) | distinct impact bodies "
        "(pose modes / all) | most frequent impact bodies | policy TΔM (%) [95 % CI] | "
        "policy TS (%) [95 % CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["regimes"]:
        f, b, m = r["free_fall"], r["impact_bodies"], r["policy"]
        ratio = "n/a" if f["mcf_ratio_to_nominal"] is None else f"{f['mcf_ratio_to_nominal']:.3f}"
        top = ", ".join(f"{k} {100 * v:.0f} %" for k, v in list(b["share"].items())[:3])
        lines.append(
            f"| {r['name']} | {f['mcf_mean_N'] / 1e3:.2f} | {ratio} | {f['impact_time_mean_s']:.2f} | "
            f"{b['distinct_pose_modal']} / {b['distinct_all']} | {top} | {_pct(m['TdM'])} "
            f"[{_pct(m['TdM_ci_low'])}, {_pct(m['TdM_ci_high'])}] | {_pct(m['TS'])} "
            f"[{_pct(m['TS_ci_low'])}, {_pct(m['TS_ci_high'])}] |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        names = check_values(args)
        from warpfall.committed import refuse_to_replace
        from warpfall.io import atomic_write_text, check_writable_dir
        from warpfall.ppo import CheckpointError
        from warpfall.sim.poses import PoseError

        args.out.mkdir(parents=True, exist_ok=True)
        check_writable_dir(args.out, "--out")
        refuse_to_replace([args.out / f"{STEM}.json", args.out / f"{STEM}.md"], args.overwrite)
        try:
            doc = measure(args, names)
        except (CheckpointError, PoseError) as exc:
            raise ValueError(str(exc)) from None
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    md = format_markdown(doc)
    atomic_write_text(args.out / f"{STEM}.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    atomic_write_text(args.out / f"{STEM}.md", md)
    print(md)
    print(f"regimes measure: wrote {args.out / STEM}.{{md,json}}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
