"""The budget curves (warpfall.study.evaluation.curves): the refusals, the axes
(hand-worked), and one CPU run on one pose x 1 episode with made-up snapshots (copies of the
committed policies with their iteration changed) writing curves.json/md/png, then a replot."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from torch.utils.tensorboard import SummaryWriter

from warpfall import committed, paths
from warpfall.study.evaluation import curves
from warpfall.study.evaluation.curves_report import gpu_seconds, samples_per_iteration


def fake_events(folder, seconds: dict[int, tuple[float, float]]) -> None:
    """A training record's events: ``{iteration: (collection_s, learning_s)}``."""
    writer = SummaryWriter(log_dir=str(folder))
    for step, (collect, learn) in seconds.items():
        writer.add_scalar("Perf/collection_s", collect, step)
        writer.add_scalar("Perf/learning_s", learn, step)
    writer.close()


def made_up_snapshot(final, dest, it: int) -> None:
    """A copy of the policy file ``final`` that says it is the snapshot of iteration ``it``."""
    data = torch.load(final, weights_only=True)
    data["iteration"] = it
    dest.parent.mkdir(parents=True, exist_ok=True)
    torch.save(data, dest)


def test_refusals_name_the_value(tmp_path, capsys):
    """Each refusal names the value and the fix (tests/study/test_cli.py: before torch loads)."""
    cases = [
        (["--episodes", "0"], "--episodes must be a positive integer, got 0"),
        (["--poses", "3", "625"], "--poses must be grid pose ids in [0, 624]"),
        (["--replot", str(tmp_path / "none.json")], "no such file; pass the curves.json"),
        (["--policies", str(tmp_path / "nowhere")], "is not a folder"),
    ]
    for argv, message in cases:
        assert curves.main(argv) == 2
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        curves.main(["--fractions", "0.5,1.5"])
    assert "strictly between 0 and 1" in capsys.readouterr().err


def test_axes_hand_worked(tmp_path):
    """4096 worlds x 24 steps x 2 ranks = 196608 samples an iteration. GPU seconds of 3 iterations:
    run a logs 1.5, 2.5, 3.5 s (collection + update) -> 7.5 s measured; run b logs only 0 and 2
    (1 and 3 s) -> 2 s mean x 3 = 6 s, so a + b = 13.5 s, estimated (5 of 6 logged)."""
    config = {"train_args": {"num_envs": 4096}, "train": {"ppo": {"num_steps_per_env": 24}}, "world_size": 2}
    assert samples_per_iteration(config) == 196608
    fake_events(tmp_path / "a", {0: (1.0, 0.5), 1: (2.0, 0.5), 2: (3.0, 0.5), 3: (9.0, 9.0)})
    fake_events(tmp_path / "b", {0: (0.5, 0.5), 2: (2.5, 0.5)})
    assert gpu_seconds(["a"], 3, tmp_path) == (pytest.approx(7.5), "measured")
    value, how = gpu_seconds(["a", "b"], 3, tmp_path)
    assert value == pytest.approx(13.5) and how == "estimated: 5 of 6 iterations logged"
    assert gpu_seconds(["c"], 3, tmp_path)[0] is None


def test_curves_on_one_pose_with_made_up_snapshots(tmp_path, monkeypatch, capsys):
    """The committed multi-policy (75 iterations: snapshots 18, 37, 55) with its members' 50 %
    snapshot only, and the single policy (1300: 324, 649, 974) with 25 and 50 %: the missing ones
    are named, the rest evaluated on pose 10 x 1 episode. The single policy's record (fake events,
    1 s an iteration) gives its GPU seconds, the members have none (n/a) until the replot with
    theirs (0.5 s each an iteration: 12 x 0.5 x 38 = 228 s at 50 %)."""
    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")
    policies, records, out = tmp_path / "policies", tmp_path / "training_runs", tmp_path / "curves"
    shutil.copytree(paths.POLICIES / "multi", policies / "multi")
    shutil.copy2(paths.POLICIES / "single.pt", policies / "single.pt")
    for c in range(12):
        made_up_snapshot(
            policies / "multi" / f"cluster_{c}.pt", policies / f"snapshots/multi/cluster_{c}/it37.pt", 37
        )
    for it in (324, 649):
        made_up_snapshot(policies / "single.pt", policies / "snapshots" / "single" / f"it{it}.pt", it)
    fake_events(records / "single", {i: (0.75, 0.25) for i in range(1300)})
    argv = ["--policies", policies, "--training-runs", records, "--methods", "multi", "single"]
    argv += ["--poses", "10", "--episodes", "1", "--device", "cpu", "--out", out, "--no-progress"]
    assert curves.main([str(a) for a in argv]) == 0, capsys.readouterr().err
    err = capsys.readouterr().err
    assert "75 % (iteration 55): no" in err and "cluster_0/it55.pt and 11 more" in err
    assert "Single-policy w/o clustering information: 75 % (iteration 974): no" in err
    doc = json.loads((out / "curves.json").read_text())
    multi, single = (
        doc["methods"]["Multi-policy with clustering"],
        doc["methods"]["Single-policy w/o clustering information"],
    )
    assert [(p["fraction"], p["iteration"]) for p in multi["points"]] == [(0.5, 37), (1.0, 74)]
    assert [(p["fraction"], p["iteration"]) for p in single["points"]] == [
        (0.25, 324),
        (0.5, 649),
        (1.0, 1299),
    ]
    assert multi["runs"] == [f"multi/cluster_{c}" for c in range(12)]
    assert multi["points"][0]["env_samples"] == 38 * 12 * 4096 * 24  # every member counted
    assert len(multi["points"][0]["sources"]) == 12 and multi["points"][0]["sources"][3].endswith(
        "cluster_3/it37.pt"
    )
    assert [p["gpu_s"] for p in single["points"]] == [
        pytest.approx(325.0),
        pytest.approx(650.0),
        pytest.approx(1300.0),
    ]
    assert multi["points"][0]["gpu_s"] is None and "no training record" in multi["points"][0]["gpu_s_source"]
    assert single["points"][0]["TdM"] == single["points"][2]["TdM"]  # copies of one policy
    md = (out / "curves.md").read_text()
    assert "| Single-policy w/o clustering information | 25 % | 324 of 1300 | 31.9 M | 325 |" in md
    assert "| Multi-policy with clustering | 50 % | 37 of 75 | 44.8 M | n/a |" in md
    assert (out / "curves.png").stat().st_size > 10_000

    for c in range(12):  # the members' records arrive: the replot fills their GPU seconds
        fake_events(records / "multi" / f"cluster_{c}", {i: (0.25, 0.25) for i in range(75)})
    assert curves.main(["--replot", str(out / "curves.json"), "--training-runs", str(records)]) == 0
    doc = json.loads((out / "curves.json").read_text())
    points = doc["methods"]["Multi-policy with clustering"]["points"]
    assert [p["gpu_s"] for p in points] == [pytest.approx(228.0), pytest.approx(450.0)]
    assert (
        "| Multi-policy with clustering | 50 % | 37 of 75 | 44.8 M | 228 |" in (out / "curves.md").read_text()
    )

    monkeypatch.setattr(committed, "PROTECTED", (tmp_path,))  # as if committed: refused
    assert curves.main(["--replot", str(out / "curves.json")]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
