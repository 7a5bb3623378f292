"""The start pose of every grid pose: its grid values, or, where those collide, its moved values.

The paper's grid takes each of the four pose joints through its whole range independently; 61 of
the 625 combinations put the robot's geometry inside itself (the forearm or hand in the torso,
the fingers in the head, the two hands in each other), which no robot can start from.
:data:`MOVED_POSES_DEG` moves each of them to the nearest pose that keeps
:data:`~warpfall.sim.pose_search.CLEARANCE` between any two geoms that may collide (the rules of
:mod:`warpfall.sim.pose_search`: inside the pose's interval box, fewest joints, least change). The
pose id stays the paper's: id -> grid indices -> grid values is :class:`~warpfall.sim.poses.PoseGrid`,
id -> start values is :func:`start_poses`. docs/POSES.md lists every move and why.

Only the paper's grid (:func:`warpfall.sim.scenarios.pose_grid`) has moves; another grid's start
poses are its grid values.
"""

from __future__ import annotations

import numpy as np

from warpfall import paper
from warpfall.sim import robot
from warpfall.sim.poses import NUM_JOINTS, PoseGrid

# pose id -> (shoulder sagittal, shoulder frontal, shoulder transversal, elbow) [deg]: the start of
# every grid pose that collides at its grid values, from `python -m warpfall.sim.pose_census --propose`
MOVED_POSES_DEG: dict[int, tuple[float, float, float, float]] = {
    1: (-60, 1, -90, 33.75),
    2: (-60, 18, -90, 67.5),
    3: (-60, 32, -90, 101.25),
    4: (-60, 55, -90, 135),
    7: (-60, 5, -45, 67.5),
    8: (-60, 16, -54, 86),
    9: (-42, 18, -24, 135),
    29: (-60, 40, -90, 125),
    34: (-50, 40, -24, 135),
    119: (-60, 160, 45, 127),
    123: (-60, 148, 90, 101.25),
    124: (-60, 143, 90, 132),
    126: (0, 15, -90, 33.75),
    127: (-25, 18, -90, 67.5),
    128: (0, 58, -90, 101.25),
    129: (0, 0, -26, 135),
    131: (9, 0, -45, 33.75),
    132: (0, 10, -45, 67.5),
    133: (0, 15, -45, 101.25),
    134: (0, 0, -26, 135),
    153: (0, 58, -90, 101.25),
    154: (20, 40, -68, 120),
    179: (0, 83, -90, 135),
    224: (0, 109, 90, 135),
    248: (0, 146, 90, 101.25),
    249: (-10, 146, 68, 135),
    251: (60, 1, -90, 33.75),
    252: (60, 18, -90, 67.5),
    253: (60, 32, -90, 101.25),
    254: (60, 55, -90, 135),
    257: (60, 5, -45, 67.5),
    258: (60, 0, -36, 101.25),
    259: (60, 0, -31, 135),
    279: (60, 40, -90, 125),
    369: (60, 160, 29, 135),
    373: (60, 148, 90, 101.25),
    374: (60, 143, 90, 132),
    376: (120, 1, -90, 33.75),
    377: (120, 18, -90, 67.5),
    378: (120, 32, -90, 101.25),
    379: (120, 42, -90, 135),
    382: (120, 5, -45, 67.5),
    383: (120, 14, -45, 101.25),
    384: (120, 0, -24, 135),
    404: (120, 42, -90, 135),
    409: (120, 40, -30, 135),
    498: (120, 148, 90, 101.25),
    499: (120, 143, 90, 123),
    501: (180, 1, -90, 33.75),
    502: (180, 18, -90, 67.5),
    503: (180, 34, -90, 101.25),
    504: (180, 0, -41, 135),
    507: (180, 5, -45, 67.5),
    508: (180, 0, -36, 101.25),
    509: (180, 0, -41, 135),
    529: (180, 55, -90, 119),
    599: (180, 105, 90, 126),
    619: (180, 160, 41, 135),
    622: (180, 145, 90, 67.5),
    623: (151, 140, 90, 101.25),
    624: (160, 140, 68, 120),
}


def is_paper_grid(grid: PoseGrid) -> bool:
    """Whether ``grid`` is the paper's: 5 values over the ranges of the robot's four pose joints."""
    lo, hi = robot.actuated_limits_rad()
    grid_of_paper = PoseGrid(
        np.asarray(lo[:NUM_JOINTS]), np.asarray(hi[:NUM_JOINTS]), num_values=paper.GRID_VALUES
    )
    return grid.same_as(grid_of_paper)


def moved_poses(grid: PoseGrid) -> dict[int, np.ndarray]:
    """Pose id -> ``(4,)`` start values [rad] of ``grid``'s moved poses (none off the paper's grid)."""
    if not is_paper_grid(grid):
        return {}
    return {p: np.radians(np.asarray(v, np.float64)) for p, v in MOVED_POSES_DEG.items()}


def start_poses(grid: PoseGrid) -> np.ndarray:
    """``(P, 4)`` float64 start values [rad] of every pose id: the grid values, moved where listed."""
    q = np.array(grid.poses)
    for p, v in moved_poses(grid).items():
        q[p] = v
    q.flags.writeable = False
    return q


def start_boxes(grid: PoseGrid) -> np.ndarray:
    """``(P, 4, 2)`` [rad] the interval box of every pose id, translated with its start where the
    start left it (clipped at the joint limits): the region a moved pose stands for in training."""
    idx = grid.indices
    box = np.stack([grid.interval_bounds[j, idx[:, j]] for j in range(NUM_JOINTS)], axis=1)
    starts = start_poses(grid)
    out = np.array(box)
    lower, upper = np.asarray(grid.lower), np.asarray(grid.upper)
    for p in moved_poses(grid):
        if not np.array_equal(grid.discretize(starts[p]), idx[p]):
            shift = starts[p] - grid.poses[p]
            out[p] = np.clip(box[p] + shift[:, None], lower[:, None], upper[:, None])
    return out
