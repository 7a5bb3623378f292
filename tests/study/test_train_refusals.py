"""train.py refuses what it cannot finish before any simulation, and says what it does instead of
doing it silently: the policy file's place, Ctrl-C while the modules load. No environment is
stepped here."""

from __future__ import annotations

import importlib.util

import pytest

from warpfall import paths
from warpfall.study import training
from warpfall.study.training import run as training_run
from warpfall.study.training import rundir as training_rundir

_spec = importlib.util.spec_from_file_location("train", paths.ROOT / "train.py")
train = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train)

CPU = ["--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]


@pytest.fixture(autouse=True)
def no_git(monkeypatch):
    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")


def run_cli(argv, capsys):
    code = train.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out + out.err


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


def test_a_policy_file_in_a_new_folder_is_accepted(tmp_path):
    args = training.TrainArgs(mode="single", policy_out=tmp_path / "new" / "deeper" / "p.pt")
    training_rundir.check_policy_out(args)  # nothing raised, and nothing created yet
    assert not (tmp_path / "new").exists()
