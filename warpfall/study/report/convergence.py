"""Has a training converged? The trend of its training Mcf over the last iterations, and the
robust columns (ratio of mean Mcf, median ΔM) of the report's tables.

The trend is the least-squares slope of ``Episode/mcf`` (the mean Mcf of the episodes that ended in
an iteration) against the iteration, over the last :data:`TREND_ITERATIONS` logged iterations, with
a 95 % t-interval. Successive iterations share a policy that changes slowly, so their residuals are
correlated and the interval is too narrow: read "flat" (the interval holds 0) as "no trend this
test can see", not as proof of convergence.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TREND_ITERATIONS = 50
MCF_TAG = "Episode/mcf"


@dataclass(frozen=True)
class Trend:
    """Slope [N / iteration] of the last ``n`` points with its interval, and their mean [N]."""

    slope: float
    low: float
    high: float
    mean: float
    n: int
    first: int
    last: int

    @property
    def verdict(self) -> str:
        if self.low > 0:
            return "rising"
        return "falling" if self.high < 0 else "flat"


def trend(x: np.ndarray, y: np.ndarray, n: int = TREND_ITERATIONS, confidence: float = 0.95) -> Trend | None:
    """The OLS slope of ``y`` on ``x`` over the last ``n`` points and its t-interval (``n - 2``
    degrees of freedom); None with fewer than 3 points."""
    from scipy import stats

    x, y = np.asarray(x, np.float64)[-n:], np.asarray(y, np.float64)[-n:]
    if len(x) < 3:
        return None
    dx = x - x.mean()
    sxx = float(dx @ dx)
    slope = float(dx @ (y - y.mean())) / sxx
    resid = y - y.mean() - slope * dx
    se = math.sqrt(float(resid @ resid) / (len(x) - 2) / sxx)
    half = float(stats.t.ppf(0.5 + confidence / 2, len(x) - 2)) * se
    return Trend(slope, slope - half, slope + half, float(y.mean()), len(x), int(x[0]), int(x[-1]))


def draw_trend(ax, x: np.ndarray, y: np.ndarray) -> None:
    """The fitted trend line over the last :data:`TREND_ITERATIONS` points (black, dashed)."""
    t = trend(x, y)
    if t is None:
        return
    xs = np.array([t.first, t.last], np.float64)
    centre = float(np.mean(np.asarray(x, np.float64)[-t.n :]))
    ax.plot(xs, t.mean + t.slope * (xs - centre), color="k", ls="--", lw=1.0, gid="trend")


def convergence_section(runs: list[tuple[str, Path]], scalars) -> list[str]:
    """The report's table of each run's last-50-iteration trend (``scalars(run, tag) -> (x, y)``)."""
    rows = []
    for label, run in runs:
        x, y = scalars(run, MCF_TAG)
        t = trend(x, y)
        if t is None:
            continue
        rows.append(
            f"| {label} | {int(x[-1]) + 1} | {t.first}..{t.last} | {t.mean / 1e3:.3f} | "
            f"{t.slope:+.2f} [{t.low:+.2f}, {t.high:+.2f}] | {100 * t.slope * t.n / t.mean:+.1f} | "
            f"{t.verdict} |"
        )
    if not rows:
        return []
    return [
        "",
        "## Convergence: the training Mcf of the last 50 iterations",
        "",
        "Least-squares slope of the training Mcf (mean Mcf of the episodes that ended in an iteration) "
        "over each run's last 50 logged iterations, 95 % t-interval; dashed black in the training "
        "curves. Successive iterations are correlated, so the interval is too narrow: *flat* means "
        "no trend this test can see (warpfall/study/report/convergence.py).",
        "",
        "| run | iterations | window | mean Mcf [kN] | slope [N / iteration] [95% CI] | "
        "change over the window (% of the mean) | trend |",
        "|---|---:|---|---:|---|---:|---|",
        *rows,
    ]


# ---------------------------------------------------------------------------- robust table columns


def robust_columns(table_json: Path, name: str, per_pose_csv: Path | None = None) -> tuple[str, str]:
    """``(Mcf ratio [95% CI], median ΔM % [95% CI])`` of row ``name`` of an evaluation table: its
    stored fields, else recomputed from the per-pose CSV beside it (same bootstrap settings), else
    the median alone from the row's ΔM per pose (``n/a`` for what cannot be had)."""
    from warpfall.study.protocol.metrics import (
        bootstrap_resamples,
        compare_to_free_fall,
        interval_percentiles,
    )

    row = json.loads(Path(table_json).read_text())["rows"][name]
    if row.get("mcf_ratio") is None and per_pose_csv is not None and Path(per_pose_csv).is_file():
        with Path(per_pose_csv).open() as f:
            records = list(csv.DictReader(f))
        if records and f"mcf[{name}]" in records[0]:
            free = np.array([float(r["mcf_free_fall"]) for r in records])
            policy = np.array([float(r[f"mcf[{name}]"]) for r in records])
            boot = 2000 if row.get("bootstrap") is None else int(row["bootstrap"])
            row = {
                **row,
                **compare_to_free_fall(free, policy, bootstrap=boot, seed=int(row.get("seed", 0))).summary(),
            }
    if row.get("median_dM") is None and row.get("delta"):
        delta = np.asarray(row["delta"], np.float64)
        boot = 2000 if row.get("bootstrap") is None else int(row["bootstrap"])
        lo = hi = math.nan
        if boot:
            resample = bootstrap_resamples(delta.size, boot, int(row.get("seed", 0)))
            medians = np.median(delta[resample], axis=1)
            lo, hi = (float(v) for v in np.percentile(medians, interval_percentiles(0.95)))
        row = {**row, "median_dM": float(np.median(delta)), "median_dM_ci_low": lo, "median_dM_ci_high": hi}
    ratio = _with_interval(row, "mcf_ratio", 1.0, ".3f")
    return ratio, _with_interval(row, "median_dM", 100.0, "+.2f")


def _with_interval(row: dict, key: str, scale: float, spec: str) -> str:
    """``value [low, high]`` of ``row[key]`` and its ``_ci_low`` / ``_ci_high``; ``n/a`` without it."""
    if row.get(key) is None:
        return "n/a"
    value = format(scale * row[key], spec)
    lo, hi = row.get(f"{key}_ci_low"), row.get(f"{key}_ci_high")
    if lo is None or hi is None or math.isnan(lo):
        return value
    return f"{value} [{format(scale * lo, spec)}, {format(scale * hi, spec)}]"
