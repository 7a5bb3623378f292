"""K-means over the standardised free-fall features, for every k of the paper's sweep, scored by
the silhouette coefficient (scikit-learn)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from types import MappingProxyType

import numpy as np
from sklearn.cluster import KMeans
from sklearn.metrics import silhouette_score
from sklearn.preprocessing import StandardScaler
from threadpoolctl import threadpool_limits

from warpfall.study.clustering.features import FEATURE_NAMES
from warpfall.study.clustering.file import ClusterSweep, KMeansResult

DEFAULT_KS = tuple(range(2, 70, 2))
"""Cluster counts of the paper's sweep: 2, 4, ..., 68."""


def feature_matrix(data: Mapping[str, np.ndarray] | np.ndarray) -> np.ndarray:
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
    features = feature_matrix(data)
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
