"""Clustering of the initial arm poses by their free-fall behaviour (paper Section III-C).

Pipeline:

1. :func:`freefall_pose_stats` reduces free-fall episodes (20 per grid pose in the paper) to
   per-pose statistics of the impact time (s), impact body (body index) and maximum contact
   force Mcf (N); :func:`write_freefall_csv` / :func:`read_freefall_csv` store them.
2. :func:`cluster_poses` standardises the three features (median impact time, median impact
   body, 95th percentile of Mcf), runs K-means for every k of a sweep and scores each k with the
   silhouette coefficient.
3. :class:`Clustering` binds a sweep to the robot model and pose grid it was computed for, maps
   poses to cluster ids and is stored as JSON (``results/clusters.json``) with
   :meth:`Clustering.save` / :func:`load_clustering`.
4. :func:`plot_silhouette` and :func:`plot_feature_space` draw the figures.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import cycle
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure
from sklearn.cluster import KMeans
from sklearn.metrics import silhouette_score
from sklearn.preprocessing import StandardScaler
from threadpoolctl import threadpool_limits

from warpfall.io import atomic_save_figure, atomic_write_text
from warpfall.sim.poses import NUM_JOINTS, PoseGrid, from_full_pose

__all__ = [
    "CLUSTER_COMMAND",
    "DEFAULT_CHOSEN_SIZES",
    "DEFAULT_KS",
    "FEATURE_LABELS",
    "FEATURE_NAMES",
    "FREEFALL_COMMAND",
    "STAT_NAMES",
    "ClusterSweep",
    "Clustering",
    "ClusteringFileError",
    "FreefallFileError",
    "KMeansResult",
    "UnknownClusterError",
    "cluster_poses",
    "cluster_styles",
    "feature_space_figure",
    "freefall_pose_stats",
    "load_clustering",
    "plot_feature_space",
    "plot_silhouette",
    "read_freefall_csv",
    "write_freefall_csv",
]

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

DEFAULT_KS = tuple(range(2, 70, 2))
"""Cluster counts of the paper's sweep: 2, 4, ..., 68."""

DEFAULT_CHOSEN_SIZES = MappingProxyType({"large": 4, "medium": 12, "small": 52})
"""Chosen cluster counts per cluster-size name (large clusters = few of them)."""

FREEFALL_COMMAND = "python -m warpfall.study.freefall"
"""Command that runs the free-fall sweep and writes the per-pose statistics."""

CLUSTER_COMMAND = "python -m warpfall.study.freefall --cluster"
"""Command that clusters the free-fall statistics and writes ``results/clusters.json``."""

FORMAT_NAME = "warpfall-clusters"
FORMAT_VERSION = 1

_CSV_INDEX_COLUMNS = tuple(f"i{j + 1}" for j in range(NUM_JOINTS))


class FreefallFileError(ValueError):
    """A free-fall statistics CSV that is missing or malformed."""


class ClusteringFileError(ValueError):
    """A clustering JSON file that is missing, malformed, or made for another model or grid."""


class UnknownClusterError(ValueError):
    """A cluster count ``k``, cluster id or cluster-size name that a clustering does not have."""


# ---------------------------------------------------------------------------- free-fall statistics


