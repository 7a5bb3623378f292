"""The CPU default of Table IV: a stratified sample of the grid poses, and how its table relates to
the committed GPU table.

A CPU run cannot afford the 625 poses x 20 episodes of the GPU table, so it evaluates 125 poses x 1
episode. "Every 5th pose id" would keep only elbow = 0 (pose id = i1*125 + i2*25 + i3*5 + i4), the
easiest poses to fall from. The sample here is a seeded 5^(4-1) fractional factorial design: the poses
whose seeded relabelled joint indices sum to 0 mod 5. Every value of every joint appears 25 times and
every pair of values of two joints 5 times, so no joint is held at one value.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from warpfall import paper, paths
from warpfall.sim.poses import PoseGrid

SAMPLE_SEED = 0  # fixed, so that every CPU run and the comparison below use the same poses
GPU_PER_POSE = paths.RESULTS / "table_iv_per_pose.csv"
DESCRIPTION = "a stratified sample of 125 poses (every value of each joint 25 times, seed 0)"


def stratified_pose_ids(grid: PoseGrid, seed: int = SAMPLE_SEED) -> np.ndarray:
    """Sorted pose ids of the design (module docstring): ``num_poses / m`` poses for ``m`` values a joint."""
    m = int(grid.num_values)
    rng = np.random.default_rng(seed)
    relabel = [rng.permutation(m) for _ in range(grid.indices.shape[1])]
    total = sum(relabel[j][grid.indices[:, j]] for j in range(grid.indices.shape[1]))
    return np.flatnonzero(total % m == 0).astype(np.int64)


def gpu_comparison(
    tdm: Mapping[str, float], ids: np.ndarray, grid: PoseGrid, per_pose: Path = GPU_PER_POSE
) -> str:
    """Lines that put each method's CPU TΔM (``tdm``, %) beside the committed GPU table's TΔM on the
    same poses and on all of them (from its per-pose CSV); empty if that file is missing."""
    from warpfall.study.evaluation.outputs import read_per_pose_csv

    if not per_pose.is_file():
        return ""
    gpu_ids, methods = read_per_pose_csv(per_pose, grid)
    row = {int(p): i for i, p in enumerate(gpu_ids)}
    same = [row[int(p)] for p in ids if int(p) in row]
    lines = [
        f"Against the committed GPU table ({_shown(per_pose)}, {paper.GRID_POSES} poses x "
        f"{paper.EPISODES_PER_POSE} episodes): compare the",
        "CPU TΔM with the GPU's on the same poses; 1 episode a pose makes the CPU's noisier.",
        f"| method | CPU TΔM (%) | GPU TΔM, same poses (%) | GPU TΔM, {paper.GRID_POSES} poses (%) |",
        "|---|---:|---:|---:|",
    ]
    for name, cpu in tdm.items():
        if name not in methods or not same:
            lines.append(f"| {name} | {cpu:+.1f} | (not in the GPU table) | |")
            continue
        delta = methods[name][0]
        lines.append(f"| {name} | {cpu:+.1f} | {100 * delta[same].mean():+.1f} | {100 * delta.mean():+.1f} |")
    return "\n".join(lines)


def _shown(path: Path) -> str:
    p = path.resolve()
    return str(p.relative_to(paths.ROOT)) if p.is_relative_to(paths.ROOT) else str(path)
