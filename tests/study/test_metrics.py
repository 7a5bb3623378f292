import csv
import json
import math

import numpy as np
import pytest

from warpfall.study.evaluation.tables import format_table, write_tables
from warpfall.study.protocol.metrics import compare_to_free_fall, pose_mean_mcf


def test_pose_mean_mcf():
    means = pose_mean_mcf(np.array([0, 1, 0, 2, 1]), np.array([100.0, 10.0, 300.0, 5.0, 30.0]), num_poses=3)
    np.testing.assert_allclose(means, [200.0, 20.0, 5.0])


def test_pose_mean_mcf_missing_pose():
    with pytest.raises(ValueError, match="poses have no episodes: 1"):
        pose_mean_mcf(np.array([0, 2]), np.array([1.0, 2.0]), num_poses=3)
    means = pose_mean_mcf(np.array([0, 2]), np.array([1.0, 2.0]), num_poses=3, allow_missing=True)
    assert means[0] == 1.0 and math.isnan(means[1]) and means[2] == 2.0


def test_hand_worked_example():
    result = compare_to_free_fall(np.array([100.0, 200.0, 400.0]), np.array([50.0, 250.0, 400.0]))
    np.testing.assert_allclose(result.delta, [0.5, -0.25, 0.0])
    np.testing.assert_array_equal(result.success, [True, False, False])  # equal force is a failure
    assert result.TdM == pytest.approx(0.25 / 3)
    assert result.TS == pytest.approx(1 / 3)
    assert (result.s_mean, result.s_std) == (0.5, 0.0)
    assert result.f_mean == pytest.approx(-0.125)
    assert result.f_std == pytest.approx(0.125)  # population std (ddof=0)
    assert (result.count_success, result.count_fail, result.num_poses) == (1, 2, 3)


def test_ratio_of_means_and_median_are_not_dominated_by_a_soft_fall():
    """Three hard falls of 3 kN the policy brings to 2 kN, and one soft free fall of 0.5 kN it
    turns into 1.5 kN: ΔM = 1/3, 1/3, 1/3 and -2, so TΔM = (1 - 2) / 4 = -25 %, but the mean Mcf
    falls from 9500 / 4 to 7500 / 4 N (ratio 15/19) and the median ΔM is +1/3."""
    r = compare_to_free_fall(
        [3000.0, 3000.0, 3000.0, 500.0], [2000.0, 2000.0, 2000.0, 1500.0], bootstrap=4000
    )
    assert r.TdM == pytest.approx(-0.25)
    assert r.mcf_ratio == pytest.approx(15 / 19)
    assert r.median_dM == pytest.approx(1 / 3)
    # resamples of 4 poses: a median stays 1/3 unless the soft pose is drawn twice or more
    assert r.median_dM_ci[1] == pytest.approx(1 / 3)
    assert r.mcf_ratio_ci[0] == pytest.approx(2 / 3)  # only hard poses drawn
    assert r.mcf_ratio_ci[1] <= 3.0  # at most the soft pose alone
    summary = r.summary()
    assert summary["mcf_ratio"] == r.mcf_ratio and summary["median_dM_ci_high"] == r.median_dM_ci[1]
    even = compare_to_free_fall([100.0, 100.0], [90.0, 70.0], bootstrap=0)  # median of 0.1 and 0.3
    assert even.median_dM == pytest.approx(0.2) and even.mcf_ratio == pytest.approx(0.8)
    assert all(math.isnan(v) for v in (*even.mcf_ratio_ci, *even.median_dM_ci))


def test_all_success_and_all_failure():
    good = compare_to_free_fall([100.0, 200.0], [50.0, 150.0])
    assert good.TS == 1.0 and good.count_fail == 0
    assert good.s_mean == pytest.approx(0.375) and good.s_std == pytest.approx(0.125)
    assert math.isnan(good.f_mean) and math.isnan(good.f_std)
    bad = compare_to_free_fall([100.0, 200.0], [150.0, 200.0])
    assert bad.TS == 0.0 and bad.count_success == 0
    assert math.isnan(bad.s_mean) and math.isnan(bad.s_std)
    assert bad.f_mean == pytest.approx(-0.25)


