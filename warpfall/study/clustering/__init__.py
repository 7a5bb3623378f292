"""Clustering of the initial arm poses by their free-fall behaviour (paper Section III-C).

1. ``features``: :func:`freefall_pose_stats` reduces free-fall episodes (20 per grid pose in the
   paper) to per-pose statistics of the impact time (s), impact body (index) and maximum contact
   force Mcf (N); :func:`write_freefall_csv` / :func:`read_freefall_csv` store them.
2. ``kmeans``: :func:`cluster_poses` standardises the three features (median impact time, median
   impact body, 95th percentile of Mcf), runs K-means for every k of a sweep and scores each k with
   the silhouette coefficient.
3. ``file``: :class:`Clustering` binds a sweep to the robot model and pose grid it was computed for,
   maps poses to cluster ids and is stored as JSON (``results/clusters.json``) with
   :meth:`Clustering.save` / :func:`load_clustering`.
4. ``plots``: :func:`plot_silhouette` and :func:`plot_feature_space` draw the figures.

The names below are loaded on first use: reading a clustering file needs neither scikit-learn nor
matplotlib.
"""

import importlib

_WHERE = {
    "features": (
        "FEATURE_LABELS",
        "FEATURE_NAMES",
        "FREEFALL_COMMAND",
        "STAT_NAMES",
        "FreefallFileError",
        "freefall_pose_stats",
        "read_freefall_csv",
        "write_freefall_csv",
    ),
    "file": (
        "CLUSTER_COMMAND",
        "DEFAULT_CHOSEN_SIZES",
        "ClusterSweep",
        "Clustering",
        "ClusteringFileError",
        "KMeansResult",
        "UnknownClusterError",
        "load_clustering",
    ),
    "kmeans": ("DEFAULT_KS", "cluster_poses"),
    "plots": ("cluster_styles", "feature_space_figure", "plot_feature_space", "plot_silhouette"),
}
_MODULE_OF = {name: module for module, names in _WHERE.items() for name in names}
__all__ = sorted(_MODULE_OF)


def __getattr__(name: str):
    if name in _MODULE_OF:
        return getattr(importlib.import_module(f"{__name__}.{_MODULE_OF[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
