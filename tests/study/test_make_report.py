"""warpfall.study.report.build (scripts/make_report.py): the report, its means and its figures."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from warpfall import paths
from warpfall.study.clustering import load_clustering
from warpfall.study.evaluation.tables import pct
from warpfall.study.report import build as report
from warpfall.study.report import clusters as report_clusters
from warpfall.study.report import learning as report_learning


@pytest.fixture(scope="module")
def make_report():
    return report


def test_trailing_means_by_hand():
    # n = 3: from iteration 0 + 2 on, the mean of the present values among i-2..i (4 is missing)
    curve = {0: 1.0, 1: 2.0, 2: 3.0, 3: 4.0, 5: 6.0}
    assert report_learning.trailing_means(curve, n=3) == {2: 2.0, 3: 3.0, 5: 5.0}
    # a run that starts later (a resumed one) counts its window from its own first iteration
    assert report_learning.trailing_means({10: 1.0, 11: 3.0}, n=2) == {11: 2.0}
    assert report_learning.trailing_means({10: 1.0}, n=2) == {}


def test_percent_cells_by_hand():
    """A fraction in percent, and "n/a" where a group has no such pose (Table III's groups at
    s = 0.25 have no failed pose: their fΔM is None in table_iii.json)."""
    assert pct(0.70237) == "+70.24"
    assert pct(0.9968, ".1f") == "99.7"
    assert pct(None) == "n/a"
    assert pct(float("nan")) == "n/a"


def test_committed_report_is_what_the_script_makes_of_the_committed_results(make_report, tmp_path):
    """results/REPORT.md is regenerated, not edited: the script on the committed runs, results and
    policies (README: `python scripts/make_report.py --runs results/training_runs ...`) writes it
    again byte for byte."""
    root = paths.ROOT
    res = tmp_path / "results"  # the same folder name: the report names its files under it
    shutil.copytree(root / "results", res, ignore=shutil.ignore_patterns("videos"))
    (res / "REPORT.md").unlink()
    make_report.main(
        ["--runs", str(res / "training_runs"), "--results", str(res), "--policies", str(root / "policies")]
    )
    assert (res / "REPORT.md").read_text() == (root / "results" / "REPORT.md").read_text()


def test_curriculum_switches_by_hand(make_report, tmp_path):
    """A switch logged after iteration i is drawn at i + 1, where the next scenario's first
    iteration is; the start (iteration -1, scenario 1) is no switch."""
    transitions = [{"iteration": -1, "scenario": 1}] + [
        {"iteration": i, "scenario": k, "reason": "r_eb below threshold"}
        for i, k in ((25, 2), (50, 3), (54, 4))
    ]
    (tmp_path / "curriculum.json").write_text(json.dumps({"threshold": 3e6, "transitions": transitions}))
    assert make_report.curriculum_switches(tmp_path) == [(26, 2), (51, 3), (55, 4)]


def test_curves_figure_has_a_panel_per_group_and_labelled_switches(make_report):
    """One column (Mcf above, return below) per method group of the committed runs, each with its
    own x range, and the curriculum's scenario switches as vertical lines named by scenario."""
    runs = paths.RESULTS / "training_runs"
    groups = make_report.curve_groups(runs)
    assert [len(g) for _, g in groups] == [12, 2, 1, 2, 2]  # members, baselines, curriculum, III, §IV-D
    fig = make_report.curves_figure(runs)
    assert len(fig.axes) == 2 * len(groups)
    top, bottom = fig.axes[: len(groups)], fig.axes[len(groups) :]
    assert [a.get_title() for a in top] == [t for t, _ in groups]
    for col, (_, group) in enumerate(groups):
        last = max(make_report.scalars(run, "Episode/mcf")[0].max() for run, *_ in group)
        for ax in (top[col], bottom[col]):
            lo, hi = ax.get_xlim()
            assert lo < 0 < last < hi < 1.1 * last + 1, (col, ax.get_xlim())
    assert top[0].get_xlim()[1] < 83 and top[4].get_xlim()[1] > 124  # 75 against 125 iterations
    member_lines = [line for line in top[0].get_lines() if line.get_gid() != "trend"]
    assert len({tuple(line.get_color()) for line in member_lines}) == 12
    trends = [len([line for line in ax.get_lines() if line.get_gid() == "trend"]) for ax in fig.axes]
    assert trends == [len(g) for _, g in groups] + [0] * len(groups)  # the Mcf row: one per run
    curriculum = [t for t, _ in groups].index("curriculum (scenario switches dotted)")
    for col, ax in enumerate(fig.axes):
        switches = [line for line in ax.get_lines() if line.get_gid() == make_report.SWITCH_GID]
        if col % len(groups) != curriculum:
            assert not switches
            continue
        # the committed curriculum.json: scenario 2 after iteration 53, 3 after 151, 4 after 162
        assert [tuple(line.get_xdata()) for line in switches] == [(54, 54), (152, 152), (163, 163)]
        labels = {t.get_text().strip(): t.get_position() for t in ax.texts}
        # 1299 iterations: a label within 4 % (51.96) of the last at its height goes one lower;
        # 54 - 0 and 152 - 54 are more, 163 - 152 is not
        assert labels == {
            "scenario 1": (0, 0.98),
            "scenario 2": (54, 0.98),
            "scenario 3": (152, 0.98),
            "scenario 4": (163, 0.68),
        }


