"""The work of ``evaluate.py``: Table IV (every method on the pose grid), Table III (the
highest-force clusters), the asymmetric-pose table and heatmap replots, for its typed arguments
(:class:`~warpfall.study.evaluation.args.EvalArgs`)."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from warpfall import paper, paths
from warpfall.committed import refuse_to_replace
from warpfall.io import check_writable_dir
from warpfall.ppo import CheckpointError
from warpfall.provenance import git_commit, provenance
from warpfall.sim import robot
from warpfall.sim.config import EnvConfig
from warpfall.sim.device import resolve_device
from warpfall.sim.poses import PoseError
from warpfall.sim.scenarios import asymmetric_poses, pose_grid
from warpfall.study.clustering import Clustering, ClusteringFileError, load_clustering
from warpfall.study.evaluation import cpu_sample
from warpfall.study.evaluation.args import CPU_BATCH_WORLDS, GPU_BATCH_WORLDS, EvalArgs, batch_worlds_error
from warpfall.study.evaluation.asymmetric import (
    CPU_EVERY,
    STEM,
    evaluate_asymmetric,
    write_asymmetric_outputs,
)
from warpfall.study.evaluation.outputs import replot_delta_heatmap, write_outputs
from warpfall.study.evaluation.run import evaluate_methods, fault_note, load_method, single_method
from warpfall.study.evaluation.tables import format_table
from warpfall.study.protocol.methods import Method

RESULTS = paths.RESULTS
TABLE_III_SIZES = ("large", "medium", "small")


def table_iv_methods(
    specs: Sequence[str], policies: Path, device: str, clustering: Clustering
) -> list[Method]:
    """The methods of ``--method NAME=PATH`` ``specs``, else the paper's committed under ``policies``
    (those present; a note names each missing one)."""
    if specs:
        out = []
        for spec in specs:
            if "=" not in spec:
                raise ValueError(f"--method takes NAME=PATH, got {spec!r}")
            name, path = spec.split("=", 1)
            out.append(load_method(name, Path(path), device, clustering))
        return out
    out = []
    for m in paper.METHODS:
        p = policies / m.policy
        if p.exists():
            out.append(load_method(m.name, p, device, clustering))
        else:
            print(f"note: no {p}, skipping '{m.name}'", file=sys.stderr)
    if not out:
        raise FileNotFoundError(
            f"no policies found under {policies}; train them with train.py "
            "(see README) or name actors with --method NAME=PATH"
        )
    return out


def check_regimes(methods: Sequence[Method], regime: str | None) -> None:
    """A ValueError for a method whose policy file was trained in another regime than ``regime``
    (``None``: nominal), read from the file's stored run config; files without one pass."""
    from warpfall.study.protocol.methods import load_actor
    from warpfall.study.regimes import regime_mismatch

    asked = regime or "nominal"
    for m in methods:
        for source in m.sources:
            why = regime_mismatch(load_actor(source, "cpu")[1].get("run_config"), regime)
            if why is not None:
                trained = f"with train.py --regime {asked}" if regime else "without --regime"
                raise ValueError(
                    f"{m.name}: {source}: {why}; evaluate it with --regime set to the regime it was "
                    f"trained in (none for nominal), or pass a policy trained {trained}"
                )


def regime_paths(args: EvalArgs, cpu: bool) -> EvalArgs:
    """``args`` with the regime's default ``clustering`` and ``out`` filled in (see :class:`EvalArgs`)."""
    from warpfall.study import regimes

    if args.regime is None:
        return dataclasses.replace(args, clustering=args.clustering or RESULTS / "clusters.json")
    folder = regimes.results_dir(args.regime)
    clustering = args.clustering or regimes.clustering_file(args.regime)
    if args.clustering is None:
        regimes.check_clustering_exists(args.regime, clustering)
    out = args.out or (RESULTS / "cpu" / folder.relative_to(RESULTS) if cpu else folder)
    return dataclasses.replace(args, clustering=clustering, out=out)


