"""Asymmetric poses: the seeded set, the mirrored sample = its grid pose, the gate, the CLI."""

from __future__ import annotations

import csv
import importlib.util
import json

import numpy as np
import pytest

from warpfall import paths
from warpfall.sim.config import EPISODE_STATS, EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.poses import PoseError
from warpfall.sim.scenarios import (
    ASYMMETRIC_SEED,
    AsymmetricPoses,
    asymmetric_pose_boxes,
    asymmetric_poses,
    pose_grid,
)
from warpfall.sim.start_poses import start_poses
from warpfall.study.clustering import Clustering, load_clustering
from warpfall.study.clustering.file import ClusterSweep, KMeansResult
from warpfall.study.clustering.gate import cluster_of_arms, gate_arm, pair_cluster_table
from warpfall.study.evaluation.outputs import outputs_complete
from warpfall.study.evaluation.tables import write_tables
from warpfall.study.protocol.episodes import measure_config, run_fixed_episodes
from warpfall.study.protocol.metrics import compare_to_free_fall
from warpfall.study.report.asymmetric import asymmetric_section

GRID = pose_grid()
_spec = importlib.util.spec_from_file_location("evaluate", paths.ROOT / "evaluate.py")
evaluate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(evaluate)


def test_asymmetric_set_is_reproducible_prefix_stable_and_on_the_grid():
    a, b = asymmetric_poses(GRID), asymmetric_poses(GRID)
    assert a.num_samples == 625 and a.seed == ASYMMETRIC_SEED
    np.testing.assert_array_equal(a.pair_ids, b.pair_ids)
    np.testing.assert_array_equal(asymmetric_poses(GRID, 40).pair_ids, a.pair_ids[:40])  # stable ids
    assert len(np.unique(a.pair_ids)) == 625  # distinct pairs
    assert not np.array_equal(asymmetric_poses(GRID, seed=ASYMMETRIC_SEED + 1).pair_ids, a.pair_ids)
    arms = a.arms(GRID)
    lo, hi = np.tile(GRID.lower, 2), np.tile(GRID.upper, 2)
    assert np.all((arms >= lo) & (arms <= hi))
    np.testing.assert_array_equal(arms, np.c_[start_poses(GRID)[a.right], start_poses(GRID)[a.left]])
    grid_arms = np.c_[GRID.poses[a.right], GRID.poses[a.left]]
    for j in range(8):  # every joint of both arms takes each of the 5 grid values
        assert set(np.round(grid_arms[:, j], 12)) == set(np.round(GRID.values[j % 4], 12)), j
    assert np.mean(a.right == a.left) < 0.01  # asymmetric (1 in 625 pairs is symmetric)
    assert abs(np.corrcoef(a.right, a.left)[0, 1]) < 0.1  # the arms independent
    lo14, hi14 = asymmetric_pose_boxes(GRID, a)
    np.testing.assert_array_equal(lo14, hi14)
    np.testing.assert_array_equal(lo14[:, 0:4], start_poses(GRID)[a.right].astype(np.float32))
    np.testing.assert_array_equal(lo14[:, 7:11], start_poses(GRID)[a.left].astype(np.float32))
    np.testing.assert_array_equal(lo14[:, [4, 5, 6, 11, 12, 13]], 0.0)  # wrists


@pytest.mark.parametrize("n", [0, -1, 625**2 + 1, 2.5, True])
def test_asymmetric_set_refuses_bad_sizes(n):
    with pytest.raises(ValueError, match=r"1\.\.390625 samples"):
        asymmetric_poses(GRID, n)


