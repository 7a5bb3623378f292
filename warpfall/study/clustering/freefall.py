"""Free-fall study and K-means clustering of the initial poses (paper §III-C).

Study (no policy: the arm targets are held), then clustering of its CSV::

    python -m warpfall.study.clustering.freefall            # 625 poses x 20 episodes -> results/freefall.csv
    python -m warpfall.study.clustering.freefall --cluster  # results/clusters.json + figures

On a machine without CUDA the study defaults to 2 episodes per pose, writes
results/cpu/freefall.csv (the committed GPU study stays as it is) and says so.

``--regime NAME`` (:mod:`warpfall.study.regimes`) runs the study under that regime's EnvConfig and
puts its CSV and clustering in results/regimes/<name>/ (the CPU study: results/cpu/regimes/<name>/).

The simulator, scikit-learn and matplotlib are imported inside the functions that use them, so that
``--help`` and a bad value answer before any of them loads.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from warpfall import paper, paths
from warpfall.committed import refuse_to_replace
from warpfall.provenance import write_provenance
from warpfall.sim import robot
from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid
from warpfall.study.clustering.features import freefall_pose_stats, read_freefall_csv, write_freefall_csv
from warpfall.study.clustering.file import Clustering

RESULTS = paths.RESULTS


def run_study(
    episodes: int,
    device: str,
    seed: int,
    out: Path,
    pose_ids: np.ndarray | None = None,
    batch_worlds: int = 12500,
    progress: bool = True,
    regime: str | None = None,
) -> dict[str, np.ndarray]:
    """Free-fall episodes of the grid poses, under regime ``regime``'s EnvConfig (``None``: the
    model's); writes the per-pose CSV and returns the statistics."""
    from warpfall.study.protocol.episodes import drop_faulted, run_fixed_episodes
    from warpfall.study.regimes import overrides

    grid = pose_grid()
    ids = np.arange(grid.num_poses) if pose_ids is None else np.asarray(pose_ids)
    t0 = time.perf_counter()
    ep = run_fixed_episodes(
        grid,
        ids,
        episodes,
        EnvConfig(seed=seed, **overrides(regime)),
        device,
        policy=None,
        batch_worlds=batch_worlds,
        progress=progress,
        desc="free fall",
    )
    wall = time.perf_counter() - t0
    ep, faults = drop_faulted(ep, ids, "free-fall study")  # a lost simulation has no statistics
    if faults:
        print(
            f"warning: {len(faults)} free-fall episodes faulted (non-finite state) and are left out; "
            f"[pose, episode]: {faults[:10]}",
            file=sys.stderr,
        )
    if pose_ids is None:
        stats = freefall_pose_stats(
            ep["pose_id"], ep["impact_time"], ep["impact_body"], ep["mcf"], num_poses=grid.num_poses
        )
    else:  # a subset of poses (tests, quick looks): the CSV lists only those
        local = np.searchsorted(ids, ep["pose_id"])
        stats = freefall_pose_stats(
            local, ep["impact_time"], ep["impact_body"], ep["mcf"], num_poses=len(ids)
        )
    write_freefall_csv(out, grid, stats, pose_ids=None if pose_ids is None else ids)
    write_provenance(
        out.with_suffix(".meta.json"),
        device,
        episodes=episodes,
        seed=seed,
        poses=int(len(ids)),
        wall_s=round(wall, 2),
        model_id=robot.model_id(),
        faults={"count": len(faults), "pose_episode": faults},
        regime=regime,
        env_overrides=overrides(regime),
    )
    return stats


def run_clustering(
    csv: Path, out: Path, sizes: dict[str, int], seed: int, n_init: int, ks=None
) -> Clustering:
    """K-means sweep over the study's features (``ks``: default the even k of 2..68); writes the
    clustering JSON and its figures."""
    from warpfall.sim.env import RobotLayout, load_robot_builder
    from warpfall.study.clustering.kmeans import DEFAULT_KS, cluster_poses
    from warpfall.study.clustering.plots import plot_feature_space, plot_silhouette

    ks = DEFAULT_KS if ks is None else ks
    grid = pose_grid()
    stats = read_freefall_csv(csv, grid=grid)
    sweep = cluster_poses(stats, ks=ks, seed=seed, n_init=n_init)
    clustering = Clustering(robot.model_id(), grid, sweep, chosen_sizes=sizes)
    clustering.save(out)
    plot_silhouette(clustering, out.parent / "silhouette.png")
    k = sizes.get("medium", 12)
    body_names = RobotLayout.from_builder(load_robot_builder()).body_names  # the study's body indices
    plot_feature_space(
        stats,
        clustering.result(k).labels,
        out.parent / f"clusters_k{k}.png",
        title=f"free-fall features of the {grid.num_poses} poses, k = {k}",
        body_names=body_names,
    )
    return clustering


