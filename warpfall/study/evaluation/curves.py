"""Equal-budget curves: TΔM of each Table IV method at 25, 50, 75 and 100 % of its training budget,
against the environment samples and the GPU seconds those iterations took, with their intervals:
the data behind "the multi-policy converges faster".

    python -m warpfall.study.evaluation.curves --episodes 4 --final-episodes 20   # GPU: 625 poses
    python -m warpfall.study.evaluation.curves                                    # CPU: 5 poses x 1
    python -m warpfall.study.evaluation.curves --replot runs/curves/curves.json --out results/curves

The points of a method are its snapshots (``train.py --snapshots``, unpacked by ``lease.budget``
into ``policies/snapshots/<policy path without .pt>/it<it>.pt``) at the iteration each fraction
gives of its final policy's iterations (:func:`~warpfall.study.training.snapshots.snapshot_iteration`),
and its final policy file. The multi-policy at fraction ``q`` is its 12 members' snapshots at
``q``, gated by the clustering as the final set is (:func:`~warpfall.study.evaluation.run.members_method`).
Every point runs the Table IV protocol (:func:`~warpfall.study.evaluation.run.evaluate_methods`: the
grid poses, deterministic actions, paired free fall): the snapshots at ``--episodes`` per pose, the
final policies at ``--final-episodes`` (the table's 20 on a GPU), each group against free fall at
its own count. A missing snapshot (a run trained without them, or one a lease lost) is named per
method and the curve shows what there is.

Writes ``curves.json`` (every point: fraction, iteration, samples, GPU seconds, the Table IV
metrics with their intervals, the files and their SHA-256), ``curves.md`` and ``curves.png``
(:mod:`warpfall.study.evaluation.curves_report`) into ``--out`` (``results/curves``; on the CPU
``results/cpu/curves``), refusing to replace committed files without ``--overwrite``. The GPU
seconds come from the training records (``--training-runs``, ``results/training_runs``); a device
call that did not carry them writes n/a, and ``--replot`` here fills them in without simulating.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from warpfall import paper, paths
from warpfall.study.training.snapshots import STUDY_FRACTIONS, parse_fractions, snapshot_iteration

METHOD_RUNS = tuple(m.run for m in paper.METHODS)  # multi, single_cluster_info, single, curriculum
CPU_POSES = (10, 135, 260, 385, 510)  # the robustness table's CPU sample: one pose per first-joint value
GPU_EPISODES = 4
OUT_GPU = paths.RESULTS / "curves"
OUT_CPU = paths.RESULTS / "cpu" / "curves"
OUTPUTS = ("curves.json", "curves.md", "curves.png")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policies", type=Path, default=paths.POLICIES, help="the final policies (policies/)")
    ap.add_argument(
        "--snapshots", type=Path, default=None, help="their snapshots (default POLICIES/snapshots)"
    )
    ap.add_argument(
        "--training-runs",
        type=Path,
        default=paths.RESULTS / "training_runs",
        help="the runs' configs and TensorBoard events, for the GPU seconds (results/training_runs)",
    )
    ap.add_argument("--clustering", type=Path, default=paths.RESULTS / "clusters.json")
    ap.add_argument(
        "--methods", nargs="+", choices=METHOD_RUNS, default=None, help="some of Table IV's (default all)"
    )
    ap.add_argument(
        "--fractions",
        type=_fractions,
        default=STUDY_FRACTIONS,
        help="the snapshots' fractions of each budget (default "
        + ",".join(f"{q:g}" for q in STUDY_FRACTIONS)
        + ")",
    )
    ap.add_argument(
        "--episodes",
        type=int,
        default=None,
        help=f"per pose for the snapshots ({GPU_EPISODES}; 1 on the CPU)",
    )
    ap.add_argument(
        "--final-episodes",
        type=int,
        default=None,
        help=f"per pose for the final policies ({paper.EPISODES_PER_POSE}, Table IV's; CPU: --episodes)",
    )
    ap.add_argument(
        "--poses", type=int, nargs="+", default=None, help=f"pose ids (all {paper.GRID_POSES}; CPU: 5)"
    )
    ap.add_argument("--device", default=None, help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch-worlds", type=int, default=None, help="worlds per batch (12500 GPU, 64 CPU)")
    ap.add_argument("--out", type=Path, default=None, help="folder (results/curves; CPU: results/cpu/curves)")
    ap.add_argument("--overwrite", action="store_true", help="replace committed files in OUT")
    ap.add_argument(
        "--replot",
        type=Path,
        metavar="CURVES_JSON",
        help="no simulation: read a curves.json, take the axes again from --training-runs and write "
        "the three files (into --out, default its folder)",
    )
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def _fractions(text: str) -> tuple[float, ...]:
    try:
        return parse_fractions(text, "--fractions")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--fractions: ")) from None


def check_values(args: argparse.Namespace) -> None:
    """A ValueError (value, what is accepted, the fix) for arguments no device makes right, before
    torch and the simulator load."""
    for flag in ("episodes", "final_episodes", "batch_worlds"):
        value = getattr(args, flag)
        if value is not None and value <= 0:
            raise ValueError(f"--{flag.replace('_', '-')} must be a positive integer, got {value}")
    n = paper.GRID_POSES
    if args.poses is not None and (min(args.poses) < 0 or max(args.poses) >= n):
        raise ValueError(f"--poses must be grid pose ids in [0, {n - 1}], got {args.poses}")
    if not args.fractions:
        raise ValueError("--fractions is empty; give e.g. --fractions 0.25,0.5,0.75")
    if args.replot is not None and not args.replot.is_file():
        raise FileNotFoundError(f"--replot {args.replot}: no such file; pass the curves.json a run wrote")
    if args.replot is None and not args.policies.is_dir():
        raise FileNotFoundError(f"--policies {args.policies} is not a folder; pass the one with Table IV's")


# ---------------------------------------------------------------------------- the points


@dataclass
class Point:
    """One policy of a method's curve: after ``iteration + 1`` iterations, from ``files`` (one, or
    the ``k`` members' of a multi-policy)."""

    fraction: float
    iteration: int
    files: list[Path]
    k: int = 0


