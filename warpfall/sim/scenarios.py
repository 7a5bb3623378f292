"""Initial arm poses of every experiment, as pose boxes for :meth:`FallEnv.set_pose_boxes`.

A pose box is a pair ``lo, hi`` of 14-joint poses [rad] in :data:`warpfall.sim.robot.ACTUATED_JOINTS`
order. The paper's poses are symmetric 4-joint poses (shoulder sagittal, frontal, transversal,
elbow; the left arm mirrors the right, the wrists at 0): the boxes hold the right arm's values,
and the environment mirrors them.
"""

from __future__ import annotations

import numpy as np

from warpfall.sim import robot
from warpfall.sim.poses import PoseGrid

NUM_ACT = len(robot.ACTUATED_JOINTS)


def pose_grid(num_values: int = 5) -> PoseGrid:
    """The paper's grid: ``num_values`` equally spaced values over each of the 4 joints' range."""
    lo, hi = robot.actuated_limits_rad()
    return PoseGrid(np.asarray(lo[:4]), np.asarray(hi[:4]), num_values=num_values)


def _expand(lo4: np.ndarray, hi4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P, 4) right-arm boxes -> (P, 14) boxes with wrists at 0 and the left arm mirrored."""
    lo4, hi4 = np.atleast_2d(lo4), np.atleast_2d(hi4)
    lo = np.zeros((lo4.shape[0], NUM_ACT), np.float32)
    hi = np.zeros_like(lo)
    for side in (0, 7):
        lo[:, side : side + 4] = lo4
        hi[:, side : side + 4] = hi4
    return lo, hi


def grid_pose_boxes(grid: PoseGrid, noise: bool) -> tuple[np.ndarray, np.ndarray]:
    """One box per grid pose ``(P, 14)``: the exact pose, or its midpoint interval with ``noise``."""
    if not noise:
        return _expand(grid.poses, grid.poses)
    b = grid.interval_bounds  # (4, n, 2)
    idx = grid.indices  # (P, 4)
    lo4 = np.stack([b[j, idx[:, j], 0] for j in range(4)], axis=1)
    hi4 = np.stack([b[j, idx[:, j], 1] for j in range(4)], axis=1)
    return _expand(lo4, hi4)


def random_pose_box(grid: PoseGrid, joints: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """One box: the first ``joints`` of the 4 pose joints uniform over their range, the rest at 0.

    ``joints=4`` is the single-policy scenario; 1..4 are the curriculum's scenarios (§IV-D).
    """
    if not 1 <= joints <= 4:
        raise ValueError(f"joints to randomise must be 1..4, got {joints}")
    lo4 = np.zeros(4)
    hi4 = np.zeros(4)
    lo4[:joints] = grid.lower[:joints]
    hi4[:joints] = grid.upper[:joints]
    lo4 = np.clip(lo4, grid.lower, grid.upper)
    hi4 = np.clip(hi4, grid.lower, grid.upper)
    return _expand(lo4, hi4)


def scenario_pose_ids(grid: PoseGrid, joints: int) -> np.ndarray:
    """The grid poses of :func:`random_pose_box`'s scenario: joints past the first ``joints`` at the
    grid value nearest 0 (0 itself on the paper's grid). ``joints = 4``: all 625 poses."""
    if not 1 <= joints <= 4:
        raise ValueError(f"joints to randomise must be 1..4, got {joints}")
    zero = np.abs(grid.values).argmin(axis=1)  # (4,): index of the value nearest 0 per joint
    keep = np.all(grid.indices[:, joints:] == zero[joints:], axis=1)
    return np.flatnonzero(keep)


def cluster_pose_boxes(grid: PoseGrid, pose_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boxes of one cluster's grid poses, each its midpoint interval (paper §IV-A)."""
    lo, hi = grid_pose_boxes(grid, noise=True)
    return lo[pose_ids], hi[pose_ids]
