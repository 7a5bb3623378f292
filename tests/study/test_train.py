"""train.py and warpfall.study.training on the CPU: tiny runs (8 worlds, 1-3 iterations) and the error paths.

The trainings check bookkeeping (run directories, configs, checkpoints, resumes), so they run on the
short simulation of tests/short_sim.py (a quarter of a control step's substeps, 0.4 s episodes); the
rest checks what happens before an env is built, or the curriculum logic on a fake runner.
"""

from __future__ import annotations

import dataclasses
import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from short_sim import cli_runner, load_train
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from warpfall.ppo import OnPolicyRunner, load_policy, read_checkpoint
from warpfall.sim import robot
from warpfall.sim.config import EnvConfig
from warpfall.sim.env import FallEnv
from warpfall.sim.scenarios import pose_grid, random_pose_box, scenario_pose_ids
from warpfall.study import training
from warpfall.study.clustering import Clustering, cluster_poses, load_clustering
from warpfall.study.evaluation.run import multi_method, single_method
from warpfall.study.protocol.methods import load_actor
from warpfall.study.training import args as training_args
from warpfall.study.training import together as training_together

train = load_train()

CPU = ["--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]  # 8 * 24 / 4
pytestmark = pytest.mark.usefixtures("short_sim", "no_git")


run_cli = cli_runner(train)


def test_single_run_writes_the_run_and_resumes(tmp_path, capsys):
    run = tmp_path / "single"
    code, _ = run_cli(["--mode", "single", "--iterations", 2, "--run-dir", run, *CPU], capsys)
    assert code == 0
    assert (run / "model_1.pt").is_file()  # iterations 0 and 1
    config = json.loads((run / "config.json").read_text())
    assert config["train_args"]["mode"] == "single" and config["train_args"]["iterations"] == 2
    assert config["env"]["world_count"] == 8 and config["env"]["num_clusters"] == 0
    assert config["train"]["ppo"]["mini_batch_size"] == 48
    assert config["model_id"] == robot.model_id() and config["provenance"]["device"] == "cpu"
    assert list(run.glob("events.out.tfevents.*"))
    events = EventAccumulator(str(run))
    events.Reload()
    assert [e.step for e in events.Scalars("Loss/value")] == [0, 1]
    assert training.R_EB_SCALAR in events.Tags()["scalars"]  # the curriculum's signal exists
    assert (run / "policy.pt").is_file() and (run / "policy.onnx").is_file()

    policy_file = run / training.POLICY_FILE
    reduced = torch.load(policy_file, weights_only=True)
    assert all(k.startswith(("actor.", "obs_normalizer.")) for k in reduced["actor_state_dict"])
    assert "optimizer_state_dict" not in reduced and reduced["run_config"]["method"] == "single"
    assert policy_file.stat().st_size < (run / "model_1.pt").stat().st_size / 4
    obs = torch.randn(5, 52)
    actor, meta = load_actor(policy_file)
    assert torch.equal(actor(obs), load_policy(run / "model_1.pt")(obs)) and meta["num_obs"] == 52

    code, err = run_cli(["--resume", run, "--seed", 9], capsys)
    assert code == 2 and "--seed 9 (stored: 1)" in err

    # a resumed run may change how its update is computed (RunnerConfig.graph_update: rounding only)
    code, _ = run_cli(["--resume", run, "--iterations", 3, "--graph-update"], capsys)
    assert code == 0
    assert read_checkpoint(run / "model_2.pt")["iteration"] == 2
    resumed = json.loads((run / "config.json").read_text())
    assert (
        config["train_args"]["graph_update"] is False and config["train"]["runner"]["graph_update"] is False
    )
    assert resumed["train_args"] == {**config["train_args"], "iterations": 3, "graph_update": True}
    assert resumed["train"]["runner"]["graph_update"] is True
    assert resumed["env"] == config["env"] and len(resumed["resumes"]) == 1

    # a run planned longer and stopped (here: config says 10, the last checkpoint is model_2) ends
    # at its checkpoint with --iterations 3, and the record says 3: what the policy file holds
    resumed["train_args"]["iterations"] = 10
    (run / "config.json").write_text(json.dumps(resumed))
    code, out = run_cli(["--resume", run, "--iterations", 3], capsys)
    assert code == 0 and "has finished its 3 iterations" in out
    assert json.loads((run / "config.json").read_text())["train_args"]["iterations"] == 3
    assert torch.load(policy_file, weights_only=False)["iteration"] == 2


def test_defaults_follow_the_paper_and_the_method(clustering_file, capsys):
    member = training.resolve_args(
        training.TrainArgs(mode="cluster", cluster=1, clustering=clustering_file, device="cpu")
    )
    assert (member.k, member.iterations, member.num_envs, member.mini_batch_size) == (4, 300, 16, 96)
    assert "no CUDA device" in capsys.readouterr().out
    assert member.run_dir == training.RUNS / "multi_k4" / "cluster_1"
    # a default run never writes into the committed policies/: its policy file stays in its run dir
    assert member.policy_out == training.RUNS / "multi_k4" / "cluster_1" / training.POLICY_FILE
    single = training.resolve_args(training.TrainArgs(mode="single", num_envs=4096, device="cpu"))
    assert (single.iterations, single.mini_batch_size) == (5200, 16384)
    assert single.policy_out == training.RUNS / "single" / training.POLICY_FILE
    asked = training.resolve_args(
        training.TrainArgs(
            mode="single", num_envs=4096, device="cpu", policy_out=training.POLICIES / "single.pt"
        )
    )
    assert asked.policy_out == training.POLICIES / "single.pt"  # only when asked in so many words
    info = training.resolve_args(
        training.TrainArgs(
            mode="single-cluster-info", k=4, num_envs=4096, clustering=clustering_file, device="cpu"
        )
    )
    assert info.run_dir == training.RUNS / "single_cluster_info_k4"
    assert training.method_name(dataclasses.replace(info, k=12)) == "single_cluster_info"  # evaluate.py's


def test_refuses_a_run_dir_that_holds_a_run(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    code, err = run_cli(["--mode", "single", "--run-dir", tmp_path, *CPU], capsys)
    assert code == 2 and str(tmp_path) in err and "--resume" in err and "--overwrite" in err
    assert "Traceback" not in err


def test_overwrite_clears_run_files_only(tmp_path):
    for name in ("config.json", "model_0.pt", "events.out.tfevents.1.host.1.0", "policy.onnx"):
        (tmp_path / name).write_text("x")
    training.prepare_run_dir(tmp_path, overwrite=True)
    assert not list(tmp_path.iterdir())
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(training.TrainError, match="notes.txt"):
        training.prepare_run_dir(tmp_path, overwrite=True)


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        ([], "choose a method"),
        (["--mode", "single", "--iterations", 0], "--iterations must be a positive integer"),
        (["--mode", "single", "--device", "cuda:7"], "cuda:7"),
        (
            ["--mode", "single", "--num-envs", 8, "--mini-batch-size", 50, "--device", "cpu"],
            "--mini-batch-size 48",
        ),
        (
            ["--cluster", 1, "--clustering", "missing.json"],
            "python -m warpfall.study.clustering.freefall --cluster",
        ),
    ],
)
def test_user_errors_exit_2_with_a_message(argv, expected, tmp_path, capsys):
    code, err = run_cli([*argv, "--run-dir", tmp_path / "run"], capsys)
    assert code == 2 and expected in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()