def run_asymmetric(
    args: EvalArgs, asym, small, episodes, cfg, device, grid, clustering, batch, t0, commit
) -> dict:
    """``--asymmetric``: every method on the asymmetric pose set; returns the table rows."""
    n = asym.num_samples
    if args.poses is not None:
        ids = np.asarray(args.poses, np.int64)
    else:
        ids = np.arange(0, n, CPU_EVERY if small else 1)
    if ids.size == 0 or ids.min() < 0 or ids.max() >= n:
        raise PoseError(f"--poses with --asymmetric {n} must be sample ids in [0, {n - 1}]")
    methods = table_iv_methods(args.method, args.policies, device, clustering)
    check_regimes(methods, args.regime)
    result = evaluate_asymmetric(
        methods, grid, asym, ids, episodes, cfg, device, clustering, batch, progress=not args.no_progress
    )
    k = next((m.route_k for m in methods if m.route is not None), clustering.chosen_sizes["medium"])
    meta = provenance(
        device,
        commit=commit,
        episodes=episodes,
        seed=args.seed,
        poses=int(ids.size),
        asymmetric={"samples": n, "seed": asym.seed, "evaluated": int(ids.size), "gate_k": k},
        cpu_default=f"every {CPU_EVERY}th sample x 1 episode" if small else None,
        wall_s=round(time.perf_counter() - t0, 1),
        model_id=robot.model_id(),
    )
    write_asymmetric_outputs(args.out, grid, clustering, k, result, meta)
    warn_faults(result)
    rows = {name: r["comparison"] for name, r in result["methods"].items()}
    print(format_table(rows, kind="iv"))
    print(
        f"evaluate: wrote {args.out / STEM}.{{md,csv,json,meta.json}} and {STEM}_per_sample.csv "
        f"in {args.out} ({ids.size} of {n} asymmetric samples x {episodes} episodes)",
        file=sys.stderr,
    )
    return rows


def warn_faults(result: dict) -> None:
    """Episodes the simulator lost (non-finite state), on stderr; they are also in the meta file."""
    note = fault_note(result)
    if note:
        print("warning: simulation faults\n" + note, file=sys.stderr)


