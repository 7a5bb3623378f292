"""train.py refuses what it cannot finish before any simulation, and says what it does instead of
doing it silently: the policy file's place, Ctrl-C while the modules load, non-finite numbers,
a resumed run without a checkpoint, unreadable files. No environment is stepped here."""

from __future__ import annotations

import pytest
from short_sim import cli_runner, load_train

from warpfall import paths
from warpfall.ppo import CheckpointError
from warpfall.study import training
from warpfall.study.clustering import ClusteringFileError, load_clustering
from warpfall.study.protocol.methods import load_actor
from warpfall.study.training import run as training_run
from warpfall.study.training import rundir as training_rundir

train = load_train()
pytestmark = pytest.mark.usefixtures("no_git")

CPU = ["--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]


run_cli = cli_runner(train)


@pytest.mark.parametrize("where", ["file_parent", "folder"])
def test_an_unwritable_policy_out_is_refused_before_the_run_directory(where, tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("not a folder")
    target = blocker / "p.pt" if where == "file_parent" else tmp_path
    run = tmp_path / "run"
    code, out = run_cli(["--mode", "single", "--run-dir", run, "--policy-out", target, *CPU], capsys)
    assert code == 2 and f"--policy-out {target}" in out and "Traceback" not in out
    assert ("afile is a file" in out) if where == "file_parent" else ("is a folder; name a file" in out)
    assert not run.exists()  # refused before the run directory, long before the training


def test_a_set_checks_every_policy_file_before_any_run(clustering_file, tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    argv = ["--baselines", "--clustering", clustering_file, "--run-dir", tmp_path / "runs"]
    code, out = run_cli([*argv, "--policy-out", blocker, *CPU], capsys)
    assert code == 2 and f"--policy-out {blocker / 'single_cluster_info_k4.pt'}" in out
    assert not (tmp_path / "runs").exists()


class _HalfLoaded:
    """``training`` as it looks while Ctrl-C interrupts the import of Warp: its lazy names fail."""

    def __getattr__(self, name):
        if name == "USER_ERRORS":
            raise AttributeError("partially initialized module 'warp' has no attribute 'config'")
        return getattr(training, name)


def test_ctrl_c_while_the_modules_load_exits_130(monkeypatch, capsys):
    def interrupted(given):
        raise KeyboardInterrupt

    monkeypatch.setattr(train, "training", _HalfLoaded())
    monkeypatch.setattr(training_run, "args_from_cli", interrupted)
    code, out = run_cli(["--mode", "single", *CPU], capsys)
    assert code == 130 and "nothing to resume; run the same command again" in out
    assert "Traceback" not in out


@pytest.mark.parametrize(
    ("flag", "value", "expected"),
    [
        ("--curriculum-threshold", "nan", "--curriculum-threshold must be a positive finite"),
        ("--curriculum-threshold", "-1", "got -1"),
        ("--max-learning-rate", "inf", "--max-learning-rate must be finite"),
    ],
)
def test_non_finite_numbers_are_refused(flag, value, expected, tmp_path, capsys):
    code, out = run_cli(["--mode", "curriculum", flag, value, "--run-dir", tmp_path / "r", *CPU], capsys)
    assert code == 2 and expected in out and not (tmp_path / "r").exists()


def test_concurrent_alone_names_the_sets_that_train_together(capsys):
    code, out = run_cli(["--mode", "single", "--concurrent", *CPU], capsys)
    assert code == 2 and "add --all-clusters" in out and "--baselines" in out


def test_a_resume_without_checkpoint_says_it_starts_at_0(tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"
    args = training.resolve_args(training.TrainArgs(mode="single", num_envs=8, device="cpu", run_dir=run))
    training.prepare_run_dir(run, overwrite=False)
    training_run.new_run(args)

    def stop(*a, **k):  # the env is not built: the message comes before it
        raise KeyboardInterrupt

    monkeypatch.setattr(training_run, "make_env", stop)
    code, out = run_cli(["--resume", run], capsys)
    assert code == 130 and f"{run} has no checkpoint yet: starting at iteration 0" in out


def test_an_unreadable_config_names_the_fix(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{not json")
    code, out = run_cli(["--resume", tmp_path], capsys)
    assert code == 2 and "unreadable" in out and f"--run-dir {tmp_path} --overwrite" in out


def test_a_clustering_outside_the_checkout_is_not_sent_to_git(tmp_path):
    bad = tmp_path / "clusters.json"
    bad.write_text("{broken")
    with pytest.raises(ClusteringFileError) as info:
        load_clustering(bad)
    assert "git checkout" not in str(info.value) and "python -m warpfall.study.clustering.freefall" in str(
        info.value
    )


def test_a_renamed_onnx_file_is_named_as_onnx(tmp_path):
    renamed = tmp_path / "policy.pt"
    renamed.write_bytes((paths.POLICIES / "multi_deployed.onnx").read_bytes())
    with pytest.raises(CheckpointError, match="is an exported ONNX actor"):
        load_actor(renamed)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_actor(corrupt)


def test_a_policy_file_in_a_new_folder_is_accepted(tmp_path):
    args = training.TrainArgs(mode="single", policy_out=tmp_path / "new" / "deeper" / "p.pt")
    training_rundir.check_policy_out(args)  # nothing raised, and nothing created yet
    assert not (tmp_path / "new").exists()