def test_unknown_cluster_and_k(clustering_file, tmp_path, capsys):
    argv = ["--clustering", clustering_file, "--run-dir", tmp_path, *CPU]
    code, err = run_cli(["--cluster", 99, *argv], capsys)
    assert code == 2 and "unknown cluster id 99 for k=4" in err and "0 to 3" in err
    code, err = run_cli(["--cluster", 0, "--k", 5, "--clustering", clustering_file, *CPU], capsys)
    assert code == 2 and "k=5" in err and "[2, 4]" in err


def test_clustering_of_another_model_is_refused(tmp_path, capsys):
    grid = pose_grid()
    sweep = cluster_poses(np.random.default_rng(1).normal(size=(grid.num_poses, 3)), ks=(4,), n_init=1)
    path = Clustering("other-model", grid, sweep, chosen_sizes={"medium": 4}).save(tmp_path / "c.json")
    code, err = run_cli(["--cluster", 0, "--clustering", path, "--run-dir", tmp_path / "run", *CPU], capsys)
    assert code == 2 and "other-model" in err and "Traceback" not in err


def test_cluster_member_run(clustering_file, tmp_path, capsys):
    run = tmp_path / "member"
    code, _ = run_cli(
        ["--cluster", 2, "--clustering", clustering_file, "--iterations", 1, "--run-dir", run, *CPU], capsys
    )
    assert code == 0 and (run / "model_0.pt").is_file() and (run / training.POLICY_FILE).is_file()
    config = json.loads((run / "config.json").read_text())
    clustering = load_clustering(clustering_file)
    assert config["train_args"]["k"] == 4 and config["method"] == "multi_k4/cluster_2"
    assert config["scenario"]["pose_ids"] == clustering.poses_of(4, 2).tolist()
    assert single_method("member", run / training.POLICY_FILE, "cpu", clustering).num_clusters == 0


