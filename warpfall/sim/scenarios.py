"""Initial arm poses of every experiment, as pose boxes for :meth:`FallEnv.set_pose_boxes`.

A pose box is a pair ``lo, hi`` of 14-joint poses [rad] in :data:`warpfall.sim.robot.ACTUATED_JOINTS`
order. The paper's poses are symmetric 4-joint poses (shoulder sagittal, frontal, transversal,
elbow; the left arm mirrors the right, the wrists at 0): the boxes hold the right arm's values,
and the environment mirrors them. Beyond the paper, :func:`asymmetric_poses` sets each arm
on its own (simulated with ``symmetric=False``).

Every start is physically possible: a grid pose starts from its start values
(:func:`~warpfall.sim.start_poses.start_poses`: the grid values, or moved where those collide),
and the training scenarios draw from pools of collision-free starts (:mod:`warpfall.sim.start_pools`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from warpfall import paper
from warpfall.sim import robot
from warpfall.sim.poses import PoseGrid
from warpfall.sim.start_poses import start_poses

NUM_ACT = len(robot.ACTUATED_JOINTS)


def pose_grid(num_values: int = paper.GRID_VALUES) -> PoseGrid:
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
    """One box per grid pose ``(P, 14)``: its start (exact), or with ``noise`` its midpoint interval
    (the grid's geometry: part of some intervals is in collision, :func:`cluster_pose_boxes` draws
    the training starts)."""
    if not noise:
        q = start_poses(grid)
        return _expand(q, q)
    b = grid.interval_bounds  # (4, n, 2)
    idx = grid.indices  # (P, 4)
    lo4 = np.stack([b[j, idx[:, j], 0] for j in range(4)], axis=1)
    hi4 = np.stack([b[j, idx[:, j], 1] for j in range(4)], axis=1)
    return _expand(lo4, hi4)


def random_pose_range(grid: PoseGrid, joints: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """``(4,)`` lo, hi [rad]: the first ``joints`` of the 4 pose joints over their range, the rest at 0."""
    if not 1 <= joints <= 4:
        raise ValueError(f"joints to randomise must be 1..4, got {joints}")
    lo4 = np.zeros(4)
    hi4 = np.zeros(4)
    lo4[:joints] = grid.lower[:joints]
    hi4[:joints] = grid.upper[:joints]
    return np.clip(lo4, grid.lower, grid.upper), np.clip(hi4, grid.lower, grid.upper)


def random_pose_box(grid: PoseGrid, joints: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The starts of the random scenario: the first ``joints`` pose joints uniform over their range
    (:func:`random_pose_range`), the rest at 0, as a pool of collision-free draws ``(N, 14)`` (exact
    boxes, :func:`warpfall.sim.start_pools.range_pool`).

    ``joints=4`` is the single-policy scenario; 1..4 are the curriculum's scenarios (§IV-D).
    """
    from warpfall.sim.start_pools import range_pool

    q = range_pool(*random_pose_range(grid, joints), key=1000 + joints)
    return _expand(q, q)


def scenario_pose_ids(grid: PoseGrid, joints: int) -> np.ndarray:
    """The grid poses of :func:`random_pose_box`'s scenario: joints past the first ``joints`` at the
    grid value nearest 0 (0 itself on the paper's grid). ``joints = 4``: all 625 poses."""
    if not 1 <= joints <= 4:
        raise ValueError(f"joints to randomise must be 1..4, got {joints}")
    zero = np.abs(grid.values).argmin(axis=1)  # (4,): index of the value nearest 0 per joint
    keep = np.all(grid.indices[:, joints:] == zero[joints:], axis=1)
    return np.flatnonzero(keep)


def cluster_pose_boxes(grid: PoseGrid, pose_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The training starts of one cluster's grid poses (paper §IV-A: each pose's midpoint interval):
    as many collision-free draws in each pose's interval as in any other's, exact boxes ``(N, 14)``
    (:func:`warpfall.sim.start_pools.pose_pool`)."""
    from warpfall.sim.start_pools import pose_pool

    q = pose_pool(grid, pose_ids)
    return _expand(q, q)


ASYMMETRIC_SEED = 22
"""Seed of the asymmetric pose set (``np.random.default_rng``), fixed so that the set is one set."""

ASYMMETRIC_SAMPLES = paper.GRID_POSES
"""Default size of the asymmetric pose set: as many samples as the symmetric grid has poses."""


@dataclass(frozen=True, eq=False)
class AsymmetricPoses:
    """Asymmetric arm poses (the paper's future work): each arm at a grid pose of its own.

    Sample ``i`` puts the right arm at grid pose ``right[i]`` and the left arm at grid pose
    ``left[i]``, both as joint values of the same four joints (the model mirrors the left arm's
    axes, so equal values on both arms are the symmetric pose, :mod:`warpfall.sim.robot`); wrists
    at 0. Its stable id is ``i`` (the set is a prefix of one fixed permutation, so sample ``i``
    is the same for every set size), and ``pair_ids[i] = right[i] * P + left[i]`` names its pose.
    """

    seed: int
    right: np.ndarray
    left: np.ndarray
    num_grid_poses: int

    @property
    def num_samples(self) -> int:
        return int(self.right.size)

    @property
    def pair_ids(self) -> np.ndarray:
        """``(N,)`` int64 ``right * P + left`` (P grid poses): the pose of each sample."""
        return self.right * self.num_grid_poses + self.left

    def arms(self, grid: PoseGrid) -> np.ndarray:
        """``(N, 8)`` float64 [rad]: the right arm's 4 start values, then the left arm's."""
        q = start_poses(grid)
        return np.concatenate([q[self.right], q[self.left]], axis=1)


def asymmetric_poses(
    grid: PoseGrid, n: int = ASYMMETRIC_SAMPLES, seed: int = ASYMMETRIC_SEED
) -> AsymmetricPoses:
    """``n`` asymmetric poses: distinct (right, left) pairs of grid poses, drawn uniformly.

    The pairs are the first ``n`` of a permutation of all ``P^2`` pairs by
    ``np.random.default_rng(seed)``: reproducible, without repeats, and prefix-stable. Each arm
    takes independent grid levels (not continuous values) so that the set differs from Table IV's
    poses only in the asymmetry: every arm is a pose of the free-fall study with a measured
    cluster, and a pair with ``left == right`` is exactly a grid pose (docs/ASYMMETRIC.md).
    """
    total = grid.num_poses**2
    if isinstance(n, bool) or int(n) != n or not 1 <= n <= total:
        raise ValueError(
            f"the asymmetric pose set takes 1..{total} samples (distinct pairs of the {grid.num_poses} "
            f"grid poses), got {n!r}; the default is {ASYMMETRIC_SAMPLES}"
        )
    pairs = np.random.default_rng(seed).permutation(total)[: int(n)].astype(np.int64)
    right, left = np.divmod(pairs, grid.num_poses)
    return AsymmetricPoses(int(seed), right, left, grid.num_poses)


def asymmetric_pose_boxes(grid: PoseGrid, poses: AsymmetricPoses) -> tuple[np.ndarray, np.ndarray]:
    """One exact box per sample ``(N, 14)``: the right arm's grid pose, the left arm's (their start
    values), wrists at 0."""
    q = start_poses(grid)
    lo = np.zeros((poses.num_samples, NUM_ACT), np.float32)
    lo[:, 0:4] = q[poses.right]
    lo[:, 7:11] = q[poses.left]
    return lo, lo.copy()
