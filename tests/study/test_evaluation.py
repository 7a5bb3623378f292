"""The evaluation protocol: multi-policy routing, reproducibility, complete output sets."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch
from torch import nn

from warpfall import paths
from warpfall.io import file_sha256
from warpfall.ppo import DeterministicPolicy
from warpfall.ppo.model import EmpiricalNormalization, mlp
from warpfall.sim.config import EnvConfig
from warpfall.sim.scenarios import pose_grid
from warpfall.study.clustering import load_clustering
from warpfall.study.evaluation.outputs import (
    DELTA_SCALE_PCT,
    NOT_EVALUATED,
    delta_heatmap_figure,
    outputs_complete,
    replot_delta_heatmap,
    write_outputs,
)
from warpfall.study.evaluation.overload import group_ratios
from warpfall.study.evaluation.run import evaluate_methods, single_method
from warpfall.study.protocol.methods import MultiPolicy
from warpfall.study.protocol.metrics import compare_to_free_fall


def constant_policy(value: float, num_obs: int = 52) -> DeterministicPolicy:
    """An actor whose output is ``value`` on every action, whatever the observation."""
    actor = mlp(num_obs, (8, 4), 14, "elu")
    with torch.no_grad():
        for m in actor:
            if isinstance(m, nn.Linear):
                m.weight.zero_()
                m.bias.zero_()
        actor[-1].bias.fill_(value)
    norm = EmpiricalNormalization(num_obs)
    norm.update(torch.randn(64, num_obs) * 3.0 + 1.0)
    return DeterministicPolicy(norm, actor)


def test_routing_sends_each_world_to_its_own_member():
    members = [constant_policy(float(m)) for m in range(5)]
    net = MultiPolicy(members)
    member = np.array([3, 0, 4, 4, 1, 2, 0, 3, 3, 1, 4])
    net.route(member)
    out = net(torch.randn(len(member), 52))
    np.testing.assert_array_equal(out.numpy(), np.repeat(member[:, None], 14, axis=1).astype(np.float32))


def test_multi_policy_equals_its_members_on_real_weights():
    torch.manual_seed(0)
    members = []
    for _ in range(3):
        p = constant_policy(0.0)
        for m in p.actor:
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=0.3)
                nn.init.normal_(m.bias, std=0.1)
        members.append(p)
    net = MultiPolicy(members)
    member = np.array([2, 2, 0, 1, 0, 2, 1])
    net.route(member)
    obs = torch.randn(len(member), 52) * 2
    ref = torch.stack([members[m](obs[i : i + 1])[0] for i, m in enumerate(member)])
    torch.testing.assert_close(net(obs), ref, rtol=1e-5, atol=1e-6)


def test_small_cpu_evaluation_is_identical_across_runs(tmp_path):
    """3 poses x 2 episodes of a committed policy against free fall, twice with one seed: same tables."""
    grid = pose_grid()
    clustering = load_clustering(paths.RESULTS / "clusters.json")
    method = single_method("single", paths.POLICIES / "single.pt", "cpu", clustering)
    ids = np.array([0, 312, 624])
    outs = []
    for run in range(2):
        res = evaluate_methods(
            [method],
            grid,
            ids,
            2,
            EnvConfig(seed=3, episode_length_s=1.2),
            "cpu",
            clustering,
            64,
            progress=False,
        )
        out = tmp_path / f"run{run}"
        write_outputs(out, "table_iv", grid, res, "iv", {"seed": 3})
        assert outputs_complete(out / "table_iv.meta.json")
        outs.append(out)
        # paired seeds: both passes meet the same perturbations (same episode keys)
        np.testing.assert_array_equal(res["free_episodes"]["pose_id"], np.repeat(ids, 2))
    for name in ("table_iv.json", "table_iv.csv", "table_iv_per_pose.csv"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name
    rows = json.loads((outs[0] / "table_iv.json").read_text())["rows"]
    assert rows["single"]["num_poses"] == 3
    # the per-pose wrist columns: each pose's share of its 2 episodes with a wrist over 2x
    with (outs[0] / "table_iv_per_pose.csv").open(newline="") as f:
        per_pose = list(csv.DictReader(f))
    passes = {
        "wrist_over_2x_free_fall": res["free_episodes"],
        "wrist_over_2x[single]": res["methods"]["single"]["episodes"],
    }
    for col, ep in passes.items():
        wrist = group_ratios(ep["joint_peak"])["wrist"] > 2.0
        for r in per_pose:
            at = np.asarray(ep["pose_id"]) == int(r["pose_id"])
            assert float(r[col]) == wrist[at].mean(), (col, r["pose_id"])


def test_interrupted_output_set_is_detected(tmp_path):
    grid = pose_grid()
    clustering = load_clustering(paths.RESULTS / "clusters.json")
    method = single_method("single", paths.POLICIES / "single.pt", "cpu", clustering)
    res = evaluate_methods(
        [method],
        grid,
        np.array([5]),
        1,
        EnvConfig(episode_length_s=1.2),
        "cpu",
        clustering,
        8,
        progress=False,
    )
    write_outputs(tmp_path, "table_iv", grid, res, "iv", {})
    assert outputs_complete(tmp_path / "table_iv.meta.json")
    # the meta names the evaluated policy file and its hash (the report checks it: report_sources)
    meta = json.loads((tmp_path / "table_iv.meta.json").read_text())
    assert meta["sources"]["single"] == [str(paths.POLICIES / "single.pt")]
    assert meta["sources_sha256"]["single"] == [file_sha256(paths.POLICIES / "single.pt")]
    (tmp_path / "table_iv.csv").write_text("a newer, partial run\n")  # as if the next run died here
    assert not outputs_complete(tmp_path / "table_iv.meta.json")


def test_faulted_episode_is_left_out_of_its_pose_and_reported(tmp_path, monkeypatch):
    """The env ends a world whose state went non-finite with NaN statistics (tests/study/test_faults.py);
    the evaluation averages the pose over its other episodes and lists the faulted one."""
    import warpfall.study.evaluation.run as evaluation

    grid = pose_grid()
    clustering = load_clustering(paths.RESULTS / "clusters.json")
    method = single_method("single", paths.POLICIES / "single.pt", "cpu", clustering)
    ids = np.array([7, 400])
    cfg = EnvConfig(seed=5, episode_length_s=1.2)  # past the impacts: what is tested is the bookkeeping
    clean = evaluate_methods([method], grid, ids, 2, cfg, "cpu", clustering, 8, progress=False)
    real = evaluation.run_joint_episodes

    def lose(pose: int, episode: int | None):  # None: every episode of the pose
        def run(*args, **kwargs):
            out = real(*args, **kwargs)
            for ps, ep in zip(kwargs["passes"], out, strict=True):
                if ps.name == "single":
                    hit = (ep["pose_id"] == pose) & ((ep["episode"] == episode) | (episode is None))
                    ep["mcf"][hit] = np.nan  # as the fault kernel leaves it
                    ep["fault"] = ~np.isfinite(ep["mcf"])
            return out

        return run

    monkeypatch.setattr(evaluation, "run_joint_episodes", lose(400, 1))
    res = evaluate_methods([method], grid, ids, 2, cfg, "cpu", clustering, 8, progress=False)
    assert res["faults"] == {"free fall": [], "single": [[400, 1]]}
    ep = clean["methods"]["single"]["episodes"]
    kept = ep["mcf"][(ep["pose_id"] == 400) & (ep["episode"] == 0)][0]
    first = clean["methods"]["single"]["pose_mcf"][0]
    np.testing.assert_allclose(res["methods"]["single"]["pose_mcf"], [first, kept])
    np.testing.assert_array_equal(res["free_fall"], clean["free_fall"])
    write_outputs(tmp_path, "table_iv", grid, res, "iv", {})
    meta = json.loads((tmp_path / "table_iv.meta.json").read_text())
    assert meta["faults"]["single"] == {"count": 1, "pose_episode": [[400, 1]]}
    assert "single: 1 of 4 episodes faulted" in (tmp_path / "table_iv.md").read_text()
    assert outputs_complete(tmp_path / "table_iv.meta.json")

    # a pose whose every episode faulted has no Mcf at all: refused, naming it
    monkeypatch.setattr(evaluation, "run_joint_episodes", lose(7, None))
    with pytest.raises(RuntimeError, match=r"single: every episode of pose\(s\) \[7\]"):
        evaluate_methods([method], grid, ids, 1, cfg, "cpu", clustering, 8, progress=False)


def test_delta_heatmap_names_the_joints_and_marks_unevaluated_poses():
    """Each panel's four axes name their joint in degrees; a pose that was not evaluated is a grey
    hatched cell (never the white of ΔM = 0) and the legend says so."""
    from matplotlib.colors import to_rgba

    grid = pose_grid()
    ids = np.array([0, 7, 312, 624])  # pose 7 = grid indices (0, 0, 1, 2): block (0, 0), cell (1, 2)
    delta = np.array([0.2, -0.1, 0.0, 0.5])
    fig = delta_heatmap_figure(grid, ids, {"a": (delta, delta > 0), "b": (-delta, delta < 0)})
    panels = [ax for ax in fig.axes if ax.images]
    assert len(panels) == 2
    for ax in panels:
        top, right = ax.child_axes  # secondary axes: the cells within a block
        labels = [ax.get_ylabel(), ax.get_xlabel(), right.get_ylabel(), top.get_xlabel()]
        for j, (name, label) in enumerate(zip(grid.joint_names, labels, strict=True)):
            assert f"joint {j + 1}, {name} [deg]" in label
        assert [t.get_text() for t in top.get_xticklabels()] == ["0", "34", "68", "101", "135"]  # elbow
        img = np.ma.filled(ax.images[0].get_array(), np.nan)
        assert img[1, 2] == pytest.approx(100 * delta[1] * (1 if ax is panels[0] else -1))
        hatched = {
            (round(p.get_y() + 0.5), round(p.get_x() + 0.5))
            for p in ax.patches
            if p.get_gid() == "not evaluated"
        }
        assert hatched == {(r, c) for r, c in zip(*np.nonzero(np.isnan(img)), strict=True)}
        assert len(hatched) == grid.num_poses - len(ids) and (1, 2) not in hatched and (0, 0) not in hatched
        cell = next(p for p in ax.patches if p.get_gid() == "not evaluated")
        assert cell.get_hatch() == NOT_EVALUATED["hatch"]
        assert cell.get_facecolor() == to_rgba(NOT_EVALUATED["facecolor"])
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["not evaluated (621 poses)"]
    # ΔM <= +100 % always: the scale is ±100 %, with an arrow only for losses beyond -100 %
    assert panels[0].images[0].get_clim() == (-DELTA_SCALE_PCT, DELTA_SCALE_PCT) == (-100.0, 100.0)
    bar = next(ax for ax in fig.axes if not ax.images and ax.get_ylabel().startswith("ΔM"))
    assert bar.get_ylim() == (-100.0, 100.0)
    full = delta_heatmap_figure(grid, np.arange(grid.num_poses), {"a": (np.zeros(625), np.zeros(625, bool))})
    assert not full.axes[0].patches and not full.legends  # every pose evaluated: nothing hatched


def test_heatmap_title_gives_the_tables_figures():
    """The title's TΔM and TS have the table's two decimals and count the poses below free fall:
    622 successes of 625 are TS 99.52 %, never a rounded "100 %"."""
    grid = pose_grid()
    # hand-worked: TΔM = mean(0.2, -0.1, 0.0, 0.5) = +15 %, TS = 2 of 4 = 50 %
    delta = np.array([0.2, -0.1, 0.0, 0.5])
    fig = delta_heatmap_figure(grid, np.array([0, 7, 312, 624]), {"a": (delta, delta > 0)})
    title = "a\nTΔM +15.00 %, TS 50.00 %\n2 of 4 poses below free fall, 4 of 625 evaluated"
    assert fig.axes[0].get_title() == title
    success = np.arange(625) >= 3
    full = delta_heatmap_figure(grid, np.arange(625), {"b": (np.where(success, 0.5, -0.1), success)})
    # TΔM = (622 x 0.5 − 3 x 0.1) / 625 = 310.7 / 625 = +49.712 %
    assert full.axes[0].get_title() == "b\nTΔM +49.71 %, TS 99.52 %\n622 of 625 poses below free fall"


def test_heatmap_is_replotted_from_its_per_pose_csv(tmp_path):
    """evaluate.py --replot-heatmap: the per-pose CSV carries everything the heatmap shows (the
    same PNG as the evaluation drew), and the meta's hash follows a new figure; the figure the meta
    lists already leaves the meta as it is (a replot of the committed one changes no file)."""
    grid = pose_grid()
    ids = np.array([3, 100, 624])
    free = np.array([1000.0, 2000.0, 1500.0])
    result = {
        "pose_ids": ids,
        "free_fall": free,
        "faults": {"free fall": [], "m": []},
        "free_episodes": {"fault": np.zeros(3, bool), "pose_id": ids, "joint_peak": np.ones((3, 20))},
        "methods": {
            "m": {
                "episodes": {"fault": np.zeros(3, bool), "pose_id": ids, "joint_peak": np.ones((3, 20))},
                "pose_mcf": free * [0.8, 1.3, 0.9],
                "sources": ["m.pt"],
                "comparison": compare_to_free_fall(free, free * [0.8, 1.3, 0.9]),
            }
        },
    }
    write_outputs(tmp_path, "table_iv", grid, result, "iv", {"seed": 0})
    png, csv = tmp_path / "table_iv_delta_heatmap.png", tmp_path / "table_iv_per_pose.csv"
    meta = tmp_path / "table_iv.meta.json"
    drawn = png.read_bytes()
    png.write_bytes(b"an older figure")
    assert not outputs_complete(meta)
    listed = meta.read_text()
    assert replot_delta_heatmap(csv, grid) == png
    assert png.read_bytes() == drawn
    assert outputs_complete(meta)
    assert meta.read_text() == listed  # the figure it lists: nothing to record
    older = json.loads(listed)
    older["sha256"]["heatmap"] = "0" * 64  # the meta of a figure that older code drew
    meta.write_text(json.dumps(older))
    assert replot_delta_heatmap(csv, grid) == png
    assert outputs_complete(meta)
    assert "heatmap_replotted" in json.loads(meta.read_text())
    csv.write_bytes(csv.read_bytes().replace(b"\n", b"\r\n"))  # not the CSV the evaluation wrote: refused
    with pytest.raises(ValueError, match="not the per-pose CSV"):
        replot_delta_heatmap(csv, grid)


def test_a_multi_policy_is_refused_with_a_clustering_it_was_not_trained_on():
    """The committed set routes by results/clusters.json; the legacy set by its own clustering.
    Either with the other's clustering would send poses to members that never trained on them."""
    from warpfall.study.clustering import load_clustering
    from warpfall.study.evaluation.run import multi_method

    now = load_clustering(paths.RESULTS / "clusters.json")
    legacy = load_clustering(paths.RESULTS / "study_s025_legacy" / "clusters.json")
    assert multi_method("m", paths.POLICIES / "multi", "cpu", now).route_k == 12
    with pytest.raises(ValueError, match=r"member 0 .* pass the clustering the set was trained with"):
        multi_method("m", paths.POLICIES / "multi", "cpu", legacy)
    with pytest.raises(ValueError, match="trained on 50 poses that are not cluster 0"):
        multi_method("m", paths.POLICIES / "study_s025_legacy" / "multi", "cpu", now)