def test_all_clusters_trains_every_member_then_skips(clustering_file, tmp_path, capsys):
    argv = [
        "--all-clusters",
        "--k",
        2,
        "--clustering",
        clustering_file,
        "--iterations",
        1,
        "--run-dir",
        tmp_path,
        *CPU,
    ]
    code, _ = run_cli(argv, capsys)
    assert code == 0
    for member in (0, 1):
        config = json.loads((tmp_path / f"cluster_{member}" / "config.json").read_text())
        assert config["train_args"]["seed"] == 1 + member and config["train_args"]["cluster"] == member
    clustering = load_clustering(clustering_file)
    multi = multi_method("multi", tmp_path / "policies", "cpu", clustering)  # what evaluate.py loads
    assert len(multi.sources) == 2
    code, out = run_cli(argv, capsys)
    assert code == 0 and out.count("finished, skipped") == 2


def test_concurrent_members_train_in_one_simulation_and_resume(clustering_file, tmp_path, capsys):
    """--all-clusters --concurrent: both members in one env of 2 x 8 worlds, each with its own run
    directory, policy file and checkpoints; a larger --iterations continues both; bad flag pairs."""
    argv = [
        "--all-clusters",
        "--concurrent",
        "--k",
        2,
        "--clustering",
        clustering_file,
        "--run-dir",
        tmp_path,
        *CPU,
    ]
    code, out = run_cli([*argv, "--iterations", 1], capsys)
    assert code == 0, out
    assert "2 members concurrently" in out and "2 x 8 worlds" in out
    for member in (0, 1):
        run = tmp_path / f"cluster_{member}"
        config = json.loads((run / "config.json").read_text())
        assert config["concurrent"] == {"members": 2, "block": member, "member": member}
        assert config["train_args"]["seed"] == 1 + member and config["env"]["world_count"] == 8
        assert (run / "model_0.pt").is_file() and (tmp_path / "policies" / f"cluster_{member}.pt").is_file()
    clustering = load_clustering(clustering_file)
    assert len(multi_method("multi", tmp_path / "policies", "cpu", clustering).sources) == 2
    code, out = run_cli([*argv, "--iterations", 2], capsys)  # a new total: both resume
    assert code == 0, out
    assert all((tmp_path / f"cluster_{m}" / "model_1.pt").is_file() for m in (0, 1))
    code, out = run_cli([*argv, "--iterations", 2], capsys)
    assert code == 0 and "all 2 members have finished" in out
    code, err = run_cli(["--mode", "single", "--concurrent", *CPU], capsys)
    assert code == 2 and "--all-clusters" in err


