"""The regimes of the clustering study on the CPU: names, paths, the three CLIs' --regime, the
refusals, and the screening measure on one pose x one episode."""

from __future__ import annotations

import json

import pytest

from warpfall import paths
from warpfall.study import regimes, training
from warpfall.study.clustering import freefall
from warpfall.study.evaluation import regime_measure
from warpfall.study.training.args import TrainError, check_args, new_args_from_cli

CPU = ["--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]  # 8 * 24 / 4


@pytest.fixture(autouse=True)
def no_git(monkeypatch):
    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")


@pytest.fixture(scope="module")
def coupled_run(tmp_path_factory):
    """A 1-iteration single policy trained in regime coupled_ball (short simulation)."""
    from short_sim import load_train, use_short_sim

    mp = pytest.MonkeyPatch()
    use_short_sim(mp)
    mp.setattr("warpfall.provenance.git_commit", lambda: "test")
    run = tmp_path_factory.mktemp("regime") / "single"
    train = load_train()
    argv = ["--mode", "single", "--regime", "coupled_ball", "--iterations", "1", "--run-dir", str(run), *CPU]
    assert train.main(argv) == 0
    yield train, run
    mp.undo()


def test_regimes_are_fixed_env_overrides_with_their_folders():
    assert list(regimes.REGIMES)[0] == "nominal" and regimes.overrides("nominal") == {}
    assert regimes.overrides("coupled_ball") == {"ball_damping": 5.0}
    assert regimes.overrides("weak_arms") == {"effort_scale": 0.5}
    assert regimes.overrides("push") == {"push_speed": regimes.PUSH_SPEED}
    from warpfall.sim.config import EnvConfig

    for name in regimes.REGIMES:  # every override is a valid EnvConfig
        EnvConfig(**regimes.overrides(name))
    assert regimes.clustering_file("push") == paths.RESULTS / "regimes" / "push" / "clusters.json"
    assert regimes.runs_dir("push") == paths.RUNS / "regimes" / "push"


def test_an_unknown_regime_names_the_value_the_names_and_the_fix():
    with pytest.raises(ValueError) as exc:
        regimes.check_regime("slippery")
    msg = str(exc.value)
    assert "'slippery'" in msg and "coupled_ball" in msg and "regimes list" in msg


def test_freefall_study_in_a_regime(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(regimes, "RESULTS", tmp_path / "regimes")
    monkeypatch.setattr(freefall, "RESULTS", tmp_path)
    assert freefall.main(["--regime", "nope", "--device", "cpu"]) == 2
    assert "'nope'" in capsys.readouterr().err
    assert freefall.main(["--regime", "push", "--cluster"]) == 2  # no study yet: says which command
    assert "python -m warpfall.study.freefall --regime push" in capsys.readouterr().err
    assert freefall.main(["--regime", "push", "--poses", "3", "--episodes", "1", "--device", "cpu"]) == 0
    csv = tmp_path / "cpu" / "regimes" / "push" / "freefall.csv"  # the CPU study stays under cpu/
    meta = json.loads(csv.with_suffix(".meta.json").read_text())
    assert meta["regime"] == "push" and meta["env_overrides"] == {"push_speed": regimes.PUSH_SPEED}


def test_train_resolves_the_regime_paths_and_refusals(tmp_path, monkeypatch):
    args = training.resolve_args(training.TrainArgs(mode="single", regime="weak_arms", device="cpu"))
    assert args.run_dir == paths.RUNS / "regimes" / "weak_arms" / "single"
    member = new_args_from_cli({"cluster": 1, "regime": "push"})
    assert member.clustering == regimes.clustering_file("push")
    assert (
        new_args_from_cli({"cluster": 1, "regime": "push", "clustering": "x.json"}).clustering.name
        == "x.json"
    )
    monkeypatch.setattr(regimes, "RESULTS", tmp_path)  # no clustering there: the error names the commands
    member = new_args_from_cli({"cluster": 1, "regime": "push", "device": "cpu"})
    with pytest.raises(FileNotFoundError, match="python -m warpfall.study.freefall --regime push"):
        training.resolve_args(member)
    with pytest.raises(TrainError, match="'nope'"):
        check_args(training.TrainArgs(mode="single", regime="nope"))
    with pytest.raises(TrainError, match="--randomize"):
        check_args(training.TrainArgs(mode="single", regime="push", randomize="robust"))


def test_a_run_in_a_regime_stores_it_and_resumes_with_it(coupled_run, capsys):
    train, run = coupled_run
    config = json.loads((run / "config.json").read_text())
    assert config["train_args"]["regime"] == "coupled_ball" and config["env"]["ball_damping"] == 5.0
    assert train.main(["--resume", str(run), "--regime", "push"]) == 2
    assert "--regime push (stored: coupled_ball)" in capsys.readouterr().err
    assert train.main(["--resume", str(run), "--iterations", "2"]) == 0
    resumed = json.loads((run / "config.json").read_text())
    assert resumed["env"] == config["env"] and resumed["train_args"]["regime"] == "coupled_ball"
    assert (run / "model_1.pt").is_file()


def test_evaluate_refuses_a_policy_of_another_regime(coupled_run, clustering_file, tmp_path, capsys):
    import evaluate

    policy = coupled_run[1] / training.POLICY_FILE
    base = ["--all-poses", "--poses", "3", "--episodes", "1", "--device", "cpu", "--out", str(tmp_path)]
    base += ["--clustering", str(clustering_file), "--method", f"mine={policy}"]
    assert evaluate.main([*base, "--regime", "push"]) == 2
    err = capsys.readouterr().err
    assert "trained in regime 'coupled_ball', not 'push'" in err
    assert evaluate.main(base) == 2  # no --regime: nominal, which this policy is not
    assert "not 'nominal'" in capsys.readouterr().err
    assert evaluate.main([*base, "--regime", "nope"]) == 2
    assert "'nope'" in capsys.readouterr().err
    assert not list(tmp_path.glob("table_iv*"))  # refused before any simulation


def test_evaluate_finds_the_regime_clustering(tmp_path, monkeypatch, capsys):
    import evaluate

    monkeypatch.setattr(regimes, "RESULTS", tmp_path)
    assert evaluate.main(["--all-poses", "--regime", "weak_arms", "--device", "cpu"]) == 2
    assert "python -m warpfall.study.freefall --regime weak_arms" in capsys.readouterr().err


def test_measure_writes_its_files(coupled_run, tmp_path, capsys):
    assert regime_measure.main(["--regimes", "slippery", "--out", str(tmp_path)]) == 2
    assert "'slippery'" in capsys.readouterr().err
    policy = coupled_run[1] / training.POLICY_FILE  # a regime's policy is not the nominal one
    assert regime_measure.main(["--policy", str(policy), "--poses", "3", "--out", str(tmp_path)]) == 2
    assert "trained in regime 'coupled_ball'" in capsys.readouterr().err
    argv = ["--regimes", "weak_arms", "--poses", "3", "--episodes", "1", "--device", "cpu"]
    assert regime_measure.main([*argv, "--out", str(tmp_path), "--no-progress"]) == 0
    doc = json.loads((tmp_path / "regimes_measure.json").read_text())
    assert (tmp_path / "regimes_measure.md").is_file()
    assert [r["name"] for r in doc["regimes"]] == ["nominal", "weak_arms"]  # nominal: the reference
    nominal, weak = doc["regimes"]
    assert weak["overrides"] == {"effort_scale": 0.5}
    assert nominal["free_fall"]["mcf_ratio_to_nominal"] == 1.0
    for r in doc["regimes"]:
        assert set(r["free_fall"]) >= {"mcf_mean_N", "mcf_ratio_to_nominal", "impact_time_mean_s", "faults"}
        assert set(r["impact_bodies"]) == {"share", "pose_modal", "distinct_pose_modal", "distinct_all"}
        assert sum(r["impact_bodies"]["share"].values()) == pytest.approx(1.0)
        assert set(r["policy"]) >= {"TdM", "TdM_ci_low", "TdM_ci_high", "TS", "TS_ci_low", "TS_ci_high"}


def test_measure_default_poses_are_an_orthogonal_array():
    import numpy as np

    from warpfall.sim.scenarios import pose_grid

    grid = pose_grid()
    idx = grid.indices[regime_measure.spread_pose_ids(grid)]
    assert idx.shape == (25, 4)
    for i in range(4):
        for j in range(i + 1, 4):
            assert len({(int(a), int(b)) for a, b in idx[:, [i, j]]}) == 25
    assert np.unique(idx, axis=0).shape[0] == 25