def test_mirrored_sample_falls_exactly_as_its_grid_pose():
    """A sample whose left arm mirrors its right (same joint values) is the grid pose: with the same
    key, the symmetric=False path gives the symmetric path's statistics bit for bit. Another left
    arm under the same right arm and tilt falls otherwise (the left arm is simulated)."""
    n = GRID.num_poses
    ids = np.array([7, 400])
    mirrored = AsymmetricPoses(0, np.arange(n), np.arange(n), n)  # sample p: grid pose p on both arms
    left = np.arange(n)
    left[ids] = [400, 7]
    swapped = AsymmetricPoses(0, np.arange(n), left, n)  # samples 7 and 400: the other's left arm
    cfg = EnvConfig(seed=3)
    env = FallEnv(measure_config(cfg, 2), device="cpu")
    kw = dict(progress=False, env=env)

    def asym(poses):
        boxes = asymmetric_pose_boxes(GRID, poses)
        return run_fixed_episodes(GRID, ids, 1, cfg, "cpu", None, 2, **kw, boxes=boxes, symmetric=False)

    grid_run = run_fixed_episodes(GRID, ids, 1, cfg, "cpu", None, 2, **kw)
    same = asym(mirrored)
    for k in EPISODE_STATS:
        np.testing.assert_array_equal(same[k], grid_run[k], err_msg=k)
    assert grid_run["mcf"][0] != grid_run["mcf"][1]
    other = asym(swapped)
    assert np.all(other["mcf"] != grid_run["mcf"])


def hand_clustering() -> Clustering:
    """k = 3: joint 1's grid index 0-1 -> cluster 0, 2 -> 1, 3-4 -> 2, free-fall p95 Mcf 1000, 3000,
    2000 N; k = 2: index 0-2 -> 0, 3-4 -> 1, both 1500 N (a tie)."""

    def result(labels, force):
        k = len(force)
        return KMeansResult(
            k, labels, np.zeros((k, 3)), np.zeros((k, 3)), 0.5, np.bincount(labels), np.asarray(force), 0
        )

    i1 = GRID.indices[:, 0]
    results = {
        2: result(np.where(i1 <= 2, 0, 1), [1500.0, 1500.0]),
        3: result(np.select([i1 <= 1, i1 == 2], [0, 1], 2), [1000.0, 3000.0, 2000.0]),
    }
    sweep = ClusterSweep(np.zeros(3), np.ones(3), 0, 1, results)
    return Clustering("hand", GRID, sweep, chosen_sizes={"medium": 3})


def arm_pose(i1: int, rest: tuple[int, int, int] = (2, 2, 2)) -> np.ndarray:
    return GRID.poses[GRID.pose_id(np.array([i1, *rest]))]


def test_gate_takes_the_harder_arm_hand_worked():
    c = hand_clustering()
    cases = [  # (right i1, left i1) -> right cluster (N), left cluster (N) -> gate
        ((0, 4), 2),  # 0 (1000 N) vs 2 (2000 N): the left arm's 2
        ((2, 3), 1),  # 1 (3000 N) vs 2 (2000 N): the right arm's 1
        ((3, 1), 2),  # 2 (2000 N) vs 0 (1000 N): the right arm's 2
        ((4, 2), 1),  # 2 (2000 N) vs 1 (3000 N): the left arm's 1
        ((1, 0), 0),  # both in 0
    ]
    poses = np.array([np.r_[arm_pose(r), arm_pose(l, (0, 4, 1))] for (r, l), _ in cases])
    want = [g for _, g in cases]
    np.testing.assert_array_equal(cluster_of_arms(c, poses, 3), want)
    assert cluster_of_arms(c, poses[1], 3) == 1 and isinstance(cluster_of_arms(c, poses[1], 3), int)
    full = np.zeros((len(cases), 14))
    full[:, 0:4], full[:, 7:11], full[:, [4, 11]] = poses[:, :4], poses[:, 4:], 0.3  # wrists ignored
    np.testing.assert_array_equal(cluster_of_arms(c, full, 3), want)
    # continuous values map through the grid intervals, as the symmetric path does
    centre = np.tile((np.asarray(GRID.lower) + GRID.upper) / 2, 2)
    off = poses + 1e-3 * np.sign(centre - poses)
    assert np.count_nonzero(off != poses) > 20
    np.testing.assert_array_equal(cluster_of_arms(c, off, 3), want)
    # the gated arm's 4 joints give the gated cluster on the symmetric path (the deployable file's gate)
    arm = gate_arm(c, poses, 3)
    np.testing.assert_array_equal(arm[[0, 3]], poses[[0, 3], 4:])  # the left arm's cluster won
    np.testing.assert_array_equal(arm[[1, 2, 4]], poses[[1, 2, 4], :4])
    np.testing.assert_array_equal(c.cluster_of(arm, 3), want)
    # a tie of forces (k = 2: 1500 N each) keeps the right arm's cluster
    np.testing.assert_array_equal(cluster_of_arms(c, poses[[0, 2]], 2), [0, 1])
    with pytest.raises(PoseError, match=r"\(8,\)"):
        cluster_of_arms(c, np.zeros(5), 3)
    # the env's pair table says the same for every (right, left) pair of grid poses
    table = pair_cluster_table(c, 3)
    r, left = np.divmod(np.arange(GRID.num_poses**2), GRID.num_poses)
    np.testing.assert_array_equal(
        table[::997], cluster_of_arms(c, np.c_[GRID.poses[r], GRID.poses[left]][::997], 3)
    )


