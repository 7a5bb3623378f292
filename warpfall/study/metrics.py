"""Damage metrics of a policy relative to free fall (paper Sections III-C and V, Tables III/IV).

For every initial pose ``p`` let ``Mcf_free[p]`` and ``Mcf_policy[p]`` be the mean over test
episodes of the maximum contact force (N). Then

* ``delta[p] = (Mcf_free[p] - Mcf_policy[p]) / Mcf_free[p]`` (ΔM, a fraction; positive = less force),
* pose ``p`` is a *success* when ``Mcf_policy[p] < Mcf_free[p]`` (strictly lower; equal is a failure),
* ``TdM`` = mean of ``delta`` over poses, ``TS`` = share of successes (both fractions here,
  reported in percent in the tables),
* ``s_mean ± s_std`` / ``f_mean ± f_std``: mean and standard deviation of ``delta`` over the
  successes / failures. Standard deviations are population ones (``np.std`` default ``ddof=0``);
  statistics of an empty set are NaN.

Beyond the paper, two measures that a few poses cannot dominate: ``mcf_ratio``, the mean Mcf of the
policy over the mean Mcf of free fall (over poses: with the same episodes per pose, the ratio of the
episode means), and ``median_dM``, the median of ``delta`` over poses. ``TdM`` averages ratios, so
a soft free fall (hands first, under 2 kN) that the policy turns into 3 kN weighs as much as a
5 kN fall it halves; the ratio of means weighs every newton alike and the median ignores the tails.

95% percentile-bootstrap confidence intervals of ``TdM``, ``TS``, ``mcf_ratio`` and ``median_dM``
are computed by resampling poses with replacement (the same resamples for all four).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from warpfall.io import atomic_write_text

__all__ = ["FallComparison", "compare_to_free_fall", "format_table", "pose_mean_mcf", "write_tables"]

TABLE_KINDS = {"iii": "Cluster size", "iv": "Method"}
"""Table layout -> name of the first column (Table III rows are cluster sizes, Table IV methods)."""

_CSV_FIELDS = (
    "num_poses",
    "TdM",
    "TdM_ci_low",
    "TdM_ci_high",
    "TS",
    "TS_ci_low",
    "TS_ci_high",
    "s_mean",
    "s_std",
    "f_mean",
    "f_std",
    "count_success",
    "count_fail",
    "mcf_ratio",
    "mcf_ratio_ci_low",
    "mcf_ratio_ci_high",
    "median_dM",
    "median_dM_ci_low",
    "median_dM_ci_high",
    "bootstrap",
    "confidence",
    "seed",
)


def pose_mean_mcf(
    pose_ids: np.ndarray, mcf: np.ndarray, num_poses: int, allow_missing: bool = False
) -> np.ndarray:
    """Mean maximum contact force per pose.

    Args:
        pose_ids: ``(E,)`` integer pose id of every episode, in ``[0, num_poses)``.
        mcf: ``(E,)`` maximum contact force Mcf of every episode (N).
        num_poses: number of poses P.
        allow_missing: if True, poses without episodes get NaN (e.g. when only one cluster's
            poses were tested); otherwise they raise.

    Returns:
        ``(P,)`` float64 mean Mcf (N).

    Raises:
        ValueError: shapes differ, non-finite Mcf, ids out of range, or (unless
            ``allow_missing``) poses without episodes, named in the message.
    """
    ids = np.asarray(pose_ids)
    values = np.asarray(mcf, dtype=np.float64)
    if ids.ndim != 1 or (ids.size and not np.issubdtype(ids.dtype, np.integer)):
        raise ValueError(f"pose_ids must be a 1-D integer array, got shape {ids.shape} dtype {ids.dtype}")
    if values.shape != ids.shape:
        raise ValueError(f"mcf has shape {values.shape}; expected {ids.shape} like pose_ids")
    if not np.all(np.isfinite(values)):
        raise ValueError("mcf contains non-finite values")
    ids = ids.astype(np.int64)
    if np.any((ids < 0) | (ids >= num_poses)):
        raise ValueError(f"pose ids must lie in [0, {num_poses - 1}], got {ids.min()} to {ids.max()}")
    counts = np.bincount(ids, minlength=num_poses)
    missing = np.flatnonzero(counts == 0)
    if missing.size and not allow_missing:
        shown = ", ".join(str(p) for p in missing[:20]) + (", ..." if missing.size > 20 else "")
        raise ValueError(f"{missing.size} of {num_poses} poses have no episodes: {shown}")
    sums = np.bincount(ids, weights=values, minlength=num_poses)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / counts, np.nan)


@dataclass(frozen=True, eq=False)
class FallComparison:
    """Policy-versus-free-fall metrics over P poses (fractions, not percent).

    Attributes:
        delta: ``(P,)`` ΔM per pose, ``(free - policy) / free``.
        success: ``(P,)`` bool, policy mean Mcf strictly lower than free fall's.
        TdM: mean ΔM over poses (TΔM).
        TS: share of successful poses.
        s_mean, s_std: mean and population std (ddof=0) of ΔM over successes (NaN if none).
        f_mean, f_std: the same over failures (NaN if none).
        count_success, count_fail: number of successful / failed poses.
        TdM_ci, TS_ci: ``(low, high)`` percentile-bootstrap confidence intervals (NaN if
            ``bootstrap == 0``).
        mcf_ratio, mcf_ratio_ci: mean policy Mcf over mean free-fall Mcf (over poses; < 1 = less
            force) and its interval.
        median_dM, median_dM_ci: median of ``delta`` over poses and its interval.
        bootstrap: number of bootstrap resamples.
        confidence: confidence level of the intervals.
        seed: seed of the bootstrap's ``np.random.default_rng``.
    """

    delta: np.ndarray
    success: np.ndarray
    TdM: float
    TS: float
    s_mean: float
    s_std: float
    f_mean: float
    f_std: float
    count_success: int
    count_fail: int
    TdM_ci: tuple[float, float]
    TS_ci: tuple[float, float]
    mcf_ratio: float
    mcf_ratio_ci: tuple[float, float]
    median_dM: float
    median_dM_ci: tuple[float, float]
    bootstrap: int
    confidence: float
    seed: int

    @property
    def num_poses(self) -> int:
        """Number of compared poses P."""
        return int(self.delta.size)

    def summary(self) -> dict[str, float | int]:
        """Scalar metrics keyed by the CSV column names (fractions; NaN for empty sets)."""
        return {
            "num_poses": self.num_poses,
            "TdM": self.TdM,
            "TdM_ci_low": self.TdM_ci[0],
            "TdM_ci_high": self.TdM_ci[1],
            "TS": self.TS,
            "TS_ci_low": self.TS_ci[0],
            "TS_ci_high": self.TS_ci[1],
            "s_mean": self.s_mean,
            "s_std": self.s_std,
            "f_mean": self.f_mean,
            "f_std": self.f_std,
            "count_success": self.count_success,
            "count_fail": self.count_fail,
            "mcf_ratio": self.mcf_ratio,
            "mcf_ratio_ci_low": self.mcf_ratio_ci[0],
            "mcf_ratio_ci_high": self.mcf_ratio_ci[1],
            "median_dM": self.median_dM,
            "median_dM_ci_low": self.median_dM_ci[0],
            "median_dM_ci_high": self.median_dM_ci[1],
            "bootstrap": self.bootstrap,
            "confidence": self.confidence,
            "seed": self.seed,
        }


def bootstrap_resamples(size: int, bootstrap: int, seed: int) -> np.ndarray:
    """``(bootstrap, size)`` pose indices drawn with replacement from ``np.random.default_rng(seed)``:
    the resamples behind every interval of :func:`compare_to_free_fall`."""
    return np.random.default_rng(seed).integers(0, size, size=(int(bootstrap), size))


def interval_percentiles(confidence: float) -> list[float]:
    """The two percentiles [%] of a central ``confidence`` interval, e.g. [2.5, 97.5] for 0.95."""
    tail = 100.0 * (1.0 - confidence) / 2.0
    return [tail, 100.0 - tail]


def _mean_std(values: np.ndarray) -> tuple[float, float]:
    if values.size == 0:
        return math.nan, math.nan
    return float(np.mean(values)), float(np.std(values))


def compare_to_free_fall(
    mcf_free_pose: np.ndarray,
    mcf_policy_pose: np.ndarray,
    bootstrap: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> FallComparison:
    """Compare per-pose mean Mcf of a policy with free fall (paper eq. 6, TΔM, TS, sΔM, fΔM).

    Args:
        mcf_free_pose: ``(P,)`` free-fall mean Mcf per pose (N), all positive.
        mcf_policy_pose: ``(P,)`` policy mean Mcf per pose (N), same pose order.
        bootstrap: number of bootstrap resamples of the P poses (with replacement); 0 disables
            the confidence intervals (NaN).
        seed: seed of ``np.random.default_rng`` for the resampling; the same seed gives the
            same intervals.
        confidence: confidence level of the percentile intervals.

    Returns:
        A :class:`FallComparison` (fractions).

    Raises:
        ValueError: shapes differ or are not 1-D and non-empty, non-finite values, a
            non-positive free-fall Mcf (ΔM undefined), or invalid bootstrap settings.
    """
    free = np.asarray(mcf_free_pose, dtype=np.float64)
    policy = np.asarray(mcf_policy_pose, dtype=np.float64)
    if free.ndim != 1 or free.size == 0 or policy.shape != free.shape:
        raise ValueError(
            f"expected two non-empty 1-D arrays of equal length, got shapes {free.shape} and {policy.shape}"
        )
    if not (np.all(np.isfinite(free)) and np.all(np.isfinite(policy))):
        raise ValueError("Mcf values must be finite (a NaN may mean a pose without episodes)")
    non_positive = np.flatnonzero(free <= 0.0)
    if non_positive.size:
        raise ValueError(
            f"free-fall Mcf must be positive to compute ΔM; poses {non_positive[:20].tolist()} have "
            f"{free[non_positive[:20]].tolist()} N"
        )
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, (int, np.integer)) or bootstrap < 0:
        raise ValueError(f"bootstrap must be a non-negative integer, got {bootstrap!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")

    delta = (free - policy) / free
    success = policy < free
    s_mean, s_std = _mean_std(delta[success])
    f_mean, f_std = _mean_std(delta[~success])
    if bootstrap:
        resample = bootstrap_resamples(delta.size, bootstrap, seed)
        percentiles = interval_percentiles(confidence)
        tdm_ci = np.percentile(delta[resample].mean(axis=1), percentiles)
        ts_ci = np.percentile(success[resample].mean(axis=1), percentiles)
        ratio_ci = np.percentile(policy[resample].mean(axis=1) / free[resample].mean(axis=1), percentiles)
        median_ci = np.percentile(np.median(delta[resample], axis=1), percentiles)
    else:
        tdm_ci = ts_ci = ratio_ci = median_ci = np.array([math.nan, math.nan])
    return FallComparison(
        delta=delta,
        success=success,
        TdM=float(delta.mean()),
        TS=float(success.mean()),
        s_mean=s_mean,
        s_std=s_std,
        f_mean=f_mean,
        f_std=f_std,
        count_success=int(success.sum()),
        count_fail=int((~success).sum()),
        TdM_ci=(float(tdm_ci[0]), float(tdm_ci[1])),
        TS_ci=(float(ts_ci[0]), float(ts_ci[1])),
        mcf_ratio=float(policy.mean() / free.mean()),
        mcf_ratio_ci=(float(ratio_ci[0]), float(ratio_ci[1])),
        median_dM=float(np.median(delta)),
        median_dM_ci=(float(median_ci[0]), float(median_ci[1])),
        bootstrap=int(bootstrap),
        confidence=float(confidence),
        seed=int(seed),
    )


# ---------------------------------------------------------------------------- tables


def _first_column(kind: str) -> str:
    if kind not in TABLE_KINDS:
        raise ValueError(f"unknown table kind {kind!r}; accepted kinds are {list(TABLE_KINDS)}")
    return TABLE_KINDS[kind]


def _fraction_pm(mean: float, std: float) -> str:
    """``0.34 ± 0.1804`` like the paper; ``n/a`` for an empty set."""
    return "n/a" if math.isnan(mean) else f"{mean:.2f} ± {std:.4f}"


def _percent_interval(interval: tuple[float, float], signed: bool) -> str:
    if math.isnan(interval[0]):
        return "n/a"
    sign = "+" if signed else ""
    return f"[{100.0 * interval[0]:{sign}.2f}, {100.0 * interval[1]:{sign}.2f}]"


def format_table(rows: Mapping[str, FallComparison], kind: str = "iv") -> str:
    """Markdown table in the layout of the paper's Table IV (``kind="iv"``) or III (``kind="iii"``).

    Columns: name (method or cluster size) | TΔM (%) | TS (%) | Success (sΔM ± Std) |
    Failure (fΔM ± Std), then ours: the 95% bootstrap intervals of TΔM and TS (%), the
    success/failure pose counts, the ratio of mean Mcf with its interval and the median ΔM (%)
    with its interval. TΔM and TS are in percent; sΔM and fΔM are fractions of the
    free-fall Mcf with the population standard deviation, as in Table IV. A caption line above
    the table states these units.
    """
    first = _first_column(kind)
    if not rows:
        raise ValueError("no rows to format")
    levels = sorted({round(100 * r.confidence, 6) for r in rows.values()})
    resamples = sorted({r.bootstrap for r in rows.values()})
    level = "/".join(f"{c:g}" for c in levels)
    caption = (
        "TΔM and TS in percent; sΔM and fΔM as fractions of the free-fall Mcf (mean ± population std, "
        "ddof=0, over successful / failed poses; n/a = no such pose). "
        f"{level}% CIs: percentile bootstrap over poses ({'/'.join(map(str, resamples))} resamples); "
        "the CI, count, Mcf-ratio (mean policy Mcf / mean free-fall Mcf) and median-ΔM columns are "
        "not in the paper."
    )
    header = [
        first,
        "TΔM (%)",
        "TS (%)",
        "Success (sΔM ± Std)",
        "Failure (fΔM ± Std)",
        f"TΔM {level}% CI (%)",
        f"TS {level}% CI (%)",
        "Successes / Failures",
        f"Mcf ratio [{level}% CI]",
        f"median ΔM (%) [{level}% CI]",
    ]
    lines = [caption, "", "| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for name, r in rows.items():
        cells = [
            name,
            f"{100.0 * r.TdM:+.2f}",
            f"{100.0 * r.TS:.2f}",
            _fraction_pm(r.s_mean, r.s_std),
            _fraction_pm(r.f_mean, r.f_std),
            _percent_interval(r.TdM_ci, signed=True),
            _percent_interval(r.TS_ci, signed=False),
            f"{r.count_success} / {r.count_fail}",
            _ratio_interval(r.mcf_ratio, r.mcf_ratio_ci),
            f"{100.0 * r.median_dM:+.2f} {_percent_interval(r.median_dM_ci, signed=True)}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _ratio_interval(value: float, interval: tuple[float, float]) -> str:
    """``0.79 [0.70, 0.85]``; without an interval ``0.79 n/a``."""
    ci = "n/a" if math.isnan(interval[0]) else f"[{interval[0]:.2f}, {interval[1]:.2f}]"
    return f"{value:.2f} {ci}"


def _json_number(value: float | int) -> float | int | None:
    return None if isinstance(value, float) and math.isnan(value) else value


def write_tables(
    rows: Mapping[str, FallComparison], stem_path: str | os.PathLike[str], kind: str = "iv", note: str = ""
) -> dict[str, Path]:
    """Write the table as ``<stem>.md``, ``<stem>.csv`` and ``<stem>.json``, each atomically.

    * ``.md``: :func:`format_table`, then ``note`` (if any) as a paragraph below it.
    * ``.csv``: one row per entry, first column ``method`` (``cluster_size`` for kind ``"iii"``),
      then ``num_poses, TdM, TdM_ci_low, TdM_ci_high, TS, TS_ci_low, TS_ci_high, s_mean, s_std,
      f_mean, f_std, count_success, count_fail, mcf_ratio, mcf_ratio_ci_low, mcf_ratio_ci_high,
      median_dM, median_dM_ci_low, median_dM_ci_high, bootstrap, confidence, seed``; all metrics as
      fractions with full precision, ``nan`` for empty sets.
    * ``.json``: ``{"kind", "units", "rows": {name: {the CSV fields, "delta": [P floats],
      "success": [P bools]}}}``, NaN written as ``null``.

    Returns:
        ``{"md": path, "csv": path, "json": path}``.
    """
    markdown = format_table(rows, kind)
    if note:
        markdown = markdown.rstrip("\n") + "\n\n" + note.rstrip("\n") + "\n"
    key = _first_column(kind).lower().replace(" ", "_")
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([key, *_CSV_FIELDS])
    for name, r in rows.items():
        writer.writerow([name, *(repr(v) for v in r.summary().values())])
    document: dict[str, Any] = {
        "kind": kind,
        "units": {
            "TdM": "fraction (table: percent)",
            "TS": "fraction (table: percent)",
            "s_mean/s_std/f_mean/f_std": "fraction of free-fall Mcf; std with ddof=0",
            "delta": "fraction of free-fall Mcf, per pose",
        },
        "rows": {
            name: {
                **{k: _json_number(v) for k, v in r.summary().items()},
                "delta": r.delta.tolist(),
                "success": r.success.tolist(),
            }
            for name, r in rows.items()
        },
    }
    stem = os.fspath(stem_path)
    return {
        "md": atomic_write_text(stem + ".md", markdown),
        "csv": atomic_write_text(stem + ".csv", buffer.getvalue()),
        "json": atomic_write_text(stem + ".json", json.dumps(document, indent=1, allow_nan=False) + "\n"),
    }
