"""The nearest collision-free pose of a grid pose: the search that gives the moved start poses.

Some of the paper's 5^4 grid poses put the robot's geometry inside itself (the joint ranges are
those of each joint alone; together they reach into the torso, the head or the other arm). Such a
pose is moved to the nearest symmetric pose whose geoms keep :data:`CLEARANCE` apart, by these
rules, in order:

1. inside the pose's own interval box (every joint within its grid value's interval), so that the
   interval rule that maps a continuous pose to its grid pose still gives the moved pose its id;
2. the fewest joints changed;
3. the least change, the Euclidean norm of the changes [deg].

A pose whose whole box is in collision is moved out of it, by rules 2 and 3 over the joint ranges.
Changed joints take whole multiples of a step (:data:`STEP_DEG`: 1 deg when one or two joints
change, coarser when more do, so that a search over a box stays a few thousand poses), the others
keep their grid values. ``python -m warpfall.sim.pose_census --propose`` runs it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from warpfall.sim.poses import NUM_JOINTS, PoseGrid
from warpfall.sim.self_collision import SelfCollision, symmetric_arms

CLEARANCE = 0.005
"""[m] The gap a start keeps between any two robot geoms that may collide. Every grid pose that
needs no move keeps at least this much (the closest, 5.1 mm); a start this far apart does not
touch itself as the held arms settle under gravity in the first control step."""

STEP_DEG = {1: 1.0, 2: 1.0, 3: 2.0, 4: 4.0}
"""[deg] The step of the changed joints' values, by the number of joints changed."""

_CHUNK = 256  # candidate poses per collision query, nearest first


@dataclass(frozen=True)
class Move:
    """One moved grid pose: its old and new 4 joint values [deg], the joints changed (0-based),
    whether the new pose stays in the pose's interval box, and the clearance [m] before and after
    (negative: overlap)."""

    pose_id: int
    old_deg: tuple[float, ...]
    new_deg: tuple[float, ...]
    joints: tuple[int, ...]
    in_box: bool
    clearance_before: float
    clearance_after: float


def _values(lo: float, hi: float, q: float, step: float, closed: bool) -> np.ndarray:
    """Multiples of ``step`` in ``[lo, hi)`` (``[lo, hi]`` when ``closed``) other than ``q`` [deg]."""
    v = np.arange(np.ceil(lo / step - 1e-9) * step, hi + 1e-9, step)
    if not closed:
        v = v[v < hi - 1e-9]
    return v[np.abs(v - q) > 1e-9]


def _candidates(q: np.ndarray, bounds: np.ndarray, closed: np.ndarray, k: int) -> np.ndarray:
    """``(M, 4)`` poses [deg] that change exactly ``k`` joints of ``q`` within ``bounds`` ``(4, 2)``."""
    step = STEP_DEG[k]
    out = []
    for joints in itertools.combinations(range(NUM_JOINTS), k):
        axes = [
            _values(bounds[j, 0], bounds[j, 1], q[j], step, bool(closed[j])) if j in joints else q[j : j + 1]
            for j in range(NUM_JOINTS)
        ]
        if all(a.size for a in axes):
            out.append(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, NUM_JOINTS))
    return np.concatenate(out) if out else np.zeros((0, NUM_JOINTS))


def _nearest(sc: SelfCollision, q: np.ndarray, bounds: np.ndarray, closed: np.ndarray, clearance: float):
    """The nearest pose [deg] by rules 2 and 3 within ``bounds`` that keeps ``clearance``, or None."""
    for k in range(1, NUM_JOINTS + 1):
        cand = _candidates(q, bounds, closed, k)
        if not len(cand):
            continue
        order = np.argsort(np.linalg.norm(cand - q, axis=1), kind="stable")
        for start in range(0, len(order), _CHUNK):
            chunk = cand[order[start : start + _CHUNK]]
            ok = np.flatnonzero(sc.closest(symmetric_arms(np.radians(chunk))).dist >= clearance)
            if ok.size:
                return chunk[ok[0]]
    return None


def nearest_free_pose(
    sc: SelfCollision, grid: PoseGrid, pose_id: int, clearance: float = CLEARANCE, in_box_first: bool = True
) -> Move:
    """The :class:`Move` of grid pose ``pose_id`` to its nearest pose that keeps ``clearance`` [m]
    (module rules; ``in_box_first=False`` skips rule 1). Raises RuntimeError when no pose of the
    joint ranges that changes at most all four joints by the steps keeps it."""
    q = np.degrees(grid.poses[pose_id])
    idx = grid.indices[pose_id]
    box = np.degrees(grid.interval_bounds[np.arange(NUM_JOINTS), idx])  # (4, 2)
    last = idx == grid.num_values - 1
    limits = np.degrees(np.stack([grid.lower, grid.upper], axis=1))
    before = float(sc.closest(symmetric_arms(grid.poses[pose_id])).dist[0])
    new, in_box = None, True
    if in_box_first:
        new = _nearest(sc, q, box, last, clearance)
    if new is None:
        new, in_box = _nearest(sc, q, limits, np.ones(NUM_JOINTS, bool), clearance), False
        if new is not None:
            in_box = bool(np.array_equal(grid.discretize(np.radians(new)), idx))
    if new is None:
        raise RuntimeError(f"grid pose {pose_id} ({q.round(2).tolist()} deg): no pose keeps {clearance} m")
    after = float(sc.closest(symmetric_arms(np.radians(new))).dist[0])
    joints = tuple(int(j) for j in np.flatnonzero(np.abs(new - q) > 1e-9))
    return Move(int(pose_id), tuple(q.tolist()), tuple(new.tolist()), joints, in_box, before, after)


def propose_moves(
    sc: SelfCollision, grid: PoseGrid, clearance: float = CLEARANCE, in_box_first: bool = True
) -> list[Move]:
    """A :class:`Move` for every grid pose (lattice values, symmetric, wrists at 0) closer than
    ``clearance`` [m] to itself, in pose-id order."""
    dist = sc.closest(symmetric_arms(grid.poses)).dist
    return [
        nearest_free_pose(sc, grid, int(p), clearance, in_box_first) for p in np.flatnonzero(dist < clearance)
    ]