def _sizes(text: str) -> dict[str, int]:
    vals = [int(v) for v in text.split(",")]
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"--sizes takes large,medium,small (e.g. 4,12,52), got {text!r}")
    return dict(zip(("large", "medium", "small"), vals, strict=True))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cluster", action="store_true", help="cluster an existing free-fall CSV")
    ap.add_argument(
        "--episodes",
        type=int,
        default=None,
        help=f"episodes per pose ({paper.EPISODES_PER_POSE}; 2 on the CPU)",
    )
    ap.add_argument("--poses", type=int, nargs="*", default=None, help="only these pose ids (default: all)")
    ap.add_argument("--device", default=None, help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch-worlds", type=int, default=None, help="worlds per batch (12500 GPU, 64 CPU)")
    ap.add_argument(
        "--csv",
        type=Path,
        default=None,
        help="study output / clustering input (default results/freefall.csv; the study on the "
        "CPU writes results/cpu/freefall.csv)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="clustering file (default results/clusters.json; with --regime results/regimes/<name>/)",
    )
    ap.add_argument(
        "--regime",
        default=None,
        help="run the study in this regime (warpfall.study.regimes: nominal, coupled_ball, "
        "weak_arms, push); outputs under results/regimes/<name>/",
    )
    ap.add_argument(
        "--sizes",
        type=_sizes,
        default=dict(paper.CLUSTER_SIZES),
        help="large,medium,small cluster counts (default 4,12,52)",
    )
    ap.add_argument("--n-init", type=int, default=10)
    ap.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the committed results/freefall.csv or clusters.json and its figures",
    )
    args = ap.parse_args(argv)
    try:
        from warpfall.study import regimes

        if args.regime is not None:
            regimes.check_regime(args.regime)  # before any work
        if args.out is None:
            args.out = regimes.clustering_file(args.regime) if args.regime else RESULTS / "clusters.json"
        if args.cluster:
            figures = [args.out.parent / "silhouette.png", *args.out.parent.glob("clusters_k*.png")]
            refuse_to_replace(
                [args.out, *figures], args.overwrite, "write them under runs/ with --out runs/clusters.json"
            )
            csv = args.csv or (regimes.freefall_csv(args.regime) if args.regime else RESULTS / "freefall.csv")
            if args.regime and not csv.is_file():
                raise FileNotFoundError(
                    f"no free-fall study {csv} for regime {args.regime!r}; run "
                    f"`python -m warpfall.study.freefall --regime {args.regime}` first (or pass --csv)"
                )
            args.out.parent.mkdir(parents=True, exist_ok=True)
            c = run_clustering(csv, args.out, args.sizes, args.seed, args.n_init)
            sil = [c.result(k).silhouette for k in c.ks]
            print(f"wrote {args.out}: silhouette {min(sil):.3f}..{max(sil):.3f} over k={c.ks[0]}..{c.ks[-1]}")
            for name, k in c.chosen_sizes.items():
                r = c.result(k)
                print(
                    f"  {name:6s} k={k:2d} silhouette={r.silhouette:.3f} sizes={r.sizes.tolist()} "
                    f"highest-force cluster={r.highest_force_cluster} "
                    f"(mean p95 Mcf {r.cluster_mcf_p95[r.highest_force_cluster]:.0f} N)"
                )
            return 0
        if args.episodes is not None and args.episodes <= 0:  # before the simulator loads
            raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
        from warpfall.sim.env import resolve_device

        device = resolve_device(args.device)
        cpu = device == "cpu"
        paper_episodes = paper.EPISODES_PER_POSE
        episodes = args.episodes if args.episodes is not None else (2 if cpu else paper_episodes)
        if args.episodes is None and cpu:
            print(
                f"no CUDA device: running 2 episodes per pose on the CPU (the paper uses {paper_episodes}; "
                f"pass --episodes {paper_episodes} to insist)"
            )
        if args.csv is None and args.regime is not None:
            gpu_csv = regimes.freefall_csv(args.regime)
            args.csv = RESULTS / "cpu" / gpu_csv.relative_to(RESULTS) if cpu else gpu_csv
        elif args.csv is None:
            args.csv = RESULTS / "cpu" / "freefall.csv" if cpu else RESULTS / "freefall.csv"
        refuse_to_replace(
            [args.csv, args.csv.with_suffix(".meta.json")],
            args.overwrite,
            "write it under runs/ with --csv runs/freefall.csv",
        )
        batch = args.batch_worlds or (64 if cpu else 12500)
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        stats = run_study(episodes, device, args.seed, args.csv, args.poses, batch, regime=args.regime)
        print(
            f"wrote {args.csv}{f' (regime {args.regime})' if args.regime else ''}: "
            f"{len(stats['mcf_mean'])} poses x {episodes} episodes; "
            f"Mcf mean {stats['mcf_mean'].mean():.0f} N, impact time median "
            f"{np.median(stats['impact_time_median']):.2f} s"
        )
        return 0
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