def run(args: EvalArgs) -> int:
    """``evaluate.py``'s work for ``args``: Table IV, Table III, the asymmetric table or a heatmap
    replot; 2 on bad input."""
    try:
        overwrite = args.overwrite
        if args.replot_heatmap:
            stems = [csv.with_name(csv.name.removesuffix("_per_pose.csv")) for csv in args.replot_heatmap]
            refuse_to_replace(
                [p for stem in stems for p in (f"{stem}_delta_heatmap.png", f"{stem}.meta.json")],
                overwrite,
                "replot a copy of the CSV under runs/ (the figure is drawn beside it)",
            )
            grid, commit = pose_grid(), git_commit()  # before the first figure changes the checkout
            for csv in args.replot_heatmap:
                print(f"evaluate: wrote {replot_delta_heatmap(csv, grid, commit)}", file=sys.stderr)
            return 0
        asym = None
        if args.asymmetric is not None:  # the set first: a bad N is refused before any work
            asym = asymmetric_poses(pose_grid(), args.asymmetric)
        device = resolve_device(args.device)
        cpu = device == "cpu"
        episodes = args.episodes if args.episodes is not None else (1 if cpu else paper.EPISODES_PER_POSE)
        if episodes <= 0:
            raise ValueError(f"--episodes must be a positive integer, got {episodes}")
        small = cpu and args.episodes is None and args.poses is None
        args = regime_paths(args, cpu)
        if args.out is None:
            args = dataclasses.replace(args, out=RESULTS / "cpu" if cpu else paths.ROOT / "runs" / "results")
        if small:
            if asym is not None:
                what, full = f"every {CPU_EVERY}th sample", f"{asym.num_samples} samples"
            elif args.all_poses:
                what, full = cpu_sample.DESCRIPTION, f"{paper.GRID_POSES} poses"
            else:
                what, full = "the poses of each size's highest-force cluster", "the same poses"
            insist = (
                "--episodes and --poses"
                if args.all_poses or asym is not None
                else f"--episodes {paper.EPISODES_PER_POSE}"
            )
            print(
                f"no CUDA device: a small CPU evaluation, {what} x 1 episode, into {args.out} "
                f"(the full table: {full} x {paper.EPISODES_PER_POSE} episodes; pass {insist} to insist)",
                file=sys.stderr,
            )
        if args.batch_worlds is not None and args.batch_worlds <= 0:
            raise ValueError(batch_worlds_error(args.batch_worlds))
        batch = args.batch_worlds or (CPU_BATCH_WORLDS if cpu else GPU_BATCH_WORLDS)
        check_writable_dir(args.out, "--out")  # before any simulation: results are never lost at the end
        if args.json is not None:
            check_writable_dir(args.json.parent, "--json")
        stem = STEM if asym is not None else ("table_iv" if args.all_poses else "table_iii")
        refuse_to_replace([*args.out.glob(f"{stem}*"), *([args.json] if args.json else [])], overwrite)
        grid = pose_grid()
        clustering = load_clustering(args.clustering, expected_model_id=robot.model_id(), expected_grid=grid)
        from warpfall.study.regimes import overrides

        cfg = EnvConfig(seed=args.seed, **overrides(args.regime))
        t0, commit = time.perf_counter(), git_commit()  # the checkout the run starts from
        rows = {}
        if asym is not None:
            rows = run_asymmetric(
                args, asym, small, episodes, cfg, device, grid, clustering, batch, t0, commit
            )
        elif args.all_poses:
            if args.poses is not None:
                ids = np.asarray(args.poses, np.int64)
            else:
                ids = cpu_sample.stratified_pose_ids(grid) if small else np.arange(grid.num_poses)
            if ids.size == 0 or ids.min() < 0 or ids.max() >= grid.num_poses:
                raise PoseError(f"--poses must be pose ids in [0, {grid.num_poses - 1}]")
            methods = table_iv_methods(args.method, args.policies, device, clustering)
            check_regimes(methods, args.regime)
            result = evaluate_methods(
                methods, grid, ids, episodes, cfg, device, clustering, batch, progress=not args.no_progress
            )
            meta = provenance(
                device,
                commit=commit,
                episodes=episodes,
                seed=args.seed,
                poses=int(ids.size),
                regime=args.regime,
                env_overrides=overrides(args.regime),
                cpu_default=f"{cpu_sample.DESCRIPTION} x 1 episode" if small else None,
                wall_s=round(time.perf_counter() - t0, 1),
                model_id=robot.model_id(),
            )
            write_outputs(args.out, "table_iv", grid, result, "iv", meta)
            warn_faults(result)
            rows = {n: r["comparison"] for n, r in result["methods"].items()}
            print(format_table(rows, kind="iv"))
            if small and args.regime is None:  # the committed GPU table is the nominal one
                print(cpu_sample.gpu_comparison({n: 100 * r.TdM for n, r in rows.items()}, ids, grid))
            print(
                f"evaluate: wrote {args.out / 'table_iv'}.{{md,csv,json,meta.json}}, table_iv_per_pose.csv "
                f"and table_iv_delta_heatmap.png in {args.out}",
                file=sys.stderr,
            )
        else:
            for size in TABLE_III_SIZES:
                k = clustering.chosen_sizes[size]
                res = clustering.result(k)
                c = res.highest_force_cluster
                path = args.policies / "table_iii" / f"{size}.pt"
                if not path.is_file():
                    print(
                        f"note: no {path} (train it with `python train.py --cluster {c} --k {k}`), "
                        f"skipping '{size}'",
                        file=sys.stderr,
                    )
                    continue
                method = single_method(size.capitalize(), path, device, clustering)
                check_regimes([method], args.regime)
                ids = clustering.poses_of(k, c)
                result = evaluate_methods(
                    [method],
                    grid,
                    ids,
                    episodes,
                    cfg,
                    device,
                    clustering,
                    batch,
                    progress=not args.no_progress,
                )
                rows[method.name] = result["methods"][method.name]["comparison"]
                meta = provenance(
                    device,
                    commit=commit,
                    episodes=episodes,
                    seed=args.seed,
                    k=k,
                    cluster=int(c),
                    poses=int(len(ids)),
                    model_id=robot.model_id(),
                )
                write_outputs(args.out, f"table_iii_{size}", grid, result, "iii", meta)
                warn_faults(result)
            if not rows:
                raise FileNotFoundError(f"no Table III policies under {args.policies / 'table_iii'}")
            from warpfall.study.evaluation.tables import write_tables

            write_tables(rows, args.out / "table_iii", kind="iii")
            print(format_table(rows, kind="iii"))
            print(
                f"evaluate: wrote table_iii.{{md,csv,json}} and table_iii_<size>.* in {args.out}",
                file=sys.stderr,
            )
        if args.json is not None:
            from warpfall.io import atomic_write_text

            summary = {n: r.summary() for n, r in rows.items()}
            atomic_write_text(args.json, json.dumps(summary, indent=2) + "\n")
        return 0
    except (ValueError, FileNotFoundError, ClusteringFileError, CheckpointError, PoseError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