def test_a_policy_with_a_cluster_id_sees_the_ids_it_was_trained_with():
    """A single policy with the cluster id records the ids it was trained on; evaluated with another
    clustering, its one-hot still shows those: the legacy policy (trained on the legacy clustering)
    under today's clustering sees the legacy ids, the retrained one today's."""
    from warpfall.study.clustering import load_clustering
    from warpfall.study.evaluation.run import _default_inputs, single_method

    grid = pose_grid()
    now = load_clustering(paths.RESULTS / "clusters.json")
    legacy = load_clustering(paths.RESULTS / "study_s025_legacy" / "clusters.json")
    old_file = paths.POLICIES / "study_s025_legacy" / "single_cluster_info.pt"
    m = single_method("info", old_file, "cpu", now)
    assert m.num_clusters == 12
    np.testing.assert_array_equal(m.cluster_labels, legacy.result(12).labels)
    (values, labels), _ = _default_inputs(m, grid, now)
    np.testing.assert_array_equal(labels, legacy.result(12).labels)
    assert not np.array_equal(labels, now.result(12).labels)  # the two clusterings number apart
    retrained = single_method("info", paths.POLICIES / "single_cluster_info.pt", "cpu", now)
    np.testing.assert_array_equal(_default_inputs(retrained, grid, now)[0][1], now.result(12).labels)
    plain = single_method("single", paths.POLICIES / "single.pt", "cpu", now)
    assert plain.cluster_labels is None and _default_inputs(plain, grid, now)[0] is None