def test_randomized_joints_sets_the_single_policy_scenario(tmp_path, capsys):
    """§IV-D's motivating experiment: --randomized-joints 1 draws joint 1 only, the rest at 0."""
    args = training.resolve_args(
        training.TrainArgs(
            mode="single", randomized_joints=1, num_envs=8, mini_batch_size=48, device="cpu", run_dir=tmp_path
        )
    )
    assert training.method_name(args) == "single_j1"
    env = training.make_env(args, training.run_configs(args)[0], {})
    env.reset()
    q = env._target_q.numpy()[:, :4]
    assert np.ptp(q[:, 0]) > 0.5 and np.all(q[:, 1:] == 0.0)
    grid = pose_grid()
    ids = scenario_pose_ids(grid, 1)
    assert len(ids) == 5 and np.all(grid.poses[ids, 1:] == 0.0) and len(scenario_pose_ids(grid, 4)) == 625
    for argv, expected in (
        ([*CPU, "--mode", "single", "--randomized-joints", 0], "must be 1..4"),
        ([*CPU, "--mode", "curriculum", "--randomized-joints", 2], "--mode single"),
    ):
        code, err = run_cli(argv, capsys)
        assert code == 2 and expected in err


def test_motivating_trains_one_and_four_random_joints_together(tmp_path, capsys, monkeypatch):
    """--motivating: single_j1 and single_j4 in one env of 2 x 8 worlds, block 0 drawing joint 1
    only and block 1 all four; own run directories and policy files; a rerun continues both."""
    envs = []

    class RecordedEnv(FallEnv):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            envs.append(self)

    monkeypatch.setattr(training_together, "FallEnv", RecordedEnv)
    argv = ["--motivating", "--run-dir", tmp_path, *CPU]
    code, out = run_cli([*argv, "--iterations", 1], capsys)
    assert code == 0, out
    assert "2 runs concurrently (single_j1, single_j4)" in out and "2 x 8 worlds" in out
    for block, joints in enumerate(training.MOTIVATING_JOINTS):
        run = tmp_path / f"single_j{joints}"
        config = json.loads((run / "config.json").read_text())
        assert config["concurrent"] == {"members": 2, "block": block, "member": block}
        assert config["train_args"]["randomized_joints"] == joints and config["train_args"]["seed"] == 1
        assert config["env"]["world_count"] == 8 and (run / "model_0.pt").is_file()
        assert single_method(f"single_j{joints}", tmp_path / "policies" / f"single_j{joints}.pt", "cpu", None)
    (env,) = envs
    env.reset()
    q = env._target_q.numpy()[:, :4]  # the drawn poses: block 0 = worlds 0..7, block 1 = 8..15
    assert np.all(q[:8, 1:] == 0.0) and np.ptp(q[:8, 0]) > 0.3
    assert all(np.ptp(q[8:, j]) > 0.05 for j in range(4))
    code, out = run_cli([*argv, "--iterations", 3], capsys)  # a new total: both resume
    assert code == 0, out
    assert all((tmp_path / f"single_j{j}" / "model_2.pt").is_file() for j in training.MOTIVATING_JOINTS)
    for j in training.MOTIVATING_JOINTS:  # as if stopped after their checkpoint of iteration 0
        (tmp_path / "policies" / f"single_j{j}.pt").unlink()
        (tmp_path / f"single_j{j}" / "model_2.pt").unlink()
    code, out = run_cli([*argv, "--iterations", 1], capsys)  # ended there: exported, no env built
    assert code == 0 and "2 runs have run their 1 iterations" in out and len(envs) == 2, out
    assert all((tmp_path / "policies" / f"single_j{j}.pt").is_file() for j in training.MOTIVATING_JOINTS)
    code, out = run_cli([*argv, "--iterations", 1], capsys)
    assert code == 0 and "all 2 runs have finished" in out
    code, err = run_cli(["--motivating", "--randomized-joints", 2, *CPU], capsys)
    assert code == 2 and "--motivating" in err


