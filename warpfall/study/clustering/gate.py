"""The multi-policy's pose -> cluster gate for asymmetric poses (docs/ASYMMETRIC.md).

The clustering knows symmetric poses only: each of the 625 grid poses falls freely with both
arms alike and is grouped by its free-fall damage features. An asymmetric pose is two such poses,
one per arm. The gate takes the cluster of each arm's symmetric pose and keeps the one whose
poses fall *harder*: the higher ``cluster_mcf_p95`` (the mean over the cluster's poses of the
95th-percentile free-fall Mcf, the same order as Table III's highest-force cluster). Mcf is a
maximum over bodies and time, so the worse arm sets it; the member trained for that arm's
cluster is the one that has learned to soften it. A symmetric pose has one cluster, so the gate
gives exactly :meth:`Clustering.cluster_of`. Equal forces (two clusters never share one on a
real clustering) keep the right arm's cluster.
"""

from __future__ import annotations

import numpy as np

from warpfall.sim.poses import ARM_DOF, NUM_JOINTS, PoseError
from warpfall.study.clustering.file import Clustering

ARMS_JOINTS = 2 * NUM_JOINTS
"""Joints of an asymmetric pose: the right arm's 4 pose joints, then the left arm's."""


def split_arms(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The right and left arms' 4 pose joints [rad] of ``(8,)``/``(N, 8)`` poses (right 4, left 4)
    or ``(14,)``/``(N, 14)`` full arm poses (right 7, left 7: shoulder x3, elbow, wrist x3)."""
    q = np.asarray(pose, dtype=np.float64)
    if q.ndim not in (1, 2) or q.shape[-1] not in (ARMS_JOINTS, 2 * ARM_DOF):
        raise PoseError(
            f"pose has shape {q.shape}; the asymmetric gate takes ({ARMS_JOINTS},) or (N, {ARMS_JOINTS}) "
            f"(right arm 4 joints, left arm 4) and ({2 * ARM_DOF},) or (N, {2 * ARM_DOF}) full arm poses"
        )
    if q.shape[-1] == ARMS_JOINTS:
        return q[..., :NUM_JOINTS], q[..., NUM_JOINTS:]
    return q[..., :NUM_JOINTS], q[..., ARM_DOF : ARM_DOF + NUM_JOINTS]


def harder_cluster(clustering: Clustering, k: int, right: np.ndarray, left: np.ndarray) -> np.ndarray:
    """Of the cluster ids ``right`` and ``left`` (same shape), the one with the higher
    ``cluster_mcf_p95`` for ``k`` clusters; the right one on a tie."""
    force = clustering.result(k).cluster_mcf_p95
    right, left = np.asarray(right, np.int64), np.asarray(left, np.int64)
    return np.where(force[left] > force[right], left, right)


def cluster_of_arms(clustering: Clustering, pose: np.ndarray, k: int) -> int | np.ndarray:
    """The gate's cluster id(s) of asymmetric arm poses for ``k`` clusters.

    Each arm's 4 joints map to their grid pose's cluster (:meth:`Clustering.cluster_of`, the
    interval rule of the symmetric path); the harder of the two is returned (module docstring).

    Args:
        pose: see :func:`split_arms`; values in radians, each joint within its grid range.
        k: cluster count, one of ``clustering.ks``.

    Returns:
        An ``int`` for one pose, else an ``(N,)`` int64 array.
    """
    right, left = split_arms(pose)
    c = harder_cluster(clustering, k, clustering.cluster_of(right, k), clustering.cluster_of(left, k))
    return int(c) if c.ndim == 0 else c


def gate_arm(clustering: Clustering, pose: np.ndarray, k: int) -> np.ndarray:
    """The 4 joints [rad] of the arm whose cluster :func:`cluster_of_arms` keeps, ``(4,)`` or
    ``(N, 4)``: a 4-joint pose for the symmetric path's gate (e.g. ``policies/multi_deployed.onnx``)
    that routes to the gated cluster."""
    right, left = split_arms(pose)
    c_right, c_left = clustering.cluster_of(right, k), clustering.cluster_of(left, k)
    keep_left = harder_cluster(clustering, k, c_right, c_left) != np.asarray(c_right)
    return np.where(np.asarray(keep_left)[..., None], left, right)


def pair_cluster_table(clustering: Clustering, k: int) -> np.ndarray:
    """``(P^2,)`` int32 gate cluster of every (right, left) pair of grid poses, at index
    ``right id * P + left id``: the table of :meth:`FallEnv.set_cluster_lookup` for asymmetric poses."""
    labels = clustering.result(k).labels
    return harder_cluster(clustering, k, labels[:, None], labels[None, :]).ravel().astype(np.int32)
