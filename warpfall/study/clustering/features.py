"""Per-pose free-fall statistics (impact time, impact body, Mcf) and their CSV file."""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from warpfall import paper
from warpfall.io import atomic_write_text
from warpfall.sim.poses import NUM_JOINTS, PoseGrid
from warpfall.sim.start_poses import start_poses

STAT_NAMES = (
    "impact_time_mean",
    "impact_time_median",
    "impact_body_mean",
    "impact_body_median",
    "mcf_mean",
    "mcf_p95",
)
"""Per-pose statistics: impact time (s), impact body (index) and Mcf (N) summaries."""


FEATURE_NAMES = ("impact_time_median", "impact_body_median", "mcf_p95")
"""Clustering features, in feature-matrix column order."""


FEATURE_LABELS = ("median impact time (s)", "median impact body (index)", "p95 max contact force (N)")
"""Axis labels of the clustering features, with units."""


FREEFALL_COMMAND = "python -m warpfall.study.clustering.freefall"
"""Command that runs the free-fall sweep and writes the per-pose statistics."""


_CSV_INDEX_COLUMNS = tuple(f"i{j + 1}" for j in range(NUM_JOINTS))


class FreefallFileError(ValueError):
    """A free-fall statistics CSV that is missing or malformed."""


def freefall_pose_stats(
    pose_ids: np.ndarray,
    impact_time: np.ndarray,
    impact_body: np.ndarray,
    mcf: np.ndarray,
    num_poses: int = paper.GRID_POSES,
) -> dict[str, np.ndarray]:
    """Per-pose statistics of free-fall episodes.

    Args:
        pose_ids: ``(E,)`` integer pose id of every episode, in ``[0, num_poses)``.
        impact_time: ``(E,)`` time of the maximum contact force (s).
        impact_body: ``(E,)`` index of the body that receives the maximum contact force.
        mcf: ``(E,)`` maximum contact force Mcf (N) = max over time and bodies of ``|cf_z|``.
        num_poses: number of poses; every pose must have at least one episode.

    Returns:
        Dict of ``(num_poses,)`` arrays: ``episodes`` (int64 count) and the :data:`STAT_NAMES`
        (float64): impact-time mean and median (s), impact-body mean and median (index),
        Mcf mean and 95th percentile (N). Percentiles use ``np.percentile``'s default
        ``"linear"`` method (interpolation between order statistics).

    Raises:
        ValueError: inconsistent shapes, non-finite values, pose ids out of range, or poses
            without any episode (named in the message).
    """
    ids = np.asarray(pose_ids)
    if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
        raise ValueError(f"pose_ids must be a 1-D integer array, got shape {ids.shape} dtype {ids.dtype}")
    ids = ids.astype(np.int64)
    columns = {"impact_time": impact_time, "impact_body": impact_body, "mcf": mcf}
    values = {}
    for name, column in columns.items():
        array = np.asarray(column, dtype=np.float64)
        if array.shape != ids.shape:
            raise ValueError(f"{name} has shape {array.shape}; expected {ids.shape} like pose_ids")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{name} contains non-finite values")
        values[name] = array
    if np.any((ids < 0) | (ids >= num_poses)):
        raise ValueError(f"pose ids must lie in [0, {num_poses - 1}], got {ids.min()} to {ids.max()}")
    counts = np.bincount(ids, minlength=num_poses)
    missing = np.flatnonzero(counts == 0)
    if missing.size:
        shown = ", ".join(str(p) for p in missing[:20]) + (", ..." if missing.size > 20 else "")
        raise ValueError(f"{missing.size} of {num_poses} poses have no episodes: {shown}")
    order = np.argsort(ids, kind="stable")
    splits = np.cumsum(counts)[:-1]

    def per_pose(array: np.ndarray, reducer) -> np.ndarray:
        return np.array([reducer(group) for group in np.split(array[order], splits)])

    return {
        "episodes": counts.astype(np.int64),
        "impact_time_mean": per_pose(values["impact_time"], np.mean),
        "impact_time_median": per_pose(values["impact_time"], np.median),
        "impact_body_mean": per_pose(values["impact_body"], np.mean),
        "impact_body_median": per_pose(values["impact_body"], np.median),
        "mcf_mean": per_pose(values["mcf"], np.mean),
        "mcf_p95": per_pose(values["mcf"], lambda group: np.percentile(group, 95.0)),
    }


def _csv_header(joint_names: Iterable[str]) -> list[str]:
    return ["pose_id", *_CSV_INDEX_COLUMNS, *(f"q_{n}" for n in joint_names), "episodes", *STAT_NAMES]


