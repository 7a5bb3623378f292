"""Snapshots at fractions of a run's budget (warpfall.study.training.snapshots): the iterations
(hand-worked), the loop's extra checkpoints leaving the training as it was (toy task), members
trained together each writing theirs, and one tiny FallEnv training interrupted and resumed across
a snapshot."""

from __future__ import annotations

import importlib.util
import os
import signal

import pytest
import torch
from ppo_toy import PointMassEnv

from warpfall import paths
from warpfall.ppo import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig, read_checkpoint
from warpfall.ppo.concurrent import ConcurrentRunner
from warpfall.study.protocol.methods import load_actor
from warpfall.study.training import snapshots
from warpfall.study.training.snapshots import (
    check_fractions,
    parse_fractions,
    snapshot_files,
    snapshot_iteration,
    snapshot_iterations,
)


def test_snapshot_iterations_hand_worked():
    """it = round(q N) - 1, halves up: the members' 300 -> 74, 149, 224; s = 0.25's 75 -> 18.75,
    37.5, 56.25 iterations -> 19, 38, 56 -> 18, 37, 55; the baselines' 5200 -> 1299, 2599, 3899;
    §IV-D's 125 at s = 0.25 -> 31.25, 62.5, 93.75 -> 30, 62, 93. A short run: 3 iterations ->
    0.75, 1.5, 2.25 -> 1, 2, 2 -> 0, 1 (1 twice); 2 -> 0 (0.75 -> 1.5 -> 2 is the final one, left
    out); 1 -> none."""
    q = (0.25, 0.5, 0.75)
    assert snapshot_iterations(q, 300) == (74, 149, 224)
    assert snapshot_iterations(q, 75) == (18, 37, 55)
    assert snapshot_iterations(q, 5200) == (1299, 2599, 3899)
    assert snapshot_iterations(q, 125) == (30, 62, 93)
    assert snapshot_iterations(q, 3) == (0, 1)
    assert snapshot_iterations(q, 2) == (0,)
    assert snapshot_iterations(q, 1) == ()
    assert snapshot_iteration(0.01, 10) == 0  # at least one iteration
    assert parse_fractions("0.75, 0.25,0.5,0.25") == q and parse_fractions("") == ()
    for bad in ("1", "0", "-0.5", "nan", "half"):
        with pytest.raises(ValueError, match="--snapshots"):
            parse_fractions(bad)
    with pytest.raises(ValueError, match="strictly between 0 and 1"):
        check_fractions([1.0])


def toy_runner(run_dir, seed=7):
    cfg = TrainConfig(
        policy=PolicyConfig(hidden_dims=(16, 16)),
        ppo=PPOConfig(mini_batch_size=96),  # 16 envs x 24 steps, 4 mini-batches
        runner=RunnerConfig(seed=seed, save_interval=1000),
    )
    return OnPolicyRunner(PointMassEnv(num_envs=16, episode_length=30, seed=3), cfg, run_dir=run_dir)


def test_snapshot_checkpoints_leave_the_training_as_it_was_and_survive_a_resume(tmp_path):
    """A toy run of 4 iterations with snapshots at 1 and 2 ends with the weights of one without
    (the extra checkpoints only read the state); interrupted after iteration 1 and resumed, the
    snapshot of 1 made before is kept and that of 2 is written after the resume, each the state of
    its iteration, and the end matches the uninterrupted run bit for bit (the toy env resumes)."""
    plain = toy_runner(tmp_path / "plain")
    plain.learn(4)
    plain.close()
    seen = []

    def keep(it, saved):
        seen.append((it, saved.name))

    snap = toy_runner(tmp_path / "snap")
    snap.snapshot_iterations, snap.on_snapshot = frozenset({1, 2}), keep
    snap.learn(4)
    snap.close()
    assert seen == [(1, "model_1.pt"), (2, "model_2.pt")]
    for name, tensor in plain.policy.state_dict().items():
        assert torch.equal(tensor, snap.policy.state_dict()[name]), name

    first = toy_runner(tmp_path / "resumed")
    records = [(tmp_path / "resumed", {"method": "toy"})]
    assert snapshots.attach(first, records, 4, (0.5, 0.75)) == (1, 2)  # round(2) - 1, round(3) - 1
    first.learn(2)  # iterations 0..1: the snapshot of 1
    first.close()
    made = snapshot_files(tmp_path / "resumed")
    assert list(made) == [1]
    before = made[1].read_bytes()
    again = toy_runner(tmp_path / "resumed")
    again.resume()
    snapshots.attach(again, records, 4, (0.5, 0.75))
    again.learn(2)
    again.close()
    made = snapshot_files(tmp_path / "resumed")
    assert list(made) == [1, 2] and made[1].read_bytes() == before
    for it, path in made.items():
        actor, meta = load_actor(path)
        assert meta["iteration"] == it and meta["run_config"] == {"method": "toy"}
        state = read_checkpoint(snap.run_dir / f"model_{it}.pt")["model_state_dict"]
        assert torch.equal(actor.actor[0].weight, state["actor.0.weight"])  # the snapshot run's state
    for name, tensor in plain.policy.state_dict().items():
        assert torch.equal(tensor, again.policy.state_dict()[name]), name