def test_cluster_section_by_hand(tmp_path):
    """Table IV by cluster on the committed k = 12 clustering and a hand-made per-pose CSV: free fall
    2000 N everywhere; the multi-policy ΔM 0.5 (Mcf 1000 N); the single policy ΔM 0.6 (800 N), but
    0.4 (1200 N) on cluster 1's poses. So the single policy is ahead on 625 - |cluster 1| poses and in
    11 of the 12 cluster means."""
    labels = load_clustering(paths.RESULTS / "clusters.json").chosen("medium").labels
    multi, single = "Multi-policy with clustering", "Single"
    rows = [f"pose_id,mcf_free_fall,delta[{multi}],mcf[{multi}],delta[{single}],mcf[{single}]"]
    for pose, c in enumerate(labels):
        d, mcf = (0.4, 1200.0) if c == 1 else (0.6, 800.0)
        rows.append(f"{pose},2000.0,0.5,1000.0,{d},{mcf}")
    (tmp_path / "table_iv_per_pose.csv").write_text("\n".join(rows) + "\n")
    shutil.copy(paths.RESULTS / "clusters.json", tmp_path / "clusters.json")
    lines = report_clusters.cluster_section(tmp_path, [multi, single, "not evaluated"])
    assert lines[1] == "## Table IV by cluster (k = 12, the multi-policy's clustering)"
    assert f"| 1 | {(labels == 1).sum()} | 2.00 | +50.0 / 1.00 | +40.0 / 1.20 |" in lines
    assert f"| 0 | {(labels == 0).sum()} | 2.00 | +50.0 / 1.00 | +60.0 / 0.80 |" in lines
    assert lines[-1] == (
        f"- Single: ΔM above the multi-policy's on {625 - (labels == 1).sum()} of 625 poses; its cluster "
        "mean above the multi-policy's in 11 of 12 clusters."
    )
    assert report_clusters.cluster_section(tmp_path / "none", [multi]) == []


def test_overload_section_shows_both_tables_or_says_it_is_missing(tmp_path):
    import numpy as np

    from warpfall.study.evaluation.overload import summarize_overload, write_overload_tables
    from warpfall.study.report.overload import overload_section

    assert overload_section(tmp_path)[-1].startswith("Not evaluated yet")
    peak = np.zeros((2, 20))
    peak[:, 6] = [3.0, 18.0]  # r_wrist_3: 0.5x and 3x of its 6 N m
    ep = {"joint_peak": peak, "pose_id": np.array([0, 1]), "fault": np.zeros(2, bool)}
    write_overload_tables({"Free fall": summarize_overload(ep, bootstrap=20)}, tmp_path / "table_iv_overload")
    (tmp_path / "old").mkdir()
    write_overload_tables(
        {"Old": summarize_overload(ep, bootstrap=20)}, tmp_path / "old" / "table_iv_overload"
    )
    text = "\n".join(overload_section(tmp_path, tmp_path / "old" / "table_iv_overload.json"))
    assert (
        "| Free fall | 0.00, 0.0 [0.0, 0.0] | 0.00, 0.0 [0.0, 0.0] | 1.75, 50.0 [" in text
    )  # median (0.5+3)/2
    assert "| Old |" in text and "earlier policies" in text
    assert f"(`{tmp_path.name}/old/table_iv_overload.json`)" in text  # not the absolute path


