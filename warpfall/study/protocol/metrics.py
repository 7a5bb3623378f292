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

The math only: :mod:`warpfall.study.evaluation.tables` writes the comparisons as the paper's tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FallComparison", "compare_to_free_fall", "pose_mean_mcf"]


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


class PoseBootstrap:
    """Intervals of an episode mean over poses resampled with replacement, every episode of a drawn
    pose counted (:func:`bootstrap_resamples` of the distinct poses of ``pose_of``): the weights are
    drawn once, so that several quantities of the same episodes share the resamples."""

    def __init__(self, pose_of: np.ndarray, bootstrap: int, seed: int, confidence: float = 0.95) -> None:
        uniq, self._inverse = np.unique(np.asarray(pose_of), return_inverse=True)
        self._poses = len(uniq)
        draws = bootstrap_resamples(self._poses, bootstrap, seed)
        self._weights = np.stack([np.bincount(d, minlength=self._poses) for d in draws])  # (bootstrap, poses)
        self._counts = self._weights @ np.bincount(self._inverse, minlength=self._poses)
        self._percentiles = interval_percentiles(confidence)

    def interval(self, values: np.ndarray) -> list[float]:
        """The central interval of the mean of ``values`` ``(episodes,)`` over the resamples."""
        sums = np.bincount(self._inverse, weights=np.asarray(values, np.float64), minlength=self._poses)
        means = (self._weights @ sums) / self._counts
        return [float(v) for v in np.percentile(means, self._percentiles)]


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
