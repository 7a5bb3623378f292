"""The clustering's figures: the silhouette sweep and the free-fall feature space."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from itertools import cycle
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from warpfall.io import atomic_save_figure
from warpfall.study.clustering.features import FEATURE_LABELS, FEATURE_NAMES
from warpfall.study.clustering.file import Clustering
from warpfall.study.clustering.kmeans import feature_matrix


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
    features = feature_matrix(stats)
    labels = np.asarray(labels)
    if labels.shape != (features.shape[0],):
        raise ValueError(f"labels have shape {labels.shape}; expected ({features.shape[0]},)")
    body = FEATURE_NAMES.index("impact_body_median")
    if body_names is not None and features[:, body].max() > len(body_names) - 1:
        raise ValueError(
            f"impact body {features[:, body].max():g} is beyond the {len(body_names)} body names given"
        )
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
    return [
        (colormaps["turbo"](x), markers[i % len(markers)]) for i, x in enumerate(np.linspace(0.0, 1.0, count))
    ]


def _darker(color: tuple[float, ...], factor: float = 0.6) -> tuple[float, ...]:
    """``color`` with its RGB scaled by ``factor`` (a marker edge that shows light fills on white)."""
    return (*(factor * c for c in color[:3]), 1.0)