def test_catch_change_compares_the_wrist_and_the_landing_of_passes_in_both():
    import numpy as np

    from warpfall.study.evaluation.overload import summarize_overload
    from warpfall.study.report.overload import catch_change_lines

    names = ("torso", "r_hand", "r_forearm")
    peak = np.zeros((4, 20))
    peak[:, 6] = [3.0, 18.0, 18.0, 18.0]  # r_wrist_3: one episode of 4 under 2x its 6 N m
    ep = {"joint_peak": peak, "pose_id": np.arange(4), "fault": np.zeros(4, bool)}
    before = {
        "multi": summarize_overload({**ep, "impact_body": np.array([1, 1, 1, 2])}, 10, body_names=names),
        "only before": summarize_overload({**ep, "impact_body": np.zeros(4)}, 10, body_names=names),
    }
    calm = {**ep, "joint_peak": np.zeros((4, 20)), "impact_body": np.array([2, 2, 0, 1])}
    now = {"multi": summarize_overload(calm, 10, body_names=names)}
    lines = catch_change_lines(now, before)
    assert lines[-1] == "| multi | 75.0 % | 0.0 % | hand 75 % | forearm 50 % |"
    assert not any("only before" in line for line in lines)
    assert catch_change_lines({}, before) == []


def test_wrist_by_cluster_by_hand(tmp_path, capsys):
    """With the per-pose CSV's wrist columns the section ends with their means by cluster: free fall
    0.25 everywhere, the multi-policy 1.0 on cluster 1's poses and 0 elsewhere; a pose without an
    episode (NaN) is left out of its cluster's mean. The module's CLI prints the same lines."""
    labels = load_clustering(paths.RESULTS / "clusters.json").chosen("medium").labels
    multi = "Multi-policy with clustering"
    head = f"pose_id,mcf_free_fall,delta[{multi}],mcf[{multi}],wrist_over_2x_free_fall,wrist_over_2x[{multi}]"
    rows = [head]
    for pose, c in enumerate(labels):
        w = "nan" if pose == int(np.flatnonzero(labels == 0)[0]) else ("1.0" if c == 1 else "0.0")
        rows.append(f"{pose},2000.0,0.5,1000.0,0.25,{w}")
    (tmp_path / "table_iv_per_pose.csv").write_text("\n".join(rows) + "\n")
    lines = report_clusters.cluster_section(tmp_path, [multi], paths.RESULTS / "clusters.json")
    assert "| cluster | poses | free fall | Multi-policy with clustering |" in lines
    assert f"| 1 | {(labels == 1).sum()} | 25.0 | 100.0 |" in lines
    assert f"| 0 | {(labels == 0).sum()} | 25.0 | 0.0 |" in lines
    assert report_clusters.main([str(tmp_path), "--clustering", str(paths.RESULTS / "clusters.json")]) == 0
    assert capsys.readouterr().out.splitlines() == lines
    assert report_clusters.main([str(tmp_path / "none")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_the_cluster_cli_takes_the_methods_an_evaluation_named(tmp_path, capsys):
    """An evaluation of ``--method NAME=PATH`` names its own methods (with commas, quoted in the
    CSV): the CLI's columns are those, in the CSV's order."""
    labels = load_clustering(paths.RESULTS / "clusters.json").chosen("medium").labels
    names = ["Multi-policy, members at 150 iterations", "Mine"]
    head = "pose_id,mcf_free_fall," + ",".join(f'"delta[{n}]","mcf[{n}]"' for n in names)
    rows = [head, *(f"{pose},2000.0,0.5,1000.0,0.25,1500.0" for pose in range(len(labels)))]
    (tmp_path / "table_iv_per_pose.csv").write_text("\n".join(rows) + "\n")
    assert report_clusters.csv_methods(tmp_path / "table_iv_per_pose.csv") == names
    assert report_clusters.main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert f"| free fall Mcf [kN] | {names[0]} | Mine |" in out
    assert f"| 0 | {(labels == 0).sum()} | 2.00 | +50.0 / 1.00 | +25.0 / 1.50 |" in out