def test_a_missing_snapshot_of_a_saved_checkpoint_is_written_at_the_start(tmp_path):
    """A crash between a snapshot's checkpoint and its file: the run started again writes it."""
    first = toy_runner(tmp_path / "run")
    first.snapshot_iterations = frozenset({1})  # the checkpoint, no callback: no file
    first.learn(2)
    first.close()
    again = toy_runner(tmp_path / "run")
    again.resume()
    snapshots.attach(again, [(tmp_path / "run", {})], 4, (0.5,))
    assert list(snapshot_files(tmp_path / "run")) == [1]


def test_members_trained_together_each_write_their_snapshots(tmp_path):
    """A ConcurrentRunner's save returns one checkpoint per member: each member's run directory gets
    its own policy_<it>.pt, of its own weights."""
    cfgs = [
        TrainConfig(
            policy=PolicyConfig(hidden_dims=(16,)),
            ppo=PPOConfig(mini_batch_size=96),
            runner=RunnerConfig(seed=s, save_interval=1000),
        )
        for s in (3, 5)
    ]
    dirs = [tmp_path / "m0", tmp_path / "m1"]
    runner = ConcurrentRunner(PointMassEnv(num_envs=32, seed=1), cfgs, dirs)
    snapshots.attach(runner, [(d, {"member": k}) for k, d in enumerate(dirs)], 3, (0.5,))
    runner.learn(3)
    runner.close()
    for k, d in enumerate(dirs):
        assert list(snapshot_files(d)) == [1]
        actor, meta = load_actor(d / "policy_1.pt")
        assert meta["run_config"] == {"member": k}
        state = read_checkpoint(d / "model_1.pt")["model_state_dict"]
        assert torch.equal(actor.actor[0].weight, state["actor.0.weight"])
    first = [load_actor(d / "policy_1.pt")[0].actor[0].weight for d in dirs]
    assert not torch.equal(*first)


def test_train_py_writes_snapshots_across_an_interruption(tmp_path, monkeypatch, capsys):
    """train.py on FallEnv (4 worlds): 3 iterations with --snapshots 0.25,0.5,0.75 -> iterations 0
    and 1 (hand-worked above). SIGINT after iteration 0 saves its checkpoint and snapshot; the resume
    without the flag (stored with the run) writes the snapshot of 1 and keeps that of 0."""
    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")
    spec = importlib.util.spec_from_file_location("train", paths.ROOT / "train.py")
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    run = tmp_path / "single"
    cpu = ["--device", "cpu", "--num-envs", "4", "--mini-batch-size", "24"]
    update = OnPolicyRunner.update

    def interrupt_after_0(self, it, *args, **kwargs):
        out = update(self, it, *args, **kwargs)
        if it == 0:
            os.kill(os.getpid(), signal.SIGINT)
        return out

    monkeypatch.setattr(OnPolicyRunner, "update", interrupt_after_0)
    argv = ["--mode", "single", "--iterations", "3", "--snapshots", "0.25,0.5,0.75", "--run-dir", str(run)]
    assert train.main([*argv, *cpu]) == 130
    capsys.readouterr()
    assert list(snapshot_files(run)) == [0]
    made = (run / "policy_0.pt").read_bytes()
    monkeypatch.setattr(OnPolicyRunner, "update", update)
    assert train.main(["--resume", str(run)]) == 0, capsys.readouterr().err
    assert list(snapshot_files(run)) == [0, 1] and (run / "policy_0.pt").read_bytes() == made
    actor, meta = load_actor(run / "policy_1.pt")
    assert meta["iteration"] == 1 and meta["run_config"]["train_args"]["snapshots"] == [0.25, 0.5, 0.75]
    assert meta["format"] == load_actor(run / "policy_file.pt")[1]["format"]  # the final's format
    obs = torch.randn(3, 52)
    from warpfall.ppo import load_policy

    assert torch.equal(actor(obs), load_policy(run / "model_1.pt")(obs))
