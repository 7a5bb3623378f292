"""The start-pose boxes of :class:`~warpfall.sim.env.FallEnv`'s resets, checked and on the device.

A world's reset draws one box among its range ``start + [0, count)`` of the boxes, then every joint
uniformly inside it (:func:`kernels.episode.sample_initial_states`); ``count`` 0 takes box
``start`` without a draw. Checked here, once, so that a pose outside the joint limits is refused
with its box and joint named before any simulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from warpfall.sim import robot
from warpfall.sim.layout import RobotLayout


@dataclass
class PoseBoxes:
    """``P`` boxes of arm poses and, per world, the range of them its resets draw from."""

    lo: wp.array  # (P, 14) [rad]
    hi: wp.array  # (P, 14) [rad]
    start: wp.array  # (world_count,) int32: the first box of the world's range
    count: wp.array  # (world_count,) int32: boxes in the range (0: box ``start``, no draw)
    symmetric: int  # 1: draw the right arm and mirror it onto the left
    pose_id: wp.array  # (P,) int32: the grid pose each box stands for; (0,): the nearest one

    @staticmethod
    def per_world(
        layout: RobotLayout,
        world_count: int,
        lo: np.ndarray,
        hi: np.ndarray,
        choice: np.ndarray | None,
        symmetric: bool,
        pose_ids: np.ndarray | None,
        device: str,
    ) -> PoseBoxes:
        """Box ``choice[w]`` for world ``w`` (``-1`` or ``None``: a uniform random box of all ``P``)."""
        lo, hi = checked_boxes(layout, lo, hi)
        P = lo.shape[0]
        ch = np.full(world_count, -1, np.int32) if choice is None else np.asarray(choice, np.int32)
        if ch.shape != (world_count,) or ch.max() >= P:
            raise ValueError(f"pose choice must be ({world_count},) ints in [-1, {P - 1}]")
        ids = np.zeros(0, np.int32) if pose_ids is None else np.asarray(pose_ids, np.int32)
        if pose_ids is not None and ids.shape != (P,):
            raise ValueError(f"pose_ids must be ({P},) ints, one per box; got shape {ids.shape}")
        start = np.where(ch < 0, 0, ch)
        count = np.where(ch < 0, P, 0)
        return PoseBoxes._upload(lo, hi, start, count, symmetric, ids, device)

    @staticmethod
    def per_block(
        layout: RobotLayout,
        world_count: int,
        blocks: list[tuple[np.ndarray, np.ndarray]],
        symmetric: bool,
        device: str,
    ) -> PoseBoxes:
        """``world_count`` split into ``len(blocks)`` equal, consecutive blocks; block ``b`` draws
        uniformly among its own boxes ``blocks[b] = (lo, hi)``, each ``(P_b, 14)`` [rad]."""
        B = len(blocks)
        if B == 0 or world_count % B:
            raise ValueError(f"{world_count} worlds do not split into {B} equal blocks")
        lo, hi = checked_boxes(
            layout,
            np.concatenate([np.atleast_2d(np.asarray(b[0], np.float32)) for b in blocks]),
            np.concatenate([np.atleast_2d(np.asarray(b[1], np.float32)) for b in blocks]),
        )
        sizes = np.array([np.atleast_2d(b[0]).shape[0] for b in blocks])
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        per = world_count // B
        ids = np.zeros(0, np.int32)
        return PoseBoxes._upload(
            lo, hi, np.repeat(starts, per), np.repeat(sizes, per), symmetric, ids, device
        )

    @staticmethod
    def _upload(lo, hi, start, count, symmetric, pose_ids, device) -> PoseBoxes:
        def ints(a):
            return wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=device)

        return PoseBoxes(
            wp.array(lo, dtype=wp.float32, device=device),
            wp.array(hi, dtype=wp.float32, device=device),
            ints(start),
            ints(count),
            int(symmetric),
            ints(pose_ids),
        )


def checked_boxes(layout: RobotLayout, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``lo``/``hi`` as ``(P, 14)`` float32, or a ValueError naming the box and joint out of range."""
    n = len(robot.ACTUATED_JOINTS)
    lo = np.atleast_2d(np.asarray(lo, np.float32))
    hi = np.atleast_2d(np.asarray(hi, np.float32))
    if lo.shape != hi.shape or lo.ndim != 2 or lo.shape[1] != n:
        raise ValueError(f"pose boxes must be (P, {n}); got {lo.shape} and {hi.shape}")
    low = np.asarray(layout.lower, np.float32) - 1e-6
    up = np.asarray(layout.upper, np.float32) + 1e-6
    bad = np.argwhere((lo < low) | (hi > up) | (lo > hi))
    if bad.size:
        p, j = bad[0]
        raise ValueError(
            f"pose box {p}: joint {robot.ACTUATED_JOINTS[j]} = [{lo[p, j]:.4f}, {hi[p, j]:.4f}] rad "
            f"is outside its range [{low[j] + 1e-6:.4f}, {up[j] - 1e-6:.4f}] rad"
        )
    return lo, hi
