"""Training starts that are physically possible: each pose box as a pool of checked draws.

Training draws its starts uniformly from pose boxes: a grid pose's interval box for the members
of a multi-policy, the joints' whole ranges for the single policy and the curriculum. Some of
those draws put the robot inside itself (docs/POSES.md: about 7 % of interval-box draws, 4 % of
the whole-range box). The kernel that draws a start cannot test it for collision, so the draws
are made here, on the host, ahead of time: uniform draws in the box, each tested with
:class:`~warpfall.sim.self_collision.SelfCollision` and kept when it keeps
:data:`~warpfall.sim.pose_search.CLEARANCE`, until the pool is full. That is rejection sampling:
the pool is uniform on the collision-free part of the box, and a grid pose's pool is as large as
any other's, so each pose is as likely as before. A pool is a stack of boxes of zero width, which
:class:`~warpfall.sim.env.FallEnv` draws from uniformly like any boxes.

A grid pose moved out of its interval box (:func:`warpfall.sim.start_poses.start_boxes`) draws
from its box translated with its start. Each pool has a seed of its own (``seed``, pose id), so
that a pose's pool is the same in every cluster and run.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from warpfall.sim.pose_search import CLEARANCE
from warpfall.sim.poses import NUM_JOINTS, PoseGrid
from warpfall.sim.self_collision import SelfCollision, symmetric_arms

POOL_PER_POSE = 256
"""Collision-free starts drawn in each grid pose's box (a multi-policy member's scenario)."""

POOL_RANGE = 65536
"""Collision-free starts drawn in the joints' whole ranges (the single policy's scenario)."""

POOL_SEED = 2
"""Seed of the pools (``np.random.default_rng((POOL_SEED, key))``)."""

MAX_DRAWS_PER_START = 5000
"""Draws allowed per start of a pool before its box is declared (nearly) all in collision."""


@lru_cache(maxsize=1)
def self_collision() -> SelfCollision:
    """The robot's :class:`SelfCollision`, built once per process; it resolves distances up to the
    clearance only (fewer contacts to detect), which is all a pool's test needs."""
    return SelfCollision(reach=CLEARANCE)


def draw_free(lo4: np.ndarray, hi4: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 4)`` symmetric poses [rad] uniform in the box ``[lo4, hi4]`` that keep the clearance.

    Raises:
        RuntimeError: fewer than ``n`` of ``MAX_DRAWS_PER_START * n`` draws keep it.
    """
    sc = self_collision()
    lo4, hi4 = np.asarray(lo4, np.float64), np.asarray(hi4, np.float64)
    kept, draws = [], 0
    while sum(len(k) for k in kept) < n:
        batch = max(256, 2 * (n - sum(len(k) for k in kept)))
        q = rng.uniform(lo4, hi4, (batch, NUM_JOINTS))
        kept.append(q[sc.closest(symmetric_arms(q)).dist >= CLEARANCE])
        draws += batch
        if draws > MAX_DRAWS_PER_START * n and sum(len(k) for k in kept) < n:
            raise RuntimeError(
                f"only {sum(len(k) for k in kept)} of {draws} draws in the box "
                f"{np.degrees(lo4).round(1).tolist()} .. {np.degrees(hi4).round(1).tolist()} deg keep "
                f"{CLEARANCE * 1e3:g} mm between the robot's geoms; {n} were wanted"
            )
    return np.concatenate(kept)[:n]


@lru_cache(maxsize=4096)
def _pose_pool(pose_id: int, box: tuple[float, ...], per_pose: int, seed: int) -> np.ndarray:
    b = np.asarray(box).reshape(NUM_JOINTS, 2)
    q = draw_free(b[:, 0], b[:, 1], per_pose, np.random.default_rng((seed, pose_id)))
    q.flags.writeable = False
    return q


def pose_pool(
    grid: PoseGrid, pose_ids: np.ndarray, per_pose: int = POOL_PER_POSE, seed: int = POOL_SEED
) -> np.ndarray:
    """``(len(pose_ids) * per_pose, 4)`` [rad]: ``per_pose`` collision-free starts of each grid pose,
    uniform in its box (:func:`~warpfall.sim.start_poses.start_boxes`), pose by pose."""
    from warpfall.sim.start_poses import start_boxes

    boxes = start_boxes(grid)
    ids = np.asarray(pose_ids, np.int64).ravel()
    if not ids.size:
        raise ValueError("a pose pool needs at least one grid pose")
    return np.concatenate([_pose_pool(int(p), tuple(boxes[p].ravel()), per_pose, seed) for p in ids])


@lru_cache(maxsize=8)
def _range_pool(lo4: tuple[float, ...], hi4: tuple[float, ...], size: int, seed: int, key: int) -> np.ndarray:
    q = draw_free(np.asarray(lo4), np.asarray(hi4), size, np.random.default_rng((seed, key)))
    q.flags.writeable = False
    return q


def range_pool(
    lo4: np.ndarray, hi4: np.ndarray, key: int, size: int = POOL_RANGE, seed: int = POOL_SEED
) -> np.ndarray:
    """``(size, 4)`` [rad] collision-free starts uniform in the box ``[lo4, hi4]`` (a joint with
    ``lo == hi`` stays there); ``key`` seeds it apart from the grid poses' pools (>= 1000 by use)."""
    return _range_pool(tuple(np.asarray(lo4, float)), tuple(np.asarray(hi4, float)), size, seed, key)