def test_single_cluster_info_appends_the_one_hot_cluster_id(clustering_file, tmp_path):
    args = training.resolve_args(
        training.TrainArgs(
            mode="single-cluster-info",
            clustering=clustering_file,
            num_envs=6,
            mini_batch_size=36,
            device="cpu",
            run_dir=tmp_path,
        )
    )
    assert args.k == 4  # the clustering's "medium" size
    clustering = training.load_args_clustering(args)
    env = training.make_env(args, training.run_configs(args)[0], training.scenario_data(args, clustering))
    assert env.num_obs == 52 + 4
    obs = env.reset().clone()
    one_hot = obs[:, 52:]
    assert torch.all(one_hot.sum(dim=1) == 1)
    expected = clustering.cluster_of(obs[:, :4].double().numpy(), 4)
    assert one_hot.argmax(dim=1).tolist() == list(expected)


def test_curriculum_run_switches_scenarios_and_resumes_in_the_right_one(tmp_path, capsys):
    run = tmp_path / "curriculum"
    argv = ["--mode", "curriculum", "--curriculum-max-iterations", 1, "--run-dir", run, *CPU]
    assert run_cli([*argv, "--iterations", 2], capsys)[0] == 0  # scenario 1, then 2, then 3 is next
    saved = json.loads((run / training.CURRICULUM_FILE).read_text())
    assert [t["scenario"] for t in saved["transitions"]] == [1, 2, 3]
    assert run_cli(["--resume", run, "--iterations", 3], capsys)[0] == 0
    events = EventAccumulator(str(run))
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("Curriculum/scenario")] == [(0, 1), (1, 2), (2, 3)]


# ---------------------------------------------------------------------------- curriculum (no simulation)


def test_curriculum_advances_on_threshold_or_iteration_limit():
    c = training.Curriculum(threshold=100.0, max_iterations=5, settle_iterations=1)
    assert c.update(0, 50.0) is None  # settling: episodes may come from the previous scenario
    assert c.update(1, 50.0) is not None and (c.scenario, c.start) == (2, 2)
    assert c.update(2, None) is None and c.update(3, 101.0) is None  # no episode / above threshold
    assert [c.update(it, 500.0) for it in range(4, 7)] == [None, None, c.transitions[-1]["reason"]]
    assert (c.scenario, c.start) == (3, 7) and "5 iterations" in c.transitions[-1]["reason"]
    c.update(7, 1.0), c.update(8, 1.0)
    assert c.scenario == 4 and all(c.update(it, 1.0) is None for it in range(9, 20))
    c.rewind(6)
    assert c.scenario == 3
    assert training.settle_iterations(EnvConfig(), 24) == 3  # 63 control steps per episode at most


def test_curriculum_callback_switches_boxes_and_saves_state(tmp_path):
    boxes = []
    env = SimpleNamespace(set_pose_boxes=lambda lo, hi, symmetric: boxes.append((lo, hi)))
    c = training.Curriculum(threshold=2e6, max_iterations=1200, settle_iterations=0)
    callback = training.curriculum_callback(env, tmp_path, c)
    r_eb = {"Episode/r_eb": 5e6}
    runner = SimpleNamespace()
    assert callback(runner, 0, dict(r_eb)) == {"Curriculum/scenario": 1.0} and not boxes
    r_eb["Episode/r_eb"] = 1e6
    assert callback(runner, 1, dict(r_eb)) == {"Curriculum/scenario": 1.0}
    assert c.scenario == 2 and len(boxes) == 1
    for got, want in zip(boxes[0], random_pose_box(pose_grid(), 2), strict=True):
        np.testing.assert_array_equal(got, want)
    assert training.load_curriculum(tmp_path, 1, training.Curriculum()).scenario == 2
    assert training.load_curriculum(tmp_path, 0, training.Curriculum()).scenario == 1  # before the switch


