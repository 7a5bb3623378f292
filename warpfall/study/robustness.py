"""How far the policies carry: every committed method against free fall under each perturbation.

    python -m warpfall.study.robustness                # GPU: 625 poses x 10 episodes, every row
    python -m warpfall.study.robustness --list         # the rows and their EnvConfig settings
    python -m warpfall.study.robustness --rows nominal "latency 1 step" --poses 10 135 --episodes 2

Each row changes one thing of the simulated robot or its start (:data:`ROWS`, the EnvConfig
perturbations of issue #22) and runs Table IV's paired protocol under it
(:func:`warpfall.study.evaluation.evaluate_methods`): free fall and every method on the same poses,
with the same seeds, so that under a perturbation drawn per episode free fall and the policy meet
the same perturbed robot. TΔM and TS (with 95 % bootstrap intervals over poses) compare each method
with free fall *under the same perturbation*; the free-fall columns compare that free fall with the
nominal one. On a machine without CUDA the default is small and says so: 5 poses x 1 episode, 3 rows,
into ``results/cpu/robustness/``. Writes ``robustness.md`` and ``robustness.json`` (with provenance)
atomically, again after every row (``"complete": false`` until the last).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from warpfall import paths

ROWS: dict[str, dict] = {
    "nominal": {},
    "mass +10 %": {"mass_scale": 1.1},
    "mass -10 %": {"mass_scale": 0.9},
    "mass ±10 % per body": {"mass_scale": (0.9, 1.1)},
    "contact 0.01 s": {"contact_timeconst": 0.01},
    "contact 0.04 s": {"contact_timeconst": 0.04},
    "contact damping ratio 0.5": {"contact_dampratio": 0.5},
    "friction 0.5x": {"friction": 0.5},
    "friction 1.5x": {"friction": 1.5},
    "ball damping 5": {"ball_damping": 5.0},
    "latency 1 step": {"action_latency": 1},
    "obs noise 0.05": {"obs_noise_std": 0.05},
    "tilt 5°": {"tilt_deg": (5.0, 5.0)},
    "push 0.3 m/s": {"push_speed": 0.3},
    "all random": {
        "mass_scale": (0.9, 1.1),
        "contact_timeconst": (0.01, 0.04),
        "friction": (0.5, 1.5),
        "action_latency": (0, 1),
        "obs_noise_std": 0.02,
        "tilt_deg": (0.5, 5.0),
        "push_speed": (0.0, 0.3),
    },
}
"""Row name -> the EnvConfig settings of its perturbation (model units: 1, s, N m s/rad, deg, m/s)."""
CPU_ROWS = ("nominal", "contact 0.01 s", "latency 1 step")
CPU_POSES = (10, 135, 260, 385, 510)
GPU_EPISODES = 10
OUT_GPU = paths.RESULTS / "robustness"
OUT_CPU = paths.RESULTS / "cpu" / "robustness"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", nargs="+", default=None, help="row names (--list); default every row")
    ap.add_argument("--list", action="store_true", help="print the rows and their settings, then stop")
    ap.add_argument(
        "--method",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="as evaluate.py (default policies/)",
    )
    ap.add_argument("--policies", type=Path, default=paths.POLICIES)
    ap.add_argument("--clustering", type=Path, default=paths.RESULTS / "clusters.json")
    ap.add_argument("--episodes", type=int, default=None, help=f"per pose ({GPU_EPISODES}; 1 on the CPU)")
    ap.add_argument("--poses", type=int, nargs="*", default=None, help="pose ids (all 625; 5 on the CPU)")
    ap.add_argument("--device", default=None, help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch-worlds", type=int, default=None, help="worlds per batch (12500 GPU, 64 CPU)")
    ap.add_argument(
        "--out", type=Path, default=None, help="folder (results/robustness, CPU: results/cpu/...)"
    )
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def check_rows(names: list[str]) -> list[str]:
    """The named rows, or a ValueError naming the unknown ones and the accepted names."""
    unknown = [n for n in names if n not in ROWS]
    if unknown:
        raise ValueError(f"unknown robustness rows {unknown}; accepted: {list(ROWS)} (see --list)")
    return sorted(dict.fromkeys(names), key=lambda n: n != "nominal")  # nominal first: the reference


def free_fall_summary(free: np.ndarray, nominal: np.ndarray | None, episodes: dict) -> dict:
    """Free fall under a perturbation: mean over poses of the pose-mean Mcf [N], its ratio to the
    nominal free fall on the same poses (paired), and the mean impact time [s]."""
    ok = ~episodes["fault"]
    return {
        "mcf_mean_N": float(np.mean(free)),
        "mcf_ratio_to_nominal": None if nominal is None else float(np.mean(free / nominal)),
        "impact_time_mean_s": float(np.mean(episodes["impact_time"][ok])),
    }


def _pct(v: float | None, signed: bool = True) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{100.0 * v:+.1f}" if signed else f"{100.0 * v:.1f}"


def format_markdown(doc: dict) -> str:
    """The two tables of a robustness document: free fall per row, then each method per row."""
    p = doc["provenance"]
    lines = [
        f"# Robustness: {len(doc['rows'])} perturbations x {len(doc['methods'])} methods",
        "",
        f"Device {p['device_name']} ({p['device']}), {doc['poses']} poses x {doc['episodes']} episodes, "
        f"seed {doc['seed']}, commit {p['commit']}; command `{p['command']}`."
        + ("" if doc["complete"] else " **Incomplete: the run stopped before its last row.**"),
        "",
        "Each row runs Table IV's paired protocol under one perturbation (EnvConfig settings in "
        "`robustness.json`); ΔM compares a method with free fall *under the same perturbation*.",
        "",
        "## Free fall",
        "",
        "| perturbation | mean Mcf (kN) | Mcf / nominal | impact time (s) |",
        "|---|---|---|---|",
    ]
    for r in doc["rows"]:
        f = r["free_fall"]
        ratio = "n/a" if f["mcf_ratio_to_nominal"] is None else f"{f['mcf_ratio_to_nominal']:.3f}"
        lines.append(
            f"| {r['name']} | {f['mcf_mean_N'] / 1e3:.2f} | {ratio} | {f['impact_time_mean_s']:.2f} |"
        )
    lines += [
        "",
        "## Methods against free fall",
        "",
        "TΔM and TS in percent, 95 % percentile-bootstrap intervals over poses.",
        "",
        "| perturbation | method | TΔM (%) | TΔM CI (%) | TS (%) | TS CI (%) | faults |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        for name, m in r["methods"].items():
            lines.append(
                f"| {r['name']} | {name} | {_pct(m['TdM'])} | [{_pct(m['TdM_ci_low'])}, "
                f"{_pct(m['TdM_ci_high'])}] | {_pct(m['TS'], False)} | [{_pct(m['TS_ci_low'], False)}, "
                f"{_pct(m['TS_ci_high'], False)}] | {m['faults']} |"
            )
    return "\n".join(lines) + "\n"


def write_document(out: Path, doc: dict) -> dict[str, Path]:
    """``robustness.json`` and ``robustness.md`` in ``out``, each atomically."""
    from warpfall.io import atomic_write_text

    return {
        "json": atomic_write_text(out / "robustness.json", json.dumps(doc, indent=1, allow_nan=False) + "\n"),
        "md": atomic_write_text(out / "robustness.md", format_markdown(doc)),
    }


def _jsonable(value):
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, tuple):
        return list(value)
    return value


def run(args: argparse.Namespace) -> int:
    if args.list:
        for name, settings in ROWS.items():
            print(f"{name!r}: {settings or 'the model as it is'}")
        return 0
    from warpfall.ppo import CheckpointError
    from warpfall.provenance import provenance
    from warpfall.sim import robot
    from warpfall.sim.config import EnvConfig
    from warpfall.sim.env import resolve_device
    from warpfall.sim.poses import PoseError
    from warpfall.sim.scenarios import pose_grid
    from warpfall.study.clustering import ClusteringFileError, load_clustering
    from warpfall.study.evaluation import evaluate_methods
    from warpfall.study.tables import table_iv_methods

    try:
        device = resolve_device(args.device)
        cpu = device == "cpu"
        small = cpu and args.episodes is None and args.poses is None and args.rows is None
        episodes = args.episodes if args.episodes is not None else (1 if cpu else GPU_EPISODES)
        if episodes <= 0:
            raise ValueError(f"--episodes must be a positive integer, got {episodes}")
        rows = check_rows(args.rows if args.rows is not None else list(CPU_ROWS if small else ROWS))
        grid = pose_grid()
        if args.poses is not None:
            ids = np.asarray(args.poses, np.int64)
        else:
            ids = np.asarray(CPU_POSES if cpu else np.arange(grid.num_poses), np.int64)
        if ids.size == 0 or ids.min() < 0 or ids.max() >= grid.num_poses:
            raise PoseError(f"--poses must be pose ids in [0, {grid.num_poses - 1}], got {ids.tolist()}")
        if args.batch_worlds is not None and args.batch_worlds <= 0:
            raise ValueError(f"--batch-worlds must be a positive integer, got {args.batch_worlds}")
        cfgs = {n: EnvConfig(seed=args.seed, **ROWS[n]) for n in rows}  # every setting checked first
        out = args.out or (OUT_CPU if cpu else OUT_GPU)
        from warpfall.io import check_writable_dir

        check_writable_dir(out, "--out")
        if small:
            print(
                f"no CUDA device: a small CPU robustness run, {len(ids)} poses x 1 episode, "
                f"{len(rows)} rows, into {out} (the full table: 625 poses x {GPU_EPISODES} episodes x "
                f"{len(ROWS)} rows on a GPU; pass --poses/--episodes/--rows to insist)",
                file=sys.stderr,
            )
        clustering = load_clustering(args.clustering, expected_model_id=robot.model_id(), expected_grid=grid)
        methods = table_iv_methods(
            SimpleNamespace(method=args.method, policies=args.policies), device, clustering
        )
        batch = args.batch_worlds or (64 if cpu else 12500)
    except (ValueError, FileNotFoundError, ClusteringFileError, CheckpointError, PoseError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    t0 = time.perf_counter()
    doc = {
        "provenance": provenance(device, model_id=robot.model_id()),
        "poses": int(ids.size),
        "pose_ids": ids.tolist(),
        "episodes": episodes,
        "seed": args.seed,
        "methods": [m.name for m in methods],
        "complete": False,
        "rows": [],
    }
    nominal = None
    for name in rows:
        cfg = cfgs[name]
        res = evaluate_methods(
            methods, grid, ids, episodes, cfg, device, clustering, batch, progress=not args.no_progress
        )
        if name == "nominal":
            nominal = res["free_fall"]
        doc["rows"].append(
            {
                "name": name,
                "settings": {k: _jsonable(v) for k, v in ROWS[name].items()},
                "free_fall": {
                    **free_fall_summary(res["free_fall"], nominal, res["free_episodes"]),
                    "faults": len(res["faults"]["free fall"]),
                    "pose_mcf_N": res["free_fall"].tolist(),
                },
                "methods": {
                    m: {
                        **{k: _jsonable(v) for k, v in r["comparison"].summary().items()},
                        "faults": len(res["faults"][m]),
                        "delta": r["comparison"].delta.tolist(),
                    }
                    for m, r in res["methods"].items()
                },
            }
        )
        doc["complete"] = name == rows[-1]
        doc["provenance"]["wall_s"] = round(time.perf_counter() - t0, 1)
        written = write_document(out, doc)
        print(f"robustness: row {name!r} done ({doc['provenance']['wall_s']} s)", file=sys.stderr)
    print(format_markdown(doc))
    print(f"robustness: wrote {written['md']} and {written['json']}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