def test_gate_of_a_symmetric_pose_is_todays_cluster():
    c = load_clustering(paths.RESULTS / "clusters.json")
    sym = np.c_[GRID.poses, GRID.poses]
    for k in (4, 12, 52):
        np.testing.assert_array_equal(cluster_of_arms(c, sym, k), c.cluster_of(GRID.poses, k))
        table = pair_cluster_table(c, k)
        np.testing.assert_array_equal(table[np.arange(625) * 626], c.result(k).labels)


def test_cli_cpu_default_end_to_end(tmp_path, capsys, monkeypatch):
    """``--asymmetric 26`` on the CPU: every 25th sample (0 and 25) x 1 episode, the multi-policy
    routed by the gate; a complete, hashed output set that says it is the CPU default, with the
    commit the run started from (a commit made while it ran is not the code that ran)."""
    from warpfall.study.evaluation import cli

    commits = iter(["start01", "later02", "later03"])
    monkeypatch.setattr(cli, "git_commit", lambda: next(commits))
    out = tmp_path / "asym"
    multi = paths.POLICIES / "multi"
    argv = ["--asymmetric", "26", "--device", "cpu", "--method", f"multi={multi}", "--out", str(out)]
    assert evaluate.main([*argv, "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "every 25th sample x 1 episode" in err
    meta = json.loads((out / "table_asym.meta.json").read_text())
    assert outputs_complete(out / "table_asym.meta.json")
    assert meta["asymmetric"] == {"samples": 26, "seed": ASYMMETRIC_SEED, "evaluated": 2, "gate_k": 12}
    assert meta["cpu_default"] == "every 25th sample x 1 episode" and meta["episodes"] == 1
    assert meta["commit"] == "start01"
    rows = list(csv.DictReader((out / "table_asym_per_sample.csv").open()))
    assert [int(r["sample_id"]) for r in rows] == [0, 25]
    c = load_clustering(paths.RESULTS / "clusters.json")
    s = asymmetric_poses(GRID, 26)
    gate = cluster_of_arms(c, np.c_[GRID.poses[s.right], GRID.poses[s.left]][[0, 25]], 12)  # by grid pose
    np.testing.assert_array_equal([int(r["cluster_gate_k12"]) for r in rows], gate)
    table = json.loads((out / "table_asym.json").read_text())["rows"]["multi"]
    free = np.array([float(r["mcf_free_fall"]) for r in rows])
    mine = np.array([float(r["mcf[multi]"]) for r in rows])
    np.testing.assert_allclose(table["delta"], (free - mine) / free)


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--asymmetric", "390626"], "1..390625 samples"),
        (["--asymmetric", "5", "--poses", "5"], "sample ids in [0, 4]"),
        (["--asymmetric", "5", "--episodes", "0"], "--episodes must be a positive integer"),
    ],
)
def test_cli_refuses_bad_input_before_work(argv, expected, capsys, tmp_path):
    assert evaluate.main([*argv, "--device", "cpu", "--out", str(tmp_path)]) == 2
    assert expected in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_cli_refuses_a_non_positive_count_at_once(capsys):
    with pytest.raises(SystemExit) as exc:
        evaluate.parse_args(["--asymmetric", "0"])
    assert exc.value.code == 2 and "N must be a positive integer" in capsys.readouterr().err