def test_max_learning_rate_caps_the_schedule_and_is_kept_on_resume(tmp_path, capsys):
    """--max-learning-rate goes into the run's PPO config (default: rsl_rl's 1e-2); a cap below the
    initial 1e-3 is refused by name, and a resumed run may not change it."""
    args = training.resolve_args(
        training.TrainArgs(
            mode="single",
            num_envs=8,
            mini_batch_size=48,
            device="cpu",
            run_dir=tmp_path,
            max_learning_rate=2e-3,
        )
    )
    assert training.run_configs(args)[1].ppo.max_learning_rate == 2e-3
    assert training.TrainArgs().max_learning_rate == 1e-2
    assert training.TrainArgs.from_json({"mode": "single"}).max_learning_rate == 1e-2  # configs from before
    code, err = run_cli([*CPU, "--mode", "single", "--max-learning-rate", 5e-4], capsys)
    assert code == 2
    assert "must be finite and at least the initial learning rate 0.001, got 0.0005" in err
    with pytest.raises(training.TrainError, match=r"--max-learning-rate 0.01 \(stored: 0.002\)"):
        training_args.refuse_changes(args, dataclasses.replace(args, max_learning_rate=1e-2), "resume")


def test_ctrl_c_names_the_command_that_continues(tmp_path, capsys, monkeypatch):
    """Ctrl-C after a checkpoint: exit code 130 and the resume command with this run's directory,
    not a placeholder; before any checkpoint: nothing to resume, said so."""
    real_learn = OnPolicyRunner.learn

    def learn_then_ctrl_c(self, num_iterations=None):
        real_learn(self, 1)  # the runner saves at iteration 0 (save_interval divides it)
        raise KeyboardInterrupt

    monkeypatch.setattr(OnPolicyRunner, "learn", learn_then_ctrl_c)
    run = tmp_path / "single"
    code, out = run_cli(["--mode", "single", "--iterations", 3, "--run-dir", run, *CPU], capsys)
    assert code == 130
    assert f"continue with `python train.py --resume {run}`" in out

    def ctrl_c_at_once(self, num_iterations=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(OnPolicyRunner, "learn", ctrl_c_at_once)
    code, out = run_cli(["--mode", "single", "--iterations", 3, "--run-dir", tmp_path / "b", *CPU], capsys)
    assert code == 130 and "before the first checkpoint: nothing to resume" in out


def test_outputs_that_cannot_be_written_are_refused_before_training(tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("not a folder")
    code, out = run_cli(["--mode", "single", "--run-dir", blocker / "sub", *CPU], capsys)
    assert code == 2 and f"--run-dir {blocker / 'sub'}: cannot write there (Not a directory)" in out
    assert "Traceback" not in out


def test_a_failed_resume_leaves_config_json_as_it_was(tmp_path, capsys):
    run = tmp_path / "single"
    code, _ = run_cli(["--mode", "single", "--iterations", 2, "--run-dir", run, *CPU], capsys)
    assert code == 0
    before = (run / "config.json").read_bytes()
    latest = run / "model_1.pt"
    latest.write_bytes(latest.read_bytes()[:1000])  # truncated
    code, out = run_cli(["--resume", run, "--iterations", 4], capsys)
    assert code == 2 and "model_1.pt" in out and "corrupt" in out and "Traceback" not in out
    assert (run / "config.json").read_bytes() == before


def test_the_mini_batch_default_fits_the_worlds_given():
    # 4096 x 24 = 98304: Table I's 16384 divides it; 8 x 24 = 192 and 16 x 24 = 384: a quarter
    assert [training.default_mini_batch(n) for n in (4096, 8, 16, 3)] == [16384, 48, 96, 18]
    args = training.resolve_args(training.TrainArgs(mode="single", num_envs=8, device="cpu"))
    assert args.mini_batch_size == 48  # --num-envs 8 alone trains, as --help says


def test_a_copied_run_resumes_into_the_copy(tmp_path, capsys):
    import shutil

    first = tmp_path / "first"
    code, _ = run_cli(["--mode", "single", "--iterations", 2, "--run-dir", first, *CPU], capsys)
    assert code == 0
    stamp = (first / training.POLICY_FILE).read_bytes()
    copy = tmp_path / "copy"
    shutil.copytree(first, copy)
    code, _ = run_cli(["--resume", copy, "--iterations", 3], capsys)
    assert code == 0
    assert torch.load(copy / training.POLICY_FILE, weights_only=False)["iteration"] == 2
    assert (first / training.POLICY_FILE).read_bytes() == stamp  # the original run is untouched
