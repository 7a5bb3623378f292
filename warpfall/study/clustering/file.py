"""A clustering bound to the robot model and pose grid it was made for, and its JSON file
(``results/clusters.json``): pose -> cluster id, the members of a cluster, the chosen sizes."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from warpfall import paper, paths
from warpfall.io import atomic_write_text
from warpfall.sim.poses import NUM_JOINTS, PoseGrid, from_full_pose
from warpfall.study.clustering.features import FEATURE_LABELS, FEATURE_NAMES, FREEFALL_COMMAND

CLUSTER_COMMAND = "python -m warpfall.study.clustering.freefall --cluster"
"""Command that clusters the free-fall statistics and writes ``results/clusters.json``."""


FORMAT_NAME = "warpfall-clusters"


FORMAT_VERSION = 1


class ClusteringFileError(ValueError):
    """A clustering JSON file that is missing, malformed, or made for another model or grid."""


class UnknownClusterError(ValueError):
    """A cluster count ``k``, cluster id or cluster-size name that a clustering does not have."""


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
    chosen_sizes: Mapping[str, int] = field(default_factory=lambda: dict(paper.CLUSTER_SIZES))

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
    restore = (
        f"restore the committed one with `git checkout -- {path}`, or {rerun}"
        if path.resolve().is_relative_to(paths.ROOT)  # git restores only the checkout's files
        else f"restore it from where it came from, or {rerun}"
    )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ClusteringFileError(f"{path} is not valid JSON: {error}; {restore}") from None
    try:
        clustering = Clustering.from_json_dict(data)
    except ClusteringFileError as error:
        raise ClusteringFileError(
            f"{path}: {error}; it is not a warpfall clustering file: {restore}"
        ) from None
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


def chosen_clusters(path: str | os.PathLike[str]) -> tuple[dict[str, int], dict[str, int]]:
    """``({size: k}, {size: highest-force cluster})`` of a clustering file's chosen sizes, read as
    plain JSON without the rest of the file: what a plan of runs needs (the Table III members train
    on each size's highest-force cluster), cheaply. :class:`ClusteringFileError` names what is wrong.
    """
    try:
        data = json.loads(Path(path).read_text())
        sizes = {name: int(k) for name, k in data["metadata"]["chosen_sizes"].items()}
        highest = {
            name: int(data["clusterings"][str(k)]["highest_force_cluster"]) for name, k in sizes.items()
        }
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ClusteringFileError(
            f"{path}: cannot read the chosen cluster sizes ({type(exc).__name__}: {exc}); "
            f"make it with `{CLUSTER_COMMAND}`"
        ) from None
    return sizes, highest
