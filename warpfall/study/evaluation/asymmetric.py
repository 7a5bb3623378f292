"""Asymmetric poses (the paper's future work): every method against free fall on poses whose two
arms are set independently, with Table IV's paired protocol (docs/ASYMMETRIC.md).

Sample ``i`` of :func:`warpfall.sim.scenarios.asymmetric_poses` is simulated with
``symmetric=False`` (each arm at its own grid pose), ``episodes`` episodes keyed
``i * episodes + e`` as the grid poses are, so that free fall and every method meet the same
tilts. Each arm starts from its grid pose's start values (:mod:`warpfall.sim.start_poses`). The
multi-policy routes each sample by the gate of its two grid poses
(:func:`warpfall.study.clustering.gate.pair_cluster_table`, the rule of ``cluster_of_arms``) and
the single policy with cluster information observes the same gate's cluster.
``evaluate.py --asymmetric [N]`` writes ``table_asym.{md,csv,json}``, ``table_asym_per_sample.csv``
and ``table_asym.meta.json`` (last, with the outputs' hashes).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from warpfall.io import atomic_write_text
from warpfall.sim.config import EnvConfig
from warpfall.sim.poses import PoseGrid
from warpfall.sim.scenarios import AsymmetricPoses, asymmetric_pose_boxes
from warpfall.study.clustering import Clustering
from warpfall.study.clustering.gate import harder_cluster, pair_cluster_table
from warpfall.study.evaluation.outputs import method_cells, method_columns, write_meta
from warpfall.study.evaluation.run import evaluate_methods, fault_note
from warpfall.study.evaluation.tables import write_tables
from warpfall.study.protocol.methods import Method

STEM = "table_asym"
"""File stem of the asymmetric table and its companions."""

CPU_EVERY = 25
"""The CPU default evaluates every 25th sample (25 of the 625), one episode each."""


def evaluate_asymmetric(
    methods: list[Method],
    grid: PoseGrid,
    poses: AsymmetricPoses,
    sample_ids: np.ndarray,
    episodes: int,
    cfg: EnvConfig,
    device: str,
    clustering: Clustering,
    batch_worlds: int,
    progress: bool = True,
) -> dict:
    """Free fall and every method on samples ``sample_ids`` x ``episodes``: per-sample mean Mcf [N]
    and the comparisons (:func:`compare_to_free_fall`), in the layout of ``evaluate_methods``."""
    sample_ids = np.asarray(sample_ids, np.int64)

    def inputs(m: Method) -> tuple:
        lookup, on_batch = None, m.on_batch
        if m.num_clusters:  # the one-hot cluster id of the observation: the gate's, by grid-pose pair
            own = m.cluster_labels
            if own is not None and not np.array_equal(own, clustering.result(m.num_clusters).labels):
                raise ValueError(
                    f"method {m.name!r} was trained with the cluster ids of another clustering; pass that "
                    "clustering (--clustering) to gate its asymmetric poses"
                )
            lookup = (grid.values, pair_cluster_table(clustering, m.num_clusters))
        if m.route is not None:
            gated = pair_cluster_table(clustering, m.route_k)[poses.pair_ids]
            on_batch = lambda ids, route=m.route, gated=gated: route(gated[ids])  # noqa: E731
        elif m.on_batch is not None:
            raise ValueError(f"method {m.name!r} routes by grid pose id and cannot take asymmetric poses")
        return lookup, on_batch

    out = evaluate_methods(
        methods,
        grid,
        sample_ids,
        episodes,
        cfg,
        device,
        clustering,
        batch_worlds,
        progress,
        pose_count=poses.num_samples,
        method_inputs=inputs,
        boxes=(*asymmetric_pose_boxes(grid, poses), poses.pair_ids),
        symmetric=False,
    )
    return {**out, "poses": poses}


def write_per_sample_csv(path: Path, grid: PoseGrid, clustering: Clustering, k: int, result: dict) -> Path:
    """One row per sample: its ids, both arms' grid poses and start values [rad], each arm's cluster
    and the gate's (``k`` clusters), free-fall and per-method mean Mcf [N], ΔM and success."""
    poses: AsymmetricPoses = result["poses"]
    ids = result["pose_ids"]
    arms = poses.arms(grid)[ids]
    labels = clustering.result(k).labels
    c_right = labels[poses.right[ids]]
    c_left = labels[poses.left[ids]]
    c_gate = harder_cluster(clustering, k, c_right, c_left)
    names = list(result["methods"])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "sample_id",
            "pair_id",
            "right_pose_id",
            "left_pose_id",
            *(f"q_right_{n}" for n in grid.joint_names),
            *(f"q_left_{n}" for n in grid.joint_names),
            f"cluster_right_k{k}",
            f"cluster_left_k{k}",
            f"cluster_gate_k{k}",
            "mcf_free_fall",
            *method_columns(names),
        ]
    )
    for row, s in enumerate(ids):
        cells = [
            int(s),
            int(poses.pair_ids[s]),
            int(poses.right[s]),
            int(poses.left[s]),
            *(repr(float(q)) for q in arms[row]),
            int(c_right[row]),
            int(c_left[row]),
            int(c_gate[row]),
            repr(float(result["free_fall"][row])),
            *method_cells(result, row),
        ]
        w.writerow(cells)
    return atomic_write_text(path, buf.getvalue())


def write_asymmetric_outputs(
    out_dir: Path, grid: PoseGrid, clustering: Clustering, k: int, result: dict, extra: dict
) -> dict:
    """``table_asym.{md,csv,json}``, the per-sample CSV, then the meta file with their hashes."""
    rows = {name: r["comparison"] for name, r in result["methods"].items()}
    poses: AsymmetricPoses = result["poses"]
    n = len(result["pose_ids"])
    note = (
        f"Asymmetric poses: {n} of the {poses.num_samples} samples of the set (seed {poses.seed}), each "
        "arm at its own grid pose; the multi-policy's gate takes the harder of the two arms' clusters "
        "(docs/ASYMMETRIC.md). Rows are samples, not grid poses."
    )
    faults = fault_note(result)
    if faults:
        note += f"\n\nSimulation faults:\n{faults}"
    paths = {key: str(v) for key, v in write_tables(rows, out_dir / STEM, kind="iv", note=note).items()}
    paths["per_sample"] = str(
        write_per_sample_csv(out_dir / f"{STEM}_per_sample.csv", grid, clustering, k, result)
    )
    write_meta(out_dir / f"{STEM}.meta.json", paths, result, extra)
    return paths
