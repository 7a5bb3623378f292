"""The report's Table IV by cluster: each method's mean ΔM and Mcf over the poses of each cluster
of the multi-policy's clustering (the medium size, k = 12), from ``table_iv_per_pose.csv``.

It says where the multi-policy's members stand against the single policies, cluster by cluster.
The section is empty without the per-pose CSV or ``clusters.json``.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from warpfall import paper
from warpfall.study.evaluation.tables import pct

MULTI = paper.METHODS[0].name  # Multi-policy with clustering
WRIST = "wrist_over_2x"  # the per-pose CSV's wrist columns: WRIST_FREE, then WRIST[<method>]
WRIST_FREE = f"{WRIST}_free_fall"


def per_pose_columns(per_pose_csv: Path, methods: list[str]) -> dict[str, np.ndarray]:
    """``pose_id``, ``mcf_free_fall`` and each method's ``delta[...]`` and ``mcf[...]`` columns,
    as arrays in the CSV's row order (methods without a column are left out)."""
    with per_pose_csv.open(newline="") as f:
        rows = list(csv.DictReader(f))
    keys = ["pose_id", "mcf_free_fall"]
    keys += [f"{c}[{m}]" for m in methods for c in ("delta", "mcf") if rows and f"delta[{m}]" in rows[0]]
    keys += [k for k in (WRIST_FREE, *(f"{WRIST}[{m}]" for m in methods)) if rows and k in rows[0]]
    return {k: np.array([float(r[k]) for r in rows]) for k in keys}


def wrist_table(cols: dict[str, np.ndarray], labels: np.ndarray, k: int, names: list[str]) -> list[str]:
    """Markdown lines: per cluster, free fall's and each method's share of episodes with a wrist
    over 2x its rating (mean over the cluster's poses, %); ``[]`` where the CSV has no such column."""
    passes = [("free fall", WRIST_FREE)] + [(m, f"{WRIST}[{m}]") for m in names]
    passes = [(n, c) for n, c in passes if c in cols]
    if not passes:
        return []
    lines = [
        "",
        "Wrist over twice its rating (6 N m), share of episodes in %, mean over the cluster's poses "
        "(the per-pose CSV's `wrist_over_2x` columns):",
        "",
        "| cluster | poses | " + " | ".join(n for n, _ in passes) + " |",
        "|---:|---:|" + "---:|" * len(passes),
    ]
    for c in range(k):
        at = labels == c
        if at.any():
            cells = " | ".join(f"{100 * np.nanmean(cols[col][at]):.1f}" for _, col in passes)
            lines.append(f"| {c} | {int(at.sum())} | {cells} |")
    return lines


def cluster_section(res: Path, methods: list[str], clustering: Path | None = None) -> list[str]:
    """Markdown lines: a row per cluster of the medium clustering (poses, free-fall mean Mcf, each
    method's mean ΔM and mean Mcf), then on how many poses each other method's ΔM is above the
    multi-policy's, then the wrist overload by cluster where the CSV has it; ``[]`` without
    ``res/table_iv_per_pose.csv`` or the clustering (default ``res/clusters.json``)."""
    from warpfall.study.clustering import load_clustering

    per_pose, clusters = res / "table_iv_per_pose.csv", clustering or res / "clusters.json"
    if not per_pose.is_file() or not clusters.is_file():
        return []
    km = load_clustering(clusters).chosen("medium")
    cols = per_pose_columns(per_pose, methods)
    names = [m for m in methods if f"delta[{m}]" in cols]
    labels = km.labels[cols["pose_id"].astype(np.int64)]
    lines = [
        "",
        f"## Table IV by cluster (k = {km.k}, the multi-policy's clustering)",
        "",
        "Mean over the poses of each cluster (`table_iv_per_pose.csv`, `clusters.json`): ΔM in %, then "
        "Mcf in kN; free fall's mean Mcf first.",
        "",
        "| cluster | poses | free fall Mcf [kN] | " + " | ".join(names) + " |",
        "|---:|---:|---:|" + "---|" * len(names),
    ]
    for c in range(km.k):
        at = labels == c
        if not at.any():
            continue
        cells = [
            f"{pct(cols[f'delta[{m}]'][at].mean(), '+.1f')} / {cols[f'mcf[{m}]'][at].mean() / 1e3:.2f}"
            for m in names
        ]
        free = cols["mcf_free_fall"][at].mean() / 1e3
        lines.append(f"| {c} | {int(at.sum())} | {free:.2f} | " + " | ".join(cells) + " |")
    if MULTI in names:
        multi = cols[f"delta[{MULTI}]"]
        ids = np.unique(labels)
        lines.append("")
        for m in (m for m in names if m != MULTI):
            delta = cols[f"delta[{m}]"]
            poses = int((delta > multi).sum())
            ahead = sum(bool(delta[labels == c].mean() > multi[labels == c].mean()) for c in ids)
            lines.append(
                f"- {m}: ΔM above the multi-policy's on {poses} of {len(multi)} poses; its cluster "
                f"mean above the multi-policy's in {ahead} of {len(ids)} clusters."
            )
    return lines + wrist_table(cols, labels, km.k, names)


def main(argv: list[str] | None = None) -> int:
    """Print the section for any evaluation folder (a CPU run's, say) beside the committed one."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(description="Table IV by cluster of an evaluate.py folder.")
    ap.add_argument("folder", type=Path, help="holds table_iv_per_pose.csv (evaluate.py --out)")
    ap.add_argument("--clustering", type=Path, default=Path("results/clusters.json"))
    args = ap.parse_args(argv)
    fixes = {
        args.folder / "table_iv_per_pose.csv": "give the folder evaluate.py --out wrote",
        args.clustering: "give a clusters.json with --clustering",
    }
    for f, fix in fixes.items():
        if not f.is_file():
            print(f"error: {f} does not exist: {fix}", file=sys.stderr)
            return 2
    methods = csv_methods(args.folder / "table_iv_per_pose.csv") or list(paper.TABLE_IV)
    print("\n".join(cluster_section(args.folder, methods, args.clustering)))
    return 0


def csv_methods(path: Path) -> list[str]:
    """The methods of a per-pose CSV, in its column order (its ``mcf[<method>]`` columns): an
    evaluation of ``--method NAME=PATH`` names its own."""
    import csv

    with open(path, newline="") as handle:
        header = next(csv.reader(handle), [])
    return [c[len("mcf[") : -1] for c in header if c.startswith("mcf[") and c.endswith("]")]


if __name__ == "__main__":
    raise SystemExit(main())