def write_freefall_csv(
    path: str | os.PathLike[str],
    grid: PoseGrid,
    stats: Mapping[str, np.ndarray],
    pose_ids: np.ndarray | None = None,
) -> Path:
    """Write per-pose free-fall statistics as CSV, atomically; return the path.

    One row per pose (in pose-id order) with columns ``pose_id``, ``i1..i4`` (grid indices),
    ``q_<joint name>`` x4 (the pose's start values, rad: its grid values, or where those collide its
    moved values, :mod:`warpfall.sim.start_poses`), ``episodes`` and the :data:`STAT_NAMES`
    (impact times in s, impact bodies as indices, Mcf in N). Floats are written with full
    precision so that :func:`read_freefall_csv` returns them exactly.

    Args:
        path: destination file.
        grid: pose grid the statistics were computed on.
        stats: output of :func:`freefall_pose_stats`, arrays of shape ``(grid.num_poses,)``, or
            ``(len(pose_ids),)`` for a subset.
        pose_ids: the grid poses the rows describe (default: all, in order). A subset file is
            for inspection only: :func:`read_freefall_csv` wants every pose.
    """
    ids = np.arange(grid.num_poses) if pose_ids is None else np.asarray(pose_ids, dtype=np.int64)
    for name in ("episodes", *STAT_NAMES):
        if name not in stats:
            raise ValueError(f"stats lack {name!r}; expected keys {['episodes', *STAT_NAMES]}")
        if np.shape(stats[name]) != ids.shape:
            raise ValueError(f"stats[{name!r}] has shape {np.shape(stats[name])}; expected {ids.shape}")
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(_csv_header(grid.joint_names))
    episodes = np.asarray(stats["episodes"], dtype=np.int64)
    columns = [np.asarray(stats[name], dtype=np.float64) for name in STAT_NAMES]
    starts = start_poses(grid)
    for row, p in enumerate(ids):
        writer.writerow(
            [
                int(p),
                *(int(i) for i in grid.indices[p]),
                *(repr(float(q)) for q in starts[p]),
                int(episodes[row]),
                *(repr(float(c[row])) for c in columns),
            ]
        )
    return atomic_write_text(path, buffer.getvalue())


def read_freefall_csv(path: str | os.PathLike[str], grid: PoseGrid | None = None) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_freefall_csv`.

    Args:
        path: CSV file.
        grid: if given, the file must match it: same joint names (``q_`` columns), same number
            of poses and the same start values (within 1e-9 rad): a study of the grid values
            from before the colliding poses moved is refused.

    Returns:
        Dict like :func:`freefall_pose_stats`: ``episodes`` and :data:`STAT_NAMES` arrays of
        shape ``(P,)`` with ``P = n**4`` rows for ``n`` grid values per joint.

    Raises:
        FreefallFileError: missing file, unexpected header, wrong row count, unparsable or
            inconsistent rows, or a grid mismatch.
    """
    path = Path(path)
    if not path.is_file():
        raise FreefallFileError(
            f"free-fall statistics file {path} does not exist; create it with `{FREEFALL_COMMAND}`"
        )
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        raise FreefallFileError(f"{path} is empty; expected a header row and one row per pose")
    header = rows[0]
    joint_columns = header[1 + NUM_JOINTS : 1 + 2 * NUM_JOINTS]
    joint_names = [c[2:] for c in joint_columns]
    if len(header) != len(_csv_header(joint_names)) or not all(c.startswith("q_") for c in joint_columns):
        raise FreefallFileError(
            f"{path} has header {header}; expected {_csv_header(('<joint>',) * NUM_JOINTS)}"
        )
    expected_header = _csv_header(joint_names if grid is None else grid.joint_names)
    if header != expected_header:
        raise FreefallFileError(f"{path} has header {header}; expected {expected_header}")
    body = rows[1:]
    num_values = round(len(body) ** (1.0 / NUM_JOINTS)) if body else 0
    expected_rows = grid.num_poses if grid is not None else num_values**NUM_JOINTS
    if len(body) != expected_rows or expected_rows == 0:
        raise FreefallFileError(
            f"{path} has {len(body)} data rows; expected "
            + (
                f"{grid.num_poses} (one per grid pose)"
                if grid is not None
                else "n**4 rows for n grid values per joint"
            )
        )
    ragged = [line for line, row in enumerate(body, start=2) if len(row) != len(header)]
    if ragged:
        raise FreefallFileError(
            f"{path}: line {ragged[0]} has a number of fields different from the header's {len(header)}"
        )
    try:
        table = np.array([[float(v) for v in row] for row in body], dtype=np.float64)
    except ValueError as error:
        raise FreefallFileError(f"{path} contains a value that is not a number: {error}") from None
    if not np.all(np.isfinite(table)):
        raise FreefallFileError(f"{path} contains non-finite values")
    n = grid.num_values if grid is not None else num_values
    pose_ids = np.arange(len(body))
    strides = n ** np.arange(NUM_JOINTS - 1, -1, -1)
    expected_indices = (pose_ids[:, None] // strides) % n
    if not np.array_equal(table[:, 0], pose_ids) or not np.array_equal(
        table[:, 1 : 1 + NUM_JOINTS], expected_indices
    ):
        raise FreefallFileError(
            f"{path}: pose_id and i1..i4 columns must enumerate the grid in pose-id order"
        )
    if grid is not None and not np.allclose(
        table[:, 1 + NUM_JOINTS : 1 + 2 * NUM_JOINTS], start_poses(grid), rtol=0.0, atol=1e-9
    ):
        raise FreefallFileError(
            f"{path}: joint values differ from the expected grid's start poses ({grid.describe()}); "
            f"a study from before the colliding poses moved (docs/POSES.md)? Rerun `{FREEFALL_COMMAND}`"
        )
    episodes = table[:, 1 + 2 * NUM_JOINTS]
    if np.any(episodes < 1) or np.any(episodes != np.round(episodes)):
        raise FreefallFileError(f"{path}: episodes must be positive integers")
    stats = {"episodes": episodes.astype(np.int64)}
    for offset, name in enumerate(STAT_NAMES):
        stats[name] = table[:, 2 + 2 * NUM_JOINTS + offset].copy()
    return stats