def freefall_pose_stats(
    pose_ids: np.ndarray,
    impact_time: np.ndarray,
    impact_body: np.ndarray,
    mcf: np.ndarray,
    num_poses: int = 625,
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
    ``q_<joint name>`` x4 (grid joint values, rad), ``episodes`` and the :data:`STAT_NAMES`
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
    for row, p in enumerate(ids):
        writer.writerow(
            [
                int(p),
                *(int(i) for i in grid.indices[p]),
                *(repr(float(q)) for q in grid.poses[p]),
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
            of poses and the same grid joint values (within 1e-9 rad).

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
        table[:, 1 + NUM_JOINTS : 1 + 2 * NUM_JOINTS], grid.poses, rtol=0.0, atol=1e-9
    ):
        raise FreefallFileError(f"{path}: joint values differ from the expected grid ({grid.describe()})")
    episodes = table[:, 1 + 2 * NUM_JOINTS]
    if np.any(episodes < 1) or np.any(episodes != np.round(episodes)):
        raise FreefallFileError(f"{path}: episodes must be positive integers")
    stats = {"episodes": episodes.astype(np.int64)}
    for offset, name in enumerate(STAT_NAMES):
        stats[name] = table[:, 2 + 2 * NUM_JOINTS + offset].copy()
    return stats


# ---------------------------------------------------------------------------- K-means sweep


@dataclass(frozen=True, eq=False)
class KMeansResult:
    """K-means clustering of the poses for one cluster count ``k``.

    Attributes:
        k: number of clusters.
        labels: ``(P,)`` int64 cluster id of every pose (index = pose id).
        centroids_standardized: ``(k, 3)`` cluster centres in standardised feature units.
        centroids: ``(k, 3)`` cluster centres in original units (s, body index, N).
        silhouette: mean silhouette coefficient in ``[-1, 1]`` (standardised features).
        sizes: ``(k,)`` int64 number of poses per cluster.
        cluster_mcf_p95: ``(k,)`` mean over member poses of the p95 Mcf (N).
        highest_force_cluster: cluster with the largest ``cluster_mcf_p95``.
    """

    k: int
    labels: np.ndarray
    centroids_standardized: np.ndarray
    centroids: np.ndarray
    silhouette: float
    sizes: np.ndarray
    cluster_mcf_p95: np.ndarray
    highest_force_cluster: int

    def check_cluster(self, cluster: int) -> int:
        """Return ``cluster`` as int, or raise :class:`UnknownClusterError` if not in ``[0, k)``."""
        if (
            isinstance(cluster, bool)
            or not isinstance(cluster, (int, np.integer))
            or not 0 <= cluster < self.k
        ):
            raise UnknownClusterError(
                f"unknown cluster id {cluster!r} for k={self.k}; accepted ids are 0 to {self.k - 1}"
            )
        return int(cluster)


@dataclass(frozen=True, eq=False)
class ClusterSweep:
    """K-means results for several cluster counts on the same standardised features.

    Attributes:
        scaler_mean: ``(3,)`` feature means used for standardisation (s, body index, N).
        scaler_scale: ``(3,)`` feature standard deviations (population, as StandardScaler).
        seed: K-means ``random_state``.
        n_init: K-means restarts per k.
        results: k -> :class:`KMeansResult`, in increasing k.
        feature_names: names of the three features (:data:`FEATURE_NAMES`).
    """

    scaler_mean: np.ndarray
    scaler_scale: np.ndarray
    seed: int
    n_init: int
    results: Mapping[int, KMeansResult]
    feature_names: tuple[str, ...] = FEATURE_NAMES

    @property
    def ks(self) -> tuple[int, ...]:
        """Cluster counts of the sweep, increasing."""
        return tuple(self.results)

    @property
    def num_poses(self) -> int:
        """Number of clustered poses."""
        return len(next(iter(self.results.values())).labels)


def _feature_matrix(data: Mapping[str, np.ndarray] | np.ndarray) -> np.ndarray:
    """``(P, 3)`` float64 features from a stats dict (:data:`FEATURE_NAMES` keys) or a matrix."""
    if isinstance(data, Mapping):
        missing = [name for name in FEATURE_NAMES if name not in data]
        if missing:
            raise ValueError(f"stats lack the clustering features {missing}")
        features = np.column_stack([np.asarray(data[name], dtype=np.float64) for name in FEATURE_NAMES])
    else:
        features = np.asarray(data, dtype=np.float64)
    if features.ndim != 2 or features.shape[1] != len(FEATURE_NAMES):
        raise ValueError(
            f"features have shape {features.shape}; "
            f"expected (P, {len(FEATURE_NAMES)}) with columns {FEATURE_NAMES}"
        )
    if not np.all(np.isfinite(features)):
        raise ValueError("features contain non-finite values")
    return features


def cluster_poses(
    data: Mapping[str, np.ndarray] | np.ndarray,
    ks: Iterable[int] = DEFAULT_KS,
    seed: int = 0,
    n_init: int = 10,
) -> ClusterSweep:
    """Standardise the features and run K-means for every ``k`` in ``ks`` (paper Section III-C).

    Args:
        data: per-pose statistics (output of :func:`freefall_pose_stats`) or a ``(P, 3)`` feature
            matrix with columns median impact time (s), median impact body (index), p95 Mcf (N).
        ks: cluster counts, each in ``[2, P - 1]`` (the silhouette needs at least 2 clusters and
            fewer clusters than poses); duplicates are dropped and the sweep is sorted.
        seed: ``random_state`` of :class:`sklearn.cluster.KMeans`; the same seed gives the same labels.
        n_init: K-means restarts per k (the best inertia is kept).

    Returns:
        The :class:`ClusterSweep`.
    """
    features = _feature_matrix(data)
    num_poses = features.shape[0]
    ks = sorted({int(k) for k in ks})
    if not ks:
        raise ValueError("ks is empty; give at least one cluster count")
    bad = [k for k in ks if not 2 <= k <= num_poses - 1]
    if bad:
        raise ValueError(
            f"cluster counts {bad} are invalid for {num_poses} poses; accepted: 2 to {num_poses - 1}"
        )
    scaler = StandardScaler().fit(features)
    standardized = scaler.transform(features)
    results = {}
    for k in ks:
        # A few hundred 3-D points: one BLAS/OpenMP thread is much faster than paying for thread
        # start-up and oversubscription, and a fixed thread count keeps runs machine-independent.
        with threadpool_limits(limits=1):
            kmeans = KMeans(n_clusters=k, random_state=seed, n_init=n_init).fit(standardized)
        labels = kmeans.labels_.astype(np.int64)
        sizes = np.bincount(labels, minlength=k)
        mcf_p95 = np.bincount(labels, weights=features[:, 2], minlength=k) / np.maximum(sizes, 1)
        results[k] = KMeansResult(
            k=k,
            labels=labels,
            centroids_standardized=kmeans.cluster_centers_.astype(np.float64),
            centroids=scaler.inverse_transform(kmeans.cluster_centers_),
            silhouette=float(silhouette_score(standardized, labels)),
            sizes=sizes,
            cluster_mcf_p95=mcf_p95,
            highest_force_cluster=int(np.argmax(mcf_p95)),
        )
    return ClusterSweep(
        scaler_mean=scaler.mean_.copy(),
        scaler_scale=scaler.scale_.copy(),
        seed=int(seed),
        n_init=int(n_init),
        results=MappingProxyType(results),
    )


# ---------------------------------------------------------------------------- clustering file


@dataclass(frozen=True, eq=False)
class Clustering:
    """A :class:`ClusterSweep` bound to the robot model and pose grid it was computed for.

    Args:
        model_id: identifier of the robot model file (a hash supplied by the caller).
        grid: pose grid; the sweep must have ``grid.num_poses`` labels per k (index = pose id).
        sweep: K-means results.
        chosen_sizes: cluster-size name -> k, every k in the sweep (default large/medium/small =
            4/12/52).
    """

    model_id: str
    grid: PoseGrid
    sweep: ClusterSweep
    chosen_sizes: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_CHOSEN_SIZES))

    def __post_init__(self) -> None:
        if not isinstance(self.model_id, str) or not self.model_id:
            raise ValueError(f"model_id must be a non-empty string, got {self.model_id!r}")
        if self.sweep.num_poses != self.grid.num_poses:
            raise ValueError(
                f"the sweep clusters {self.sweep.num_poses} poses but the grid has {self.grid.num_poses}"
            )
        chosen = {str(name): int(k) for name, k in self.chosen_sizes.items()}
        missing = {name: k for name, k in chosen.items() if k not in self.sweep.results}
        if missing:
            raise ValueError(f"chosen sizes {missing} are not in the sweep's ks {list(self.sweep.ks)}")
        object.__setattr__(self, "chosen_sizes", MappingProxyType(chosen))

    @property
    def ks(self) -> tuple[int, ...]:
        """Cluster counts available, increasing."""
        return self.sweep.ks

    def result(self, k: int) -> KMeansResult:
        """The K-means result for ``k`` clusters; :class:`UnknownClusterError` if ``k`` was not swept."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or int(k) not in self.sweep.results:
            raise UnknownClusterError(f"unknown cluster count k={k!r}; accepted values are {list(self.ks)}")
        return self.sweep.results[int(k)]

    def chosen(self, size: str) -> KMeansResult:
        """The K-means result of a chosen cluster size (``"large"``, ``"medium"``, ``"small"`` by default)."""
        if size not in self.chosen_sizes:
            raise UnknownClusterError(
                f"unknown cluster size {size!r}; accepted values are {list(self.chosen_sizes)}"
            )
        return self.sweep.results[self.chosen_sizes[size]]

    def cluster_of(self, pose: np.ndarray, k: int) -> int | np.ndarray:
        """Cluster id(s) of continuous arm poses for ``k`` clusters (paper Section IV-B).

        Each joint value is mapped to the grid value whose interval holds it
        (:meth:`PoseGrid.discretize`), and the resulting grid pose's label is returned.

        Args:
            pose: ``(4,)``/``(N, 4)`` pose joints or ``(14,)``/``(N, 14)`` symmetric full arm poses (rad).
            k: cluster count, one of :attr:`ks`.

        Returns:
            An ``int`` for a single pose, else an ``(N,)`` int64 array.

        Raises:
            UnknownClusterError: ``k`` not in the sweep.
            PoseError: wrong shape, asymmetric 14-joint pose, or a joint out of range.
        """
        labels = self.result(k).labels
        ids = self.grid.pose_id(self.grid.discretize(from_full_pose(pose)))
        clusters = labels[ids]
        return int(clusters) if clusters.ndim == 0 else clusters

    def poses_of(self, k: int, cluster: int) -> np.ndarray:
        """``(n,)`` int64 ids of the grid poses in ``cluster`` for ``k`` clusters, increasing."""
        result = self.result(k)
        return np.flatnonzero(result.labels == result.check_cluster(cluster))

    def to_json_dict(self) -> dict[str, Any]:
        """JSON-serialisable representation (the ``clusters.json`` schema)."""
        sweep = self.sweep
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "metadata": {
                "model_id": self.model_id,
                "grid": {
                    "lower": list(self.grid.lower),
                    "upper": list(self.grid.upper),
                    "num_values": self.grid.num_values,
                    "joint_names": list(self.grid.joint_names),
                },
                "feature_names": list(sweep.feature_names),
                "feature_labels": list(FEATURE_LABELS),
                "scaler": {"mean": sweep.scaler_mean.tolist(), "scale": sweep.scaler_scale.tolist()},
                "seed": sweep.seed,
                "n_init": sweep.n_init,
                "ks": list(sweep.ks),
                "chosen_sizes": dict(self.chosen_sizes),
            },
            "clusterings": {
                str(k): {
                    "labels": r.labels.tolist(),
                    "centroids_standardized": r.centroids_standardized.tolist(),
                    "centroids": r.centroids.tolist(),
                    "silhouette": r.silhouette,
                    "sizes": r.sizes.tolist(),
                    "cluster_mcf_p95": r.cluster_mcf_p95.tolist(),
                    "highest_force_cluster": r.highest_force_cluster,
                }
                for k, r in sweep.results.items()
            },
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the clustering as JSON to ``path`` atomically; return the path.

        The metadata is indented; each k's entry is written on one line, so that the file stays
        short (one line per k instead of one per label) and diffs show which k changed.
        """
        document = self.to_json_dict()
        entries = document.pop("clusterings")
        head = json.dumps(document, indent=1, allow_nan=False)
        lines = ",\n".join(f"  {json.dumps(k)}: {json.dumps(v, allow_nan=False)}" for k, v in entries.items())
        return atomic_write_text(path, head[: -len("\n}")] + ',\n "clusterings": {\n' + lines + "\n }\n}\n")

    @classmethod
    def from_json_dict(cls, data: Any) -> Clustering:
        """Inverse of :meth:`to_json_dict`; raises :class:`ClusteringFileError` if malformed."""
        root = _Reader(data, "file")
        if root.get("format").value != FORMAT_NAME or root.get("version").value != FORMAT_VERSION:
            raise ClusteringFileError(
                f"unsupported format {root.get('format').value!r} version {root.get('version').value!r}; "
                f"expected {FORMAT_NAME!r} version {FORMAT_VERSION}"
            )
        meta = root.get("metadata")
        grid_data = meta.get("grid")
        try:
            grid = PoseGrid(
                lower=grid_data.array("lower", (NUM_JOINTS,)),
                upper=grid_data.array("upper", (NUM_JOINTS,)),
                num_values=grid_data.integer("num_values"),
                joint_names=tuple(grid_data.get("joint_names").value),
            )
        except (TypeError, ValueError) as error:
            raise ClusteringFileError(f"metadata.grid is invalid: {error}") from None
        num_features = len(FEATURE_NAMES)
        feature_names = tuple(meta.get("feature_names").value)
        if feature_names != FEATURE_NAMES:
            raise ClusteringFileError(
                f"metadata.feature_names is {list(feature_names)}; expected {list(FEATURE_NAMES)}"
            )
        ks_array = meta.array("ks", (None,))
        if ks_array.size == 0 or np.any(ks_array != np.round(ks_array)) or np.any(ks_array < 2):
            raise ClusteringFileError(
                f"metadata.ks must be a non-empty list of integers >= 2, got {ks_array.tolist()}"
            )
        ks = [int(k) for k in ks_array]
        entries = root.get("clusterings")
        results = {}
        for k in ks:
            entry = entries.get(str(k))
            labels = entry.array("labels", (grid.num_poses,)).astype(np.int64)
            if np.any((labels < 0) | (labels >= k)):
                raise ClusteringFileError(f"clusterings.{k}.labels must lie in [0, {k - 1}]")
            results[k] = KMeansResult(
                k=k,
                labels=labels,
                centroids_standardized=entry.array("centroids_standardized", (k, num_features)),
                centroids=entry.array("centroids", (k, num_features)),
                silhouette=float(entry.array("silhouette", ())),
                sizes=entry.array("sizes", (k,)).astype(np.int64),
                cluster_mcf_p95=entry.array("cluster_mcf_p95", (k,)),
                highest_force_cluster=entry.integer("highest_force_cluster", upper=k),
            )
        sweep = ClusterSweep(
            scaler_mean=meta.get("scaler").array("mean", (num_features,)),
            scaler_scale=meta.get("scaler").array("scale", (num_features,)),
            seed=meta.integer("seed"),
            n_init=meta.integer("n_init"),
            results=MappingProxyType(results),
            feature_names=feature_names,
        )
        model_id = meta.get("model_id").value
        chosen = meta.get("chosen_sizes").value
        if not isinstance(model_id, str) or not isinstance(chosen, dict):
            raise ClusteringFileError(
                "metadata.model_id must be a string and metadata.chosen_sizes an object"
            )
        try:
            return cls(model_id=model_id, grid=grid, sweep=sweep, chosen_sizes=chosen)
        except (TypeError, ValueError) as error:
            raise ClusteringFileError(f"inconsistent clustering file: {error}") from None


