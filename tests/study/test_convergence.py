"""warpfall.study.report.convergence: the last-iterations trend and the report's robust columns, by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from warpfall.study.report.convergence import robust_columns, trend


def test_trend_slope_and_interval_by_hand():
    """y = x + e over x = 0..4 with e = 1, -1, 0, -1, 1: e is orthogonal to x - 2, so the slope is
    exactly 1; the residuals are e (sum 4), s^2 = 4 / 3, se = sqrt(4 / 3 / 10) and the 95 % interval
    is 1 ± t(0.975, 3) se = 1 ± 3.18245 x 0.365148."""
    x = np.arange(5.0)
    t = trend(x, x + np.array([1.0, -1.0, 0.0, -1.0, 1.0]), n=5)
    half = 3.182446305284263 * np.sqrt(4 / 3 / 10)
    assert t.slope == pytest.approx(1.0)
    assert (t.low, t.high) == pytest.approx((1 - half, 1 + half))
    assert (t.mean, t.n, t.first, t.last) == (pytest.approx(2.0), 5, 0, 4)
    assert t.verdict == "flat"  # 1 - 1.162 < 0
    # only the last n points count: a long flat head changes nothing
    long_x = np.arange(100.0)
    long_y = np.concatenate([np.full(95, 7.0), np.arange(95.0, 100.0) - 95 + np.array([1, -1, 0, -1, 1])])
    assert trend(long_x, long_y, n=5).slope == pytest.approx(1.0)
    falling = trend(x, -3.0 * x + np.array([0.1, -0.1, 0.0, -0.1, 0.1]), n=5)
    assert falling.slope == pytest.approx(-3.0) and falling.verdict == "falling"
    assert trend(x[:2], x[:2]) is None


def test_robust_columns_from_the_per_pose_csv_and_from_delta_alone(tmp_path):
    """Two poses: free fall 1000 and 3000 N, the policy 1500 and 1500 N: the mean Mcf falls from
    2000 to 1500 N (ratio 0.75) while ΔM = -0.5 and +0.5 (TΔM 0, median 0)."""
    table = tmp_path / "table_iv.json"
    row = {"delta": [-0.5, 0.5], "bootstrap": 0, "seed": 0}
    table.write_text(json.dumps({"rows": {"A": row}}))
    csv = tmp_path / "table_iv_per_pose.csv"
    csv.write_text("pose_id,mcf_free_fall,mcf[A]\n0,1000.0,1500.0\n1,3000.0,1500.0\n")
    assert robust_columns(table, "A", csv) == ("0.750", "+0.00")  # no interval without resamples
    # 2000 resamples of the 2 poses: both the first (1500 / 1000), both the second (1500 / 3000) or
    # one of each (0.75), a quarter, a quarter and a half of them: the 95 % interval is [0.5, 1.5]
    row["bootstrap"] = 2000
    table.write_text(json.dumps({"rows": {"A": row}}))
    assert robust_columns(table, "A", csv) == ("0.750 [0.500, 1.500]", "+0.00 [-50.00, +50.00]")
    # without the CSV: the median from the row's ΔM, with its interval, and no ratio
    assert robust_columns(table, "A", tmp_path / "missing.csv") == ("n/a", "+0.00 [-50.00, +50.00]")
    # a table written by today's evaluate.py carries the fields itself
    row.update(mcf_ratio=0.5, mcf_ratio_ci_low=0.4, mcf_ratio_ci_high=0.6, median_dM=0.1)
    row.update(median_dM_ci_low=0.05, median_dM_ci_high=0.2)
    table.write_text(json.dumps({"rows": {"A": row}}))
    assert robust_columns(table, "A", csv) == ("0.500 [0.400, 0.600]", "+10.00 [+5.00, +20.00]")