def test_report_puts_the_asymmetric_table_beside_table_iv(tmp_path):
    assert asymmetric_section(tmp_path, {}) == []  # no table_asym.json: no section
    # two samples: ΔM = (1000 - 900) / 1000 = +10 % and (2000 - 2200) / 2000 = -10 %: TΔM 0, TS 50 %
    rows = {"Multi-policy with clustering": compare_to_free_fall([1000.0, 2000.0], [900.0, 2200.0])}
    write_tables(rows, tmp_path / "table_asym")
    meta = {"command": "python evaluate.py --asymmetric", "commit": "abc", "device_name": "CPU (x)"}
    meta |= {"poses": 2, "episodes": 1, "cpu_default": "every 25th sample x 1 episode"}
    meta["asymmetric"] = {"samples": 26, "seed": 22, "evaluated": 2, "gate_k": 12}
    (tmp_path / "table_asym.meta.json").write_text(json.dumps(meta))
    iv = {"Multi-policy with clustering": {"TdM": -0.027, "TS": 0.5}}
    text = "\n".join(asymmetric_section(tmp_path, iv))
    assert "2 of the 26 samples" in text and "(the CPU default: every 25th sample x 1 episode)" in text
    assert "| Multi-policy with clustering | +0.00 | [" in text and "| 50.00 | [" in text
    assert text.rstrip().endswith("| -2.70 | 50.00 |")


def test_report_gives_a_method_without_a_table_iv_row_n_a_there(tmp_path):
    """`evaluate.py --asymmetric --method NAME=PATH` may evaluate a policy Table IV has no row for
    (§IV-D's four-joint single policy): its Table IV columns read n/a, the other rows are as before."""
    four = "Single policy, 4 random joints (§IV-D)"
    # ΔM = (1000 - 800) / 1000 = +20 % and (2000 - 1800) / 2000 = +10 %: TΔM +15 %, TS 100 %
    rows = {
        "Multi-policy with clustering": compare_to_free_fall([1000.0, 2000.0], [900.0, 2200.0]),
        four: compare_to_free_fall([1000.0, 2000.0], [800.0, 1800.0]),
    }
    write_tables(rows, tmp_path / "table_asym")
    meta = {"command": f"python evaluate.py --asymmetric --method '{four}=policies/motivating/single_j4.pt'"}
    meta |= {"commit": "abc", "device_name": "CPU (x)", "poses": 2, "episodes": 1}
    meta["asymmetric"] = {"samples": 2, "seed": 22, "evaluated": 2, "gate_k": 12}
    (tmp_path / "table_asym.meta.json").write_text(json.dumps(meta))
    iv = {"Multi-policy with clustering": {"TdM": -0.027, "TS": 0.5}}
    lines = asymmetric_section(tmp_path, iv)
    multi, single = lines[-2:]
    assert multi.startswith("| Multi-policy with clustering | +0.00 | [") and multi.endswith(
        "| -2.70 | 50.00 |"
    )
    assert single.startswith(f"| {four} | +15.00 | [") and "| 100.00 | [" in single
    assert single.endswith("| n/a | n/a |")