@dataclass
class Curve:
    """A Table IV method's points, the runs that trained it, its final iterations, and what is missing."""

    method: paper.PaperMethod
    runs: list[str]
    iterations: int
    samples_per_iteration: int
    points: list[Point] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)


def _header(path: Path) -> dict[str, Any]:
    """A policy file's metadata (no network built)."""
    import torch

    data = torch.load(path, map_location="cpu", weights_only=True)
    return {k: v for k, v in data.items() if not k.endswith("state_dict")}


def plan_curve(method: paper.PaperMethod, policies: Path, snapshots: Path, fractions) -> Curve:
    """The points of ``method`` (its final policy under ``policies``, its snapshots under
    ``snapshots``) at ``fractions``; a fraction whose snapshot (any member's) is missing or holds
    another iteration is named in ``missing``."""
    from warpfall.study.evaluation.curves_report import samples_per_iteration
    from warpfall.study.protocol.manifest import read_manifest

    final = policies / method.policy
    if final.is_dir():
        manifest, files = read_manifest(final)
        k = int(manifest["k"])
        folders = [snapshots / method.policy / f.stem for f in files]
    else:
        files, k, folders = [final], 0, [snapshots / method.policy.removesuffix(".pt")]
    headers = [_header(f) for f in files]
    runs = [(h.get("run_config") or {}).get("method") or method.run for h in headers]
    totals = [int(h["iteration"]) + 1 for h in headers]
    samples = sum(samples_per_iteration(h["run_config"]) for h in headers)
    curve = Curve(method, runs, totals[0], samples)
    if len(set(totals)) > 1:
        curve.missing.append(f"members trained {sorted(set(totals))} iterations; each snapshot is its own")
    for q in fractions:
        its = [snapshot_iteration(q, n) for n in totals]
        if its[0] >= totals[0] - 1:
            continue  # a run too short for this fraction: its final policy
        paths_q = [folder / f"it{it}.pt" for folder, it in zip(folders, its, strict=True)]
        absent = [p for p in paths_q if not p.is_file()]
        wrong = [p for p in paths_q if p.is_file() and int(_header(p)["iteration"]) != int(p.stem[2:])]
        if absent or wrong:
            shown = absent or wrong
            what = "no" if absent else "a wrong iteration in"
            more = f" and {len(shown) - 1} more" if len(shown) > 1 else ""
            curve.missing.append(f"{100 * q:.0f} % (iteration {its[0]}): {what} {shown[0]}{more}")
            continue
        curve.points.append(Point(q, its[0], paths_q, k))
    curve.points.append(Point(1.0, totals[0] - 1, files, k))
    return curve


def point_name(curve: Curve, point: Point) -> str:
    return f"{curve.method.name} @ {100 * point.fraction:.0f} %"


def load_point(curve: Curve, point: Point, device: str, clustering):
    """The :class:`~warpfall.study.protocol.methods.Method` of one point."""
    from warpfall.study.evaluation.run import members_method, single_method

    name = point_name(curve, point)
    if point.k:
        return members_method(name, point.files, point.k, device, clustering, point.files[0].parent.parent)
    return single_method(name, point.files[0], device, clustering)


def _number(v: Any) -> Any:
    return None if isinstance(v, float) and math.isnan(v) else v