@dataclass(frozen=True)
class _Reader:
    """Navigates parsed JSON, turning missing keys and bad values into :class:`ClusteringFileError`."""

    value: Any
    where: str

    def get(self, key: str) -> _Reader:
        if not isinstance(self.value, dict):
            raise ClusteringFileError(f"{self.where} must be a JSON object")
        if key not in self.value:
            raise ClusteringFileError(f"missing key {key!r} in {self.where}")
        return _Reader(self.value[key], key if self.where == "file" else f"{self.where}.{key}")

    def array(self, key: str, shape: tuple[int | None, ...]) -> np.ndarray:
        item = self.get(key)
        try:
            array = np.asarray(item.value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ClusteringFileError(f"{item.where} must be numeric") from None
        if array.ndim != len(shape) or any(
            s is not None and s != a for s, a in zip(shape, array.shape, strict=True)
        ):
            expected = tuple("n" if s is None else s for s in shape)
            raise ClusteringFileError(f"{item.where} has shape {array.shape}; expected {expected}")
        if not np.all(np.isfinite(array)):
            raise ClusteringFileError(f"{item.where} contains non-finite values")
        return array

    def integer(self, key: str, upper: int | None = None) -> int:
        item = self.get(key)
        value = item.value
        if (
            isinstance(value, bool)
            or not isinstance(value, int)
            or value < 0
            or (upper is not None and value >= upper)
        ):
            bound = "" if upper is None else f" below {upper}"
            raise ClusteringFileError(f"{item.where} must be a non-negative integer{bound}, got {value!r}")
        return value


def load_clustering(
    path: str | os.PathLike[str],
    expected_model_id: str | None = None,
    expected_grid: PoseGrid | None = None,
) -> Clustering:
    """Load a clustering written by :meth:`Clustering.save`.

    Args:
        path: JSON file, normally ``results/clusters.json``.
        expected_model_id: if given, the file's ``model_id`` must equal it.
        expected_grid: if given, the file's grid must match it (:meth:`PoseGrid.same_as`).

    Raises:
        ClusteringFileError: missing file (the message says how to create it), invalid JSON,
            missing keys or bad values, or a file made for another model or grid (both named).
    """
    path = Path(path)
    if not path.is_file():
        raise ClusteringFileError(
            f"clustering file {path} does not exist; create it by running the free-fall sweep "
            f"`{FREEFALL_COMMAND}` and then the clustering `{CLUSTER_COMMAND}`"
        )
    rerun = f"re-create it with `{FREEFALL_COMMAND}` and `{CLUSTER_COMMAND}`"
    restore = f"restore the committed one with `git checkout -- {path}`, or {rerun}"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ClusteringFileError(f"{path} is not valid JSON: {error}; {restore}") from None
    try:
        clustering = Clustering.from_json_dict(data)
    except ClusteringFileError as error:
        raise ClusteringFileError(f"{path}: {error}; it is not a warpfall clustering file: "
                                  f"{restore}") from None
    if expected_model_id is not None and clustering.model_id != expected_model_id:
        raise ClusteringFileError(
            f"{path} was made for model {clustering.model_id!r} but the current model is "
            f"{expected_model_id!r}; {rerun}"
        )
    if expected_grid is not None and not clustering.grid.same_as(expected_grid):
        raise ClusteringFileError(
            f"{path} was made for the pose grid ({clustering.grid.describe()}) but the expected grid is "
            f"({expected_grid.describe()}); {rerun}"
        )
    return clustering


# ---------------------------------------------------------------------------- figures


def plot_silhouette(clustering: Clustering, path: str | os.PathLike[str]) -> Path:
    """Plot the silhouette score against the number of clusters k, marking the chosen sizes; save PNG."""
    ks = np.array(clustering.ks)
    scores = np.array([clustering.result(k).silhouette for k in ks])
    figure = Figure(figsize=(7.0, 4.0), layout="constrained")
    axes = figure.add_subplot()
    axes.plot(ks, scores, marker="o", markersize=3.5, color="tab:blue", label="K-means")
    marker_colors = cycle(("tab:red", "tab:green", "tab:purple", "tab:orange"))
    for (name, k), color in zip(clustering.chosen_sizes.items(), marker_colors, strict=False):
        score = clustering.result(k).silhouette
        axes.axvline(k, color=color, linestyle=":", linewidth=1.0)
        axes.plot(
            [k],
            [score],
            marker="*",
            markersize=13,
            color=color,
            linestyle="none",
            label=f"{name}: k={k} (s={score:.3f})",
        )
    axes.set_xlabel("number of clusters k")
    axes.set_ylabel("silhouette score (standardised features)")
    axes.set_title(f"K-means on {clustering.grid.num_poses} free-fall poses")
    axes.grid(True, alpha=0.3)
    axes.legend(fontsize=8, loc="best")
    return atomic_save_figure(figure, path, dpi=130)


def plot_feature_space(
    stats: Mapping[str, np.ndarray] | np.ndarray,
    labels: np.ndarray,
    path: str | os.PathLike[str],
    title: str | None = None,
    body_names: Sequence[str] | None = None,
) -> Path:
    """Save :func:`feature_space_figure` as PNG at ``path``."""
    return atomic_save_figure(feature_space_figure(stats, labels, title, body_names), path, dpi=130)


def feature_space_figure(
    stats: Mapping[str, np.ndarray] | np.ndarray,
    labels: np.ndarray,
    title: str | None = None,
    body_names: Sequence[str] | None = None,
) -> Figure:
    """Scatter the three clustering features pairwise, one colour and marker per cluster.

    The impact body is on the vertical axis of both panels that show it, so that its ticks can
    carry the body names.

    Args:
        stats: per-pose statistics or a ``(P, 3)`` feature matrix (see :func:`cluster_poses`).
        labels: ``(P,)`` cluster id of every pose, e.g. ``clustering.result(12).labels``.
        title: figure title; defaults to the number of clusters.
        body_names: name of every body index (Newton's order, docs/ROBOT.md), e.g.
            ``RobotLayout.body_names``; the impact-body ticks name them. ``None``: indices.
    """
    features = _feature_matrix(stats)
    labels = np.asarray(labels)
    if labels.shape != (features.shape[0],):
        raise ValueError(f"labels have shape {labels.shape}; expected ({features.shape[0]},)")
    body = FEATURE_NAMES.index("impact_body_median")
    if body_names is not None and features[:, body].max() > len(body_names) - 1:
        raise ValueError(f"impact body {features[:, body].max():g} is beyond the {len(body_names)} "
                         "body names given")
    clusters = np.unique(labels)
    styles = cluster_styles(clusters.size)
    figure = Figure(figsize=(15.0, 5.6), layout="constrained")
    axes_list = figure.subplots(1, 3)
    time, force = FEATURE_NAMES.index("impact_time_median"), FEATURE_NAMES.index("mcf_p95")
    for axes, (a, b) in zip(axes_list, ((time, body), (time, force), (force, body)), strict=True):
        for cluster, (color, marker) in zip(clusters, styles, strict=True):
            members = labels == cluster
            axes.scatter(
                features[members, a],
                features[members, b],
                s=16 if marker == "o" else 22,
                color=color,
                marker=marker,
                alpha=0.8,
                edgecolors=_darker(color) if marker != "o" else "none",
                linewidths=0.6,
                label=str(cluster),
            )
        axes.set_xlabel(FEATURE_LABELS[a])
        axes.set_ylabel(FEATURE_LABELS[b])
        axes.grid(True, alpha=0.3)
        if b == body and body_names is not None:
            axes.set_yticks(np.arange(len(body_names)), list(body_names), fontsize=7)
            axes.set_ylim(-0.7, len(body_names) - 0.3)
            axes.set_ylabel("median impact body (a half: two bodies tie)")
    if clusters.size <= 20:
        figure.legend(
            *axes_list[0].get_legend_handles_labels(),
            title="cluster",
            loc="outside right center",
            fontsize=8,
            markerscale=1.5,
        )
    figure.suptitle(title or f"Free-fall features of {features.shape[0]} poses, k={clusters.size} clusters")
    return figure


def cluster_styles(count: int) -> list[tuple[tuple[float, ...], str]]:
    """``count`` (colour, marker) pairs, all colours distinct: tab10 circles for the first ten
    clusters, then tab20's light shades as triangles (up to 20), else turbo samples with markers
    cycling; qualitative first so that neighbouring cluster ids never look alike."""
    if count <= 20:
        tab10, tab20 = colormaps["tab10"], colormaps["tab20"]
        styles = [(tab10(i), "o") for i in range(10)] + [(tab20(2 * i + 1), "^") for i in range(10)]
        return styles[:count]
    markers = ("o", "^", "s", "D", "v", "P", "X")
    return [(colormaps["turbo"](x), markers[i % len(markers)])
            for i, x in enumerate(np.linspace(0.0, 1.0, count))]


def _darker(color: tuple[float, ...], factor: float = 0.6) -> tuple[float, ...]:
    """``color`` with its RGB scaled by ``factor`` (a marker edge that shows light fills on white)."""
    return (*(factor * c for c in color[:3]), 1.0)
