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


def per_pose_columns(per_pose_csv: Path, methods: list[str]) -> dict[str, np.ndarray]:
    """``pose_id``, ``mcf_free_fall`` and each method's ``delta[...]`` and ``mcf[...]`` columns,
    as arrays in the CSV's row order (methods without a column are left out)."""
    with per_pose_csv.open(newline="") as f:
        rows = list(csv.DictReader(f))
    keys = ["pose_id", "mcf_free_fall"]
    keys += [f"{c}[{m}]" for m in methods for c in ("delta", "mcf") if rows and f"delta[{m}]" in rows[0]]
    return {k: np.array([float(r[k]) for r in rows]) for k in keys}


def cluster_section(res: Path, methods: list[str]) -> list[str]:
    """Markdown lines: a row per cluster of the medium clustering (poses, free-fall mean Mcf, each
    method's mean ΔM and mean Mcf), then on how many poses each other method's ΔM is above the
    multi-policy's; ``[]`` without ``res/table_iv_per_pose.csv`` or ``res/clusters.json``."""
    from warpfall.study.clustering import load_clustering

    per_pose, clusters = res / "table_iv_per_pose.csv", res / "clusters.json"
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
    return lines
