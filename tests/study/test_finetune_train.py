"""``train.py --finetune``: PPO from a tiny distilled student on the short simulation (tests/short_sim.py),
its config record, the policy file evaluate.py reads, its resumes, and every refusal before a run
directory is written.

The student is one DAgger iteration of 8 worlds from the fake 2-member set of
test_distill_train.py, made once for the module; tests that spoil it work on a copy.
"""

from __future__ import annotations

import json
import math
import shutil

import pytest
import torch
from short_sim import cli_runner, load_train, use_short_sim
from test_distill_train import fake_set

from warpfall.io import file_sha256
from warpfall.ppo import read_checkpoint
from warpfall.study import training
from warpfall.study.evaluation.run import single_method
from warpfall.study.protocol.methods import load_actor
from warpfall.study.training import finetune as training_finetune
from warpfall.study.training import run as training_run

train = load_train()
pytestmark = pytest.mark.usefixtures("no_git")
CPU = ["--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]


run_cli = cli_runner(train)


@pytest.fixture(scope="module")
def student(tmp_path_factory, clustering_file):
    """A finished 1-iteration --distill run (k=2, seed 3) on the short simulation."""
    root = tmp_path_factory.mktemp("finetune")
    folder = fake_set(root / "multi", clustering_file)
    run = root / "student"
    with pytest.MonkeyPatch.context() as mp:
        use_short_sim(mp)
        mp.setattr("warpfall.provenance.git_commit", lambda: "test")
        argv = ["--distill", folder, "--clustering", clustering_file, "--run-dir", run, "--iterations", 1]
        assert train.main([str(a) for a in [*argv, "--seed", 3, *CPU]]) == 0
    return run


def copy_of(student, tmp_path):
    return shutil.copytree(student, tmp_path / "student")


@pytest.mark.usefixtures("short_sim")
def test_finetune_starts_from_the_student_and_resumes(student, tmp_path, capsys, monkeypatch):
    loaded = []

    def recording(runner, start):
        path = training_finetune.start_from_student(runner, start)
        loaded.append({k: v.clone() for k, v in runner.policy.state_dict().items()})
        return path

    monkeypatch.setattr(training_run, "start_from_student", recording)
    run = tmp_path / "ft"
    code, out = run_cli(["--finetune", student, "--run-dir", run, "--iterations", 1, *CPU], capsys)
    assert code == 0 and "starting from the student" in out, out
    checkpoint = student / "model_0.pt"
    config = json.loads((run / "config.json").read_text())
    student_config = json.loads((student / "config.json").read_text())
    assert config["method"] == "student_k2_ft" and config["train_args"]["seed"] == 3  # the student's
    assert config["finetune"] == {
        "run_dir": str(student),
        "checkpoint": str(checkpoint),
        "sha256": file_sha256(checkpoint),
        "iteration": 0,
        "noise_std": 0.5,
    }
    assert config["env"] == student_config["env"]  # the short simulation, the student's worlds and seed
    assert config["train"]["policy"] == {**student_config["train"]["policy"], "init_noise_std": 0.5}
    # iteration 0 began with the student's actor, critic and normalisers and σ = 0.5 on every action
    (start,) = loaded
    student_state = read_checkpoint(checkpoint)["model_state_dict"]
    assert torch.equal(student_state["log_std"], torch.zeros(14))  # σ = 1: DAgger never trained it
    for name, tensor in student_state.items():
        if name != "log_std":
            assert torch.equal(start[name], tensor), name
    assert torch.allclose(start["log_std"], torch.full((14,), math.log(0.5)))
    # the policy file, as evaluate.py --method student_ft=PATH loads it
    actor, meta = load_actor(run / "policy_file.pt", num_obs=52)
    assert meta["iteration"] == 0 and meta["run_config"]["finetune"]["noise_std"] == 0.5
    method = single_method("student_ft", run / "policy_file.pt", "cpu", None)
    assert method.name == "student_ft" and method.num_clusters == 0
    assert actor(torch.zeros(3, 52)).shape == (3, 14)

    # --resume: a PPO resume from model_0.pt, not from the student again
    loaded.clear()
    code, out = run_cli(["--resume", run, "--iterations", 2], capsys)
    assert code == 0 and "resuming from" in out and not loaded, out
    assert read_checkpoint(run / "model_1.pt")["iteration"] == 1
    assert load_actor(run / "policy_file.pt")[1]["iteration"] == 1
    code, out = run_cli(["--resume", run, "--iterations", 3, "--finetune-noise-std", 0.3], capsys)
    assert code == 2 and "--finetune-noise-std 0.3 (stored: 0.5)" in out

    # a resume before the first checkpoint starts from the student again, if it is unchanged
    early = shutil.copytree(run, tmp_path / "early")
    for path in early.glob("model_*.pt"):
        path.unlink()
    code, out = run_cli(["--resume", early, "--iterations", 1], capsys)
    assert code == 0 and "has no checkpoint yet" in out and len(loaded) == 1, out
    config["finetune"]["sha256"] = "0" * 64
    (early / "config.json").write_text(
        json.dumps({**json.loads((early / "config.json").read_text()), **config})
    )
    for path in early.glob("model_*.pt"):
        path.unlink()
    code, out = run_cli(["--resume", early, "--iterations", 1], capsys)
    assert code == 2 and "has changed (its sha256 differs)" in out and "Traceback" not in out, out


def test_defaults_follow_the_student(student, tmp_path):
    args, extra = training.resolve_finetune_args(
        training.TrainArgs(finetune=student, seed=None, device="cpu")
    )
    assert args.run_dir == training.RUNS / "student_k2_ft" and args.iterations == training.FINETUNE_ITERATIONS
    assert (args.seed, args.k, args.num_envs, args.finetune_noise_std) == (
        3,
        2,
        16,
        training.FINETUNE_NOISE_STD,
    )
    assert extra["env"]["world_count"] == 16 and extra["env"]["seed"] == 3
    args, _ = training.resolve_finetune_args(
        training.TrainArgs(finetune=student, seed=9, finetune_noise_std=0.2, device="cpu")
    )
    assert (args.seed, args.finetune_noise_std) == (9, 0.2)
    robust = copy_of(student, tmp_path)
    config = json.loads((robust / "config.json").read_text())
    config["train_args"]["randomize"] = "robust"
    (robust / "config.json").write_text(json.dumps(config))
    args, _ = training.resolve_finetune_args(training.TrainArgs(finetune=robust, seed=None, device="cpu"))
    assert args.run_dir == training.RUNS / "student_k2_robust_ft" and args.randomize == "robust"


def spoil(case, student, tmp_path):
    """The --finetune argument of a refusal ``case``: a copy of ``student`` made wrong, or another path."""
    if case == "file":
        (tmp_path / "afile").write_text("x")
        return tmp_path / "afile"
    if case == "no_config":
        (tmp_path / "empty").mkdir()
        return tmp_path / "empty"
    run = copy_of(student, tmp_path)
    config = json.loads((run / "config.json").read_text())
    if case == "not_distill":
        config.pop("distill")
        config["train_args"]["distill"] = None
        config["method"] = "single"
    elif case == "unfinished":
        config["train_args"]["iterations"] = 5
    elif case == "robot":
        config["model_id"] = "another"
    elif case == "no_checkpoint":
        (run / "model_0.pt").unlink()
    elif case in ("sizes", "kind"):
        ckpt = torch.load(run / "model_0.pt", weights_only=True)
        if case == "sizes":
            ckpt["num_obs"] = 56
        else:
            ckpt.pop("kind")
        torch.save(ckpt, run / "model_0.pt")
    (run / "config.json").write_text(json.dumps(config))
    return run


REFUSALS = {
    "file": "not a folder; it takes the run directory of a finished `train.py --distill FOLDER` run",
    "no_config": "config.json not found",
    "not_distill": "is a run of 'single', not a student of --distill",
    "unfinished": "the student has run 1 of its 5 iterations; finish it first (python train.py --resume",
    "no_checkpoint": "no checkpoint model_<it>.pt there",
    "sizes": "model_0.pt has num_obs=56 but the single policy's env has num_obs=52",
    "kind": "model_0.pt is not a student's checkpoint (kind 'ppo', not 'distill')",
    "robot": "the student was trained on robot model another",
}


@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_bad_students_are_refused_before_any_run_directory(case, student, tmp_path, capsys):
    source = spoil(case, student, tmp_path)
    run = tmp_path / "ft"
    code, out = run_cli(["--finetune", source, "--run-dir", run, *CPU], capsys)
    assert code == 2 and REFUSALS[case] in out and "Traceback" not in out, out
    assert f"--finetune {source}" in out or f"--finetune: {source}" in out
    assert not run.exists()


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (
            ["--finetune-noise-std", 1.5],
            "--finetune-noise-std 1.5 is above the student's PolicyConfig.max_noise_std 1",
        ),
        (
            ["--finetune-noise-std", -0.1],
            "--finetune-noise-std must be a positive finite action noise σ, got -0.1",
        ),
        (
            ["--finetune-noise-std", "nan"],
            "--finetune-noise-std must be a positive finite action noise σ, got nan",
        ),
        (["--randomize", "robust", "--k", 4], "drop --k 4, --randomize robust (to fine-tune a student"),
        (
            ["--variant", "legacy"],
            "takes the scenario, env and learning settings from the student's config.json",
        ),
        (["--concurrent"], "trains the student with PPO on its own scenario"),
        (["--randomized-joints", 2], "drop --mode, --cluster, --all-clusters, --randomized-joints"),
    ],
)
def test_flags_the_finetune_refuses(flags, expected, student, tmp_path, capsys):
    run = tmp_path / "ft"
    code, out = run_cli(["--finetune", student, *flags, "--run-dir", run, *CPU], capsys)
    assert code == 2 and expected in out and "Traceback" not in out, out
    assert not run.exists()


def test_finetune_is_one_method(student, tmp_path, capsys):
    for other in (["--distill", tmp_path], ["--mode", "single"], ["--cluster", 1], ["--baselines"]):
        with pytest.raises(SystemExit) as exc:  # argparse: one method
            train.main([str(a) for a in ["--finetune", student, *other]])
        assert exc.value.code == 2
    capsys.readouterr()
    code, out = run_cli(["--mode", "single", "--finetune-noise-std", 0.3, *CPU], capsys)
    assert code == 2 and "--finetune-noise-std 0.3 sets the action noise of a --finetune run" in out
    for bad in ({"cluster": 3}, {"distill": tmp_path}, {"baselines": True}, {"mode": "curriculum"}):
        with pytest.raises(training.TrainError, match="trains the student with PPO on its own scenario"):
            training.resolve_finetune_args(training.TrainArgs(finetune=student, device="cpu", **bad))
