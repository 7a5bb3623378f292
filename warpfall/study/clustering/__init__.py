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
4. ``gate``: :func:`cluster_of_arms`, the multi-policy's gate extended to asymmetric poses.
5. ``plots``: :func:`plot_silhouette` and :func:`plot_feature_space` draw the figures.

The names below are loaded on first use: reading a clustering file needs neither scikit-learn nor
matplotlib.
"""

from warpfall.lazy import lazy_names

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
        "chosen_clusters",
        "ClusterSweep",
        "Clustering",
        "ClusteringFileError",
        "KMeansResult",
        "UnknownClusterError",
        "load_clustering",
    ),
    "gate": ("cluster_of_arms", "gate_arm", "pair_cluster_table", "split_arms"),
    "kmeans": ("DEFAULT_KS", "cluster_poses"),
    "plots": ("cluster_styles", "feature_space_figure", "plot_feature_space", "plot_silhouette"),
}
__getattr__, __all__ = lazy_names(__name__, _WHERE)
