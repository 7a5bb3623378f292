"""Discretised initial arm poses (paper Sections III-C and IV-A/B).

The initial pose of the arms is described by four right-arm joints: shoulder sagittal, shoulder
frontal, shoulder transversal and elbow (the left arm mirrors the right, the wrists are not
varied). Each joint range ``[lower, upper]`` is divided into ``num_values`` equally spaced values
(``np.linspace(lower, upper, num_values)``), giving ``num_values ** 4`` grid poses (625 for 5
values). Around each grid value lies its *interval*, bounded by the midpoints to its neighbours
and, at the ends, by the joint limits. A continuous joint value belongs to the grid value whose
interval holds it.

Intervals are half-open, ``[lo, hi)``, except the last one of each joint, which is closed,
``[lo, upper]``. A value lying exactly on a midpoint therefore maps to the *upper* neighbour.

Pose ids enumerate the grid in row-major order of the grid indices, joint 1 slowest::

    pose_id = i1 * n**3 + i2 * n**2 + i3 * n + i4        (n = num_values)

All joint values are in radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from warpfall import paper

__all__ = [
    "ARM_DOF",
    "DEFAULT_JOINT_NAMES",
    "LEFT_ARM_SLICE",
    "NUM_JOINTS",
    "RANGE_TOLERANCE",
    "RIGHT_ARM_SLICE",
    "SYMMETRY_TOLERANCE",
    "PoseError",
    "PoseGrid",
    "from_full_pose",
]

NUM_JOINTS = 4
"""Number of joints that define a pose: shoulder sagittal, frontal, transversal, elbow."""

DEFAULT_JOINT_NAMES = ("shoulder_sagittal", "shoulder_frontal", "shoulder_transversal", "elbow")

ARM_DOF = 7
"""Joints per arm in a full 14-joint pose: the four pose joints, then three wrist joints."""

RIGHT_ARM_SLICE = slice(0, NUM_JOINTS)
"""Pose joints of the right arm inside a 14-joint pose ``[right arm 7, left arm 7]``."""

LEFT_ARM_SLICE = slice(ARM_DOF, ARM_DOF + NUM_JOINTS)
"""Pose joints of the left arm inside a 14-joint pose ``[right arm 7, left arm 7]``."""

RANGE_TOLERANCE = 1e-6
"""Values up to this far (rad) outside ``[lower, upper]`` are accepted and map to the end values."""

SYMMETRY_TOLERANCE = 1e-6
"""Largest left/right difference (rad) for a 14-joint pose to count as symmetric."""


class PoseError(ValueError):
    """A pose (or grid index, or pose id) that the grid cannot represent."""


def from_full_pose(
    pose: np.ndarray,
    *,
    right: slice = RIGHT_ARM_SLICE,
    left: slice = LEFT_ARM_SLICE,
) -> np.ndarray:
    """Return the four right-arm pose joints (rad) of a symmetric 14-joint arm pose.

    Args:
        pose: ``(4,)``, ``(14,)``, ``(N, 4)`` or ``(N, 14)`` joint values in radians. A 14-joint
            pose is laid out as ``[right arm 7 joints, left arm 7 joints]``, each arm ordered
            shoulder sagittal, shoulder frontal, shoulder transversal, elbow, wrist x3. A
            4-joint pose is returned unchanged (as float64).
        right: position of the right-arm pose joints inside a 14-joint pose.
        left: position of the left-arm pose joints inside a 14-joint pose.

    Returns:
        ``(4,)`` or ``(N, 4)`` float64 joint values (rad).

    Raises:
        PoseError: wrong shape, or a 14-joint pose whose left-arm pose joints differ from the
            right-arm ones by more than :data:`SYMMETRY_TOLERANCE`. The model is authored so
            that the left arm mirrors the right with the *same* joint values, so the mirror map
            is the identity in joint space.
    """
    q = np.asarray(pose, dtype=np.float64)
    if q.ndim not in (1, 2) or q.shape[-1] not in (NUM_JOINTS, 2 * ARM_DOF):
        raise PoseError(
            f"pose has shape {q.shape}; accepted shapes are ({NUM_JOINTS},), ({2 * ARM_DOF},), "
            f"(N, {NUM_JOINTS}) and (N, {2 * ARM_DOF})"
        )
    if q.shape[-1] == NUM_JOINTS:
        return q
    q_right = q[..., right]
    q_left = q[..., left]
    difference = np.abs(q_left - q_right)
    if np.any(difference > SYMMETRY_TOLERANCE):
        row = np.unravel_index(np.argmax(difference), difference.shape)[:-1]
        raise PoseError(
            f"pose is not symmetric: left-arm joints {np.round(q_left[row], 6).tolist()} differ from "
            f"right-arm joints {np.round(q_right[row], 6).tolist()} by up to "
            f"{difference.max():.3g} rad (tolerance {SYMMETRY_TOLERANCE:g} rad); the clustering "
            "covers symmetric poses only (left arm = right arm in joint space)"
        )
    return q_right


@dataclass(frozen=True)
class PoseGrid:
    """Grid of ``num_values ** 4`` initial arm poses over the four pose joints.

    Args:
        lower: ``(4,)`` lower joint limits (rad), array-like; stored as a tuple of floats.
        upper: ``(4,)`` upper joint limits (rad), each strictly greater than ``lower``.
        num_values: grid values per joint (>= 2); 5 in the paper.
        joint_names: ``(4,)`` distinct joint names, used in messages and file headers.

    Raises:
        PoseError: wrong shapes, non-finite limits, ``lower >= upper``, ``num_values < 2``, or
            joint names that are not 4 distinct non-empty strings.
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    num_values: int = paper.GRID_VALUES
    joint_names: tuple[str, ...] = field(default=DEFAULT_JOINT_NAMES)

    def __post_init__(self) -> None:
        lower = np.asarray(self.lower, dtype=np.float64)
        upper = np.asarray(self.upper, dtype=np.float64)
        for name, limits in (("lower", lower), ("upper", upper)):
            if limits.shape != (NUM_JOINTS,):
                raise PoseError(f"{name} has shape {limits.shape}; expected ({NUM_JOINTS},)")
            if not np.all(np.isfinite(limits)):
                raise PoseError(f"{name} must be finite, got {limits.tolist()}")
        names = tuple(self.joint_names)
        if (
            len(names) != NUM_JOINTS
            or not all(isinstance(n, str) and n for n in names)
            or len(set(names)) != NUM_JOINTS
        ):
            raise PoseError(f"joint_names must be {NUM_JOINTS} distinct non-empty strings, got {names}")
        bad = np.flatnonzero(lower >= upper)
        if bad.size:
            j = int(bad[0])
            raise PoseError(
                f"joint {j + 1} ({names[j]}): lower limit {lower[j]:.6g} rad must be below "
                f"upper limit {upper[j]:.6g} rad"
            )
        if (
            isinstance(self.num_values, bool)
            or int(self.num_values) != self.num_values
            or self.num_values < 2
        ):
            raise PoseError(f"num_values must be an integer >= 2, got {self.num_values!r}")
        object.__setattr__(self, "lower", tuple(float(v) for v in lower))
        object.__setattr__(self, "upper", tuple(float(v) for v in upper))
        object.__setattr__(self, "num_values", int(self.num_values))
        object.__setattr__(self, "joint_names", names)

    # ------------------------------------------------------------------ grid geometry

    @cached_property
    def values(self) -> np.ndarray:
        """``(4, num_values)`` grid values (rad): ``np.linspace(lower[j], upper[j], num_values)``."""
        values = np.linspace(self.lower, self.upper, self.num_values, axis=1)
        values.flags.writeable = False
        return values

    @property
    def num_poses(self) -> int:
        """Number of grid poses, ``num_values ** 4`` (625 for 5 values)."""
        return self.num_values**NUM_JOINTS

    @cached_property
    def indices(self) -> np.ndarray:
        """``(num_poses, 4)`` int64 grid indices of every pose, row ``p`` is pose id ``p``."""
        indices = self.grid_indices(np.arange(self.num_poses))
        indices.flags.writeable = False
        return indices

    @cached_property
    def poses(self) -> np.ndarray:
        """``(num_poses, 4)`` float64 joint values (rad) of every grid pose, row ``p`` is pose id ``p``."""
        poses = self.values[np.arange(NUM_JOINTS), self.indices]
        poses.flags.writeable = False
        return poses

    @cached_property
    def midpoints(self) -> np.ndarray:
        """``(4, num_values - 1)`` midpoints (rad) between consecutive grid values."""
        midpoints = 0.5 * (self.values[:, :-1] + self.values[:, 1:])
        midpoints.flags.writeable = False
        return midpoints

    @cached_property
    def interval_bounds(self) -> np.ndarray:
        """``(4, num_values, 2)`` interval ``[lo, hi]`` (rad) of every joint and grid value.

        ``lo`` is the midpoint to the lower neighbour (``lower`` for the first value) and ``hi``
        the midpoint to the upper neighbour (``upper`` for the last value). See the module
        docstring for which end is open.
        """
        lower = np.asarray(self.lower)[:, None]
        upper = np.asarray(self.upper)[:, None]
        bounds = np.stack([np.hstack([lower, self.midpoints]), np.hstack([self.midpoints, upper])], axis=-1)
        bounds.flags.writeable = False
        return bounds

    def same_as(self, other: PoseGrid, atol: float = 1e-9) -> bool:
        """Whether ``other`` has the same joint names, number of values and limits (within ``atol`` rad)."""
        return (
            self.num_values == other.num_values
            and self.joint_names == other.joint_names
            and np.allclose(self.lower, other.lower, rtol=0.0, atol=atol)
            and np.allclose(self.upper, other.upper, rtol=0.0, atol=atol)
        )

    def describe(self) -> str:
        """One-line human-readable summary used in error messages."""
        ranges = ", ".join(
            f"{n} [{lo:.6g}, {hi:.6g}]"
            for n, lo, hi in zip(self.joint_names, self.lower, self.upper, strict=True)
        )
        return f"{self.num_values} values per joint over {ranges} rad"

    # ------------------------------------------------------------------ ids and indices

    def _check_indices(self, grid_indices: np.ndarray) -> np.ndarray:
        idx = np.asarray(grid_indices)
        if idx.ndim not in (1, 2) or idx.shape[-1] != NUM_JOINTS:
            raise PoseError(
                f"grid indices have shape {idx.shape}; accepted shapes are ({NUM_JOINTS},) and "
                f"(N, {NUM_JOINTS})"
            )
        if idx.size and not np.issubdtype(idx.dtype, np.integer):
            raise PoseError(f"grid indices must be integers, got dtype {idx.dtype}")
        idx = idx.astype(np.int64)
        if np.any((idx < 0) | (idx >= self.num_values)):
            raise PoseError(
                f"grid indices must lie in [0, {self.num_values - 1}], got values from "
                f"{idx.min()} to {idx.max()}"
            )
        return idx

    def pose_id(self, grid_indices: np.ndarray) -> np.ndarray:
        """Pose ids of grid indices.

        Args:
            grid_indices: ``(4,)`` or ``(N, 4)`` integer grid indices, each in ``[0, num_values)``.

        Returns:
            int64 pose ids, shape ``()`` or ``(N,)``: ``i1 * n**3 + i2 * n**2 + i3 * n + i4``.
        """
        idx = self._check_indices(grid_indices)
        strides = self.num_values ** np.arange(NUM_JOINTS - 1, -1, -1, dtype=np.int64)
        return idx @ strides

    def grid_indices(self, pose_id: np.ndarray | int) -> np.ndarray:
        """Grid indices of pose ids (inverse of :meth:`pose_id`).

        Args:
            pose_id: integer pose id(s) of any shape ``S``, each in ``[0, num_poses)``.

        Returns:
            ``S + (4,)`` int64 grid indices.
        """
        ids = np.asarray(pose_id)
        if ids.size and not np.issubdtype(ids.dtype, np.integer):
            raise PoseError(f"pose ids must be integers, got dtype {ids.dtype}")
        ids = ids.astype(np.int64)
        if np.any((ids < 0) | (ids >= self.num_poses)):
            raise PoseError(
                f"pose ids must lie in [0, {self.num_poses - 1}], got values from {ids.min()} to {ids.max()}"
            )
        strides = self.num_values ** np.arange(NUM_JOINTS - 1, -1, -1, dtype=np.int64)
        return (ids[..., None] // strides) % self.num_values

    def discretize(self, poses: np.ndarray) -> np.ndarray:
        """Grid indices of continuous 4-joint poses: each joint maps to the value whose interval holds it.

        Args:
            poses: ``(4,)`` or ``(N, 4)`` joint values (rad), each within ``[lower, upper]`` up to
                :data:`RANGE_TOLERANCE`. A value exactly on a midpoint maps to the upper neighbour.

        Returns:
            int64 grid indices with the shape of ``poses``.

        Raises:
            PoseError: wrong shape, non-finite value, or a value outside its joint range (the
                message names the joint, the value and the accepted range).
        """
        q = np.asarray(poses, dtype=np.float64)
        if q.ndim not in (1, 2) or q.shape[-1] != NUM_JOINTS:
            raise PoseError(
                f"pose has shape {q.shape}; accepted shapes are ({NUM_JOINTS},) and (N, {NUM_JOINTS})"
            )
        q2 = q.reshape(-1, NUM_JOINTS)
        indices = np.empty(q2.shape, dtype=np.int64)
        for j, name in enumerate(self.joint_names):
            lo, hi = self.lower[j], self.upper[j]
            column = q2[:, j]
            outside = ~((column >= lo - RANGE_TOLERANCE) & (column <= hi + RANGE_TOLERANCE))
            if np.any(outside):
                value = column[np.argmax(outside)]
                raise PoseError(
                    f"joint {j + 1} ({name}) value {value:.6g} rad is outside the accepted range "
                    f"[{lo:.6g}, {hi:.6g}] rad (tolerance {RANGE_TOLERANCE:g} rad); "
                    f"{int(outside.sum())} of {column.size} value(s) out of range"
                )
            indices[:, j] = np.searchsorted(self.midpoints[j], column, side="right")
        return indices.reshape(q.shape)

    # ------------------------------------------------------------------ sampling