def test_bootstrap_ci_deterministic_and_contains_estimate():
    rng = np.random.default_rng(5)
    free = rng.uniform(1000.0, 3000.0, 625)
    policy = free * rng.uniform(0.5, 1.4, 625)
    a = compare_to_free_fall(free, policy, bootstrap=2000, seed=7)
    b = compare_to_free_fall(free, policy, bootstrap=2000, seed=7)
    c = compare_to_free_fall(free, policy, bootstrap=2000, seed=8)
    assert a.TdM_ci == b.TdM_ci and a.TS_ci == b.TS_ci
    assert a.TdM_ci != c.TdM_ci
    assert a.TdM_ci[0] < a.TdM < a.TdM_ci[1]
    assert a.TS_ci[0] < a.TS < a.TS_ci[1]
    # roughly the normal-theory width of a mean over 625 poses
    assert 0.5 < (a.TdM_ci[1] - a.TdM_ci[0]) / (2 * 1.96 * a.delta.std() / np.sqrt(625)) < 1.5
    off = compare_to_free_fall(free, policy, bootstrap=0)
    assert all(math.isnan(v) for v in (*off.TdM_ci, *off.TS_ci))


def test_invalid_inputs():
    with pytest.raises(ValueError, match="positive"):
        compare_to_free_fall([100.0, 0.0], [50.0, 10.0])
    with pytest.raises(ValueError, match="positive"):
        compare_to_free_fall([-1.0], [1.0])
    with pytest.raises(ValueError, match="equal length"):
        compare_to_free_fall([100.0, 200.0], [50.0])
    with pytest.raises(ValueError, match="finite"):
        compare_to_free_fall([100.0, 200.0], [50.0, math.nan])


@pytest.fixture
def rows():
    return {
        "Multi-policy with clustering": compare_to_free_fall([100.0, 200.0, 400.0], [50.0, 250.0, 400.0]),
        "All better": compare_to_free_fall([100.0, 200.0], [50.0, 150.0], bootstrap=0),
    }


def test_format_table(rows):
    table = format_table(rows)
    lines = table.splitlines()
    assert "TΔM and TS in percent" in lines[0]
    assert lines[2].startswith("| Method | TΔM (%) | TS (%) | Success (sΔM ± Std) | Failure (fΔM ± Std) |")
    first = lines[4]
    assert "| Multi-policy with clustering | +8.33 | 33.33 | 0.50 ± 0.0000 | -0.12 ± 0.1250 |" in first
    # mean Mcf 700 / 700; the extreme resamples (pose 0 or 1 drawn three times, 1/27 > 2.5 % each)
    # give the interval's ends 50 / 100 and 250 / 200, and the median's -0.25 and 0.5
    assert first.endswith("| 1 / 2 | 1.00 [0.50, 1.25] | +0.00 [-25.00, +50.00] |")
    second = lines[5]  # mean Mcf 200 / 300; median of 0.5 and 0.25
    assert (
        "| All better | +37.50 | 100.00 | 0.38 ± 0.1250 | n/a | n/a | n/a | 2 / 0 | 0.67 n/a | +37.50 n/a |"
        == second
    )
    assert format_table(rows, kind="iii").splitlines()[2].startswith("| Cluster size |")
    with pytest.raises(ValueError, match="unknown table kind"):
        format_table(rows, kind="v")


def test_write_tables(tmp_path, rows):
    paths = write_tables(rows, tmp_path / "tables" / "table_iv")
    assert {p.name for p in paths.values()} == {"table_iv.md", "table_iv.csv", "table_iv.json"}
    assert paths["md"].read_text() == format_table(rows)
    with paths["csv"].open() as handle:
        records = list(csv.DictReader(handle))
    assert [r["method"] for r in records] == list(rows)
    assert float(records[0]["TdM"]) == pytest.approx(0.25 / 3)
    assert float(records[1]["mcf_ratio"]) == pytest.approx(200 / 300)
    assert float(records[1]["median_dM"]) == pytest.approx(0.375)
    assert math.isnan(float(records[1]["f_mean"]))
    document = json.loads(paths["json"].read_text())
    row = document["rows"]["Multi-policy with clustering"]
    assert row["delta"] == [0.5, -0.25, 0.0] and row["success"] == [True, False, False]
    assert document["rows"]["All better"]["f_std"] is None
    assert not list((tmp_path / "tables").glob("*.tmp"))