def evaluate_curves(curves: list[Curve], ids, episodes: int, final_episodes: int, args, device) -> dict:
    """Every point of ``curves`` on the Table IV protocol (snapshots, then final policies, unless both
    counts agree: one simulation); the curves document without its axes."""
    import numpy as np

    from warpfall.io import file_sha256
    from warpfall.provenance import provenance
    from warpfall.sim import robot
    from warpfall.sim.config import EnvConfig
    from warpfall.sim.scenarios import pose_grid
    from warpfall.study.clustering import load_clustering
    from warpfall.study.evaluation.run import evaluate_methods, fault_note

    grid = pose_grid()
    clustering = load_clustering(args.clustering, expected_model_id=robot.model_id(), expected_grid=grid)
    batch = args.batch_worlds or (64 if device == "cpu" else 12500)
    cfg = EnvConfig(seed=args.seed)
    every = [(c, p) for c in curves for p in c.points]
    groups = {episodes: [cp for cp in every if cp[1].fraction < 1]}
    groups.setdefault(final_episodes, []).extend(cp for cp in every if cp[1].fraction == 1)
    rows: dict[str, dict[str, Any]] = {}
    for eps, todo in groups.items():
        if not todo:
            continue
        methods = [load_point(c, p, device, clustering) for c, p in todo]
        result = evaluate_methods(
            methods,
            grid,
            np.asarray(ids, np.int64),
            eps,
            cfg,
            device,
            clustering,
            batch,
            not args.no_progress,
        )
        note = fault_note(result)
        if note:
            print("warning: simulation faults\n" + note, file=sys.stderr)
        for m in methods:
            r = result["methods"][m.name]
            rows[m.name] = {
                "episodes": eps,
                "faults": len(result["faults"][m.name]),
                **{k: _number(v) for k, v in r["comparison"].summary().items()},
                "sources": [str(s) for s in m.sources],
                "sources_sha256": [file_sha256(s) for s in m.sources],
            }
    doc = {
        "provenance": provenance(device, model_id=robot.model_id()),
        "poses": len(ids),
        "pose_ids": [int(i) for i in ids],
        "episodes": episodes,
        "final_episodes": final_episodes,
        "seed": args.seed,
        "fractions": list(args.fractions),
        "methods": {},
    }
    for c in curves:
        points = [
            {
                "fraction": p.fraction,
                "iteration": p.iteration,
                "samples_per_iteration": c.samples_per_iteration,
            }
            | rows[point_name(c, p)]
            for p in c.points
        ]
        doc["methods"][c.method.name] = {
            "label": c.method.label,
            "runs": c.runs,
            "iterations": c.iterations,
            "missing": c.missing,
            "points": points,
        }
    return doc


# ---------------------------------------------------------------------------- command line


def run(args: argparse.Namespace) -> int:
    """The curves (or ``--replot``) for parsed ``args``; 2 on bad input."""
    from warpfall.committed import refuse_to_replace
    from warpfall.io import check_writable_dir

    try:
        check_values(args)
        if args.replot is not None:
            from warpfall.study.evaluation.curves_report import add_axes, write_curves

            out = args.out or args.replot.parent
            check_writable_dir(out, "--out")
            refuse_to_replace([out / f for f in OUTPUTS], args.overwrite)
            doc = add_axes(json.loads(args.replot.read_text()), args.training_runs)
            written = write_curves(out, doc)
            print(f"curves: wrote {', '.join(str(p) for p in written.values())}", file=sys.stderr)
            return 0
        return _evaluate(args, check_writable_dir, refuse_to_replace)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _evaluate(args, check_writable_dir, refuse_to_replace) -> int:
    from warpfall.ppo import CheckpointError
    from warpfall.sim.device import resolve_device
    from warpfall.sim.poses import PoseError
    from warpfall.study.clustering import ClusteringFileError
    from warpfall.study.evaluation.curves_report import add_axes, curves_markdown, write_curves

    try:
        device = resolve_device(args.device)
        cpu = device == "cpu"
        small = cpu and args.episodes is None and args.poses is None
        episodes = args.episodes or (1 if cpu else GPU_EPISODES)
        final_episodes = args.final_episodes or (episodes if cpu else paper.EPISODES_PER_POSE)
        ids = args.poses if args.poses is not None else (CPU_POSES if cpu else range(paper.GRID_POSES))
        out = args.out or (OUT_CPU if cpu else OUT_GPU)
        check_writable_dir(out, "--out")
        refuse_to_replace([out / f for f in OUTPUTS], args.overwrite)
        if small:
            print(
                f"no CUDA device: small CPU curves, {len(CPU_POSES)} poses x 1 episode, into {out} (the "
                f"curves: {paper.GRID_POSES} poses x {GPU_EPISODES}, final policies x "
                f"{paper.EPISODES_PER_POSE}, on a GPU; pass --poses/--episodes to insist)",
                file=sys.stderr,
            )
        snapshots = args.snapshots or args.policies / "snapshots"
        curves = []
        for m in paper.METHODS:
            if args.methods is not None and m.run not in args.methods:
                continue
            if not (args.policies / m.policy).exists():
                print(f"note: no {args.policies / m.policy}, skipping '{m.name}'", file=sys.stderr)
                continue
            curves.append(plan_curve(m, args.policies, snapshots, args.fractions))
            for missing in curves[-1].missing:
                print(f"note: {m.name}: {missing}", file=sys.stderr)
        if not curves:
            raise FileNotFoundError(f"no Table IV policy under {args.policies}; pass --policies")
        doc = add_axes(
            evaluate_curves(curves, list(ids), episodes, final_episodes, args, device), args.training_runs
        )
    except (ValueError, FileNotFoundError, ClusteringFileError, CheckpointError, PoseError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    written = write_curves(out, doc)
    print(curves_markdown(doc))
    print(f"curves: wrote {', '.join(str(p) for p in written.values())}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
