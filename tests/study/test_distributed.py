"""Several processes on the CPU (gloo backend, 2 ranks): warpfall.distributed and its uses (issue 7).

* data-parallel PPO on the toy PointMassEnv (no simulator): weights, optimiser state, normaliser and
  learning rate stay bit-identical across ranks, also after a resume; without ``data_parallel`` the
  ranks train apart (the behaviour is opt-in);
* the curriculum decides on rank 0's r_eb on every rank;
* ``split_members`` covers every member exactly once;
* end to end: ``torchrun --nproc-per-node 2 train.py --all-clusters`` equals a sequential run, and a
  data-parallel ``--mode single`` run writes from rank 0 only (these two build FallEnvs, and train
  on the short simulation of tests/short_sim.py: its script is what torchrun starts).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import short_sim
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from ppo_toy import PointMassEnv

from warpfall import distributed, paths
from warpfall.distributed import DistInfo, split_members
from warpfall.ppo import OnPolicyRunner, PolicyConfig, PPOConfig, RunnerConfig, TrainConfig, read_checkpoint

WORLD = 2
TORCHRUN = Path(sys.executable).with_name("torchrun")
CPU = ["--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]  # 8 * 24 / 4


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _spawn_worker(rank: int, fn, port: int, args: tuple) -> None:
    """torchrun's environment for ``rank``, the gloo group, then ``fn(rank, *args)``."""
    os.environ.update(
        RANK=str(rank),
        LOCAL_RANK=str(rank),
        WORLD_SIZE=str(WORLD),
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
    )
    torch.set_num_threads(1)
    info = distributed.init_distributed("cpu")
    assert info == DistInfo(rank=rank, world_size=WORLD, local_rank=rank, device="cpu")
    assert dist.get_backend() == "gloo"
    with distributed.owned_group(True):  # as train.py: a barrier first on success
        fn(rank, *args)


def spawn(fn, *args) -> None:
    mp.spawn(_spawn_worker, args=(fn, free_port(), args), nprocs=WORLD, join=True)


# ---------------------------------------------------------------------------- data-parallel PPO (toy)


def toy_config(seed: int = 3) -> TrainConfig:
    return TrainConfig(
        policy=PolicyConfig(hidden_dims=(32, 32)),
        ppo=PPOConfig(num_steps_per_env=8, mini_batch_size=32, num_learning_epochs=2, desired_kl=1e-3),
        runner=RunnerConfig(max_iterations=3, save_interval=1, seed=seed),
    )


def _state(runner: OnPolicyRunner, history) -> dict:
    return {
        "model": {k: v.clone() for k, v in runner.policy.state_dict().items()},
        "optimizer": runner.alg.optimizer.state_dict(),
        "lr": runner.alg.learning_rate,
        "lr_history": [h["Policy/lr"] for h in history],
        "kl_history": [h["Policy/kl"] for h in history],
        "obs": runner.env.reset().clone(),
        "iteration": runner.iteration,
    }


def _toy_worker(rank: int, out: Path) -> None:
    run_dir = out / "run"
    cfg = toy_config()
    env = PointMassEnv(num_envs=16, seed=100 + rank)  # each rank its own worlds
    runner = OnPolicyRunner(env, cfg, run_dir=run_dir, data_parallel=True)
    assert (runner.rank, runner.world_size, runner.is_main) == (rank, WORLD, rank == 0)
    history = runner.learn(3)
    runner.close()
    torch.save(_state(runner, history), out / f"dp_{rank}.pt")

    # resume: every rank loads rank 0's checkpoint, then trains on in step
    dist.barrier()
    env = PointMassEnv(num_envs=16, seed=200 + rank)
    resumed = OnPolicyRunner(env, cfg, run_dir=run_dir, data_parallel=True)
    resumed.resume()
    history = resumed.learn(2)
    resumed.close()
    torch.save(_state(resumed, history), out / f"resumed_{rank}.pt")

    # opt-in: without data_parallel the same group does not average gradients
    alone = OnPolicyRunner(PointMassEnv(num_envs=16, seed=100 + rank), cfg, run_dir=out / f"alone_{rank}")
    assert not alone.alg.data_parallel and alone.is_main
    alone.learn(2)
    alone.close()
    torch.save({"model": alone.policy.state_dict()}, out / f"alone_{rank}.pt")
    _curriculum_worker(rank, out)  # in the same processes: spawning costs ~10 s


def assert_same(a, b, path=""):
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b), f"{path} differs across ranks"
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            assert_same(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    else:
        assert a == b, f"{path}: {a} != {b}"


def test_data_parallel_ppo_and_curriculum_keep_ranks_identical(tmp_path):
    spawn(_toy_worker, tmp_path)
    for stage in ("dp", "resumed"):
        r0, r1 = (torch.load(tmp_path / f"{stage}_{r}.pt", weights_only=False) for r in range(WORLD))
        assert not torch.equal(r0["obs"], r1["obs"])  # different worlds ...
        assert_same(r0["model"], r1["model"], f"{stage}/model")  # ... one network (and normaliser)
        assert_same(r0["optimizer"], r1["optimizer"], f"{stage}/optimizer")
        assert r0["lr"] == r1["lr"] and r0["lr_history"] == r1["lr_history"]
        assert r0["kl_history"] == r1["kl_history"]  # the averaged KL
        assert r0["model"]["obs_normalizer.count"] > 0
    r0 = torch.load(tmp_path / "dp_0.pt", weights_only=False)
    assert len(set(r0["lr_history"])) > 1  # the adaptive schedule moved the (shared) rate
    assert r0["iteration"] == 3
    resumed = torch.load(tmp_path / "resumed_0.pt", weights_only=False)
    assert resumed["iteration"] == 5
    # only rank 0 wrote: one event file, the checkpoints of both sessions
    run = tmp_path / "run"
    assert len(list(run.glob("events.out.tfevents.*"))) == 2  # the first session and the resumed one
    assert sorted(p.name for p in run.glob("model_*.pt")) == [f"model_{i}.pt" for i in range(5)]
    ckpt = read_checkpoint(run / "model_4.pt")
    assert_same(ckpt["model_state_dict"], resumed["model"], "checkpoint")
    a0, a1 = (torch.load(tmp_path / f"alone_{r}.pt", weights_only=False)["model"] for r in range(WORLD))
    assert not torch.equal(a0["actor.0.weight"], a1["actor.0.weight"])  # no gradient averaging
    # the curriculum decides on rank 0's r_eb on every rank (rank 1's alone would not switch)
    for rank in range(WORLD):
        assert torch.load(tmp_path / f"curriculum_{rank}.pt") == {"scenario": 2, "switches": 1}
    assert json.loads((tmp_path / "curriculum.json").read_text())["transitions"][-1]["scenario"] == 2


def _curriculum_worker(rank: int, out: Path) -> None:
    from warpfall.study import training

    boxes = []
    env = SimpleNamespace(set_pose_boxes=lambda lo, hi, symmetric: boxes.append(lo))
    curriculum = training.Curriculum(threshold=2e6, max_iterations=1200, settle_iterations=0)
    callback = training.curriculum_callback(env, out, curriculum, data_parallel=True)
    r_eb = {"Episode/r_eb": 1e6 if rank == 0 else 9e6}  # rank 0 below the threshold, rank 1 above
    runner = SimpleNamespace(is_main=rank == 0)
    callback(runner, 0, r_eb)
    torch.save({"scenario": curriculum.scenario, "switches": len(boxes)}, out / f"curriculum_{rank}.pt")


# ---------------------------------------------------------------------------- pure functions


@pytest.mark.parametrize(
    ("k", "world_size"),
    [(12, 1), (12, 2), (12, 5), (12, 8), (12, 12), (12, 16), (2, 2), (4, 3), (52, 8), (0, 4)],
)
def test_split_members_covers_every_member_once(k, world_size):
    parts = [split_members(k, world_size, rank) for rank in range(world_size)]
    flat = [m for part in parts for m in part]
    assert sorted(flat) == list(range(k)) and len(flat) == len(set(flat))
    assert max(map(len, parts)) - min(map(len, parts)) <= 1  # balanced
    assert parts[0] == list(range(0, k, world_size))  # round-robin


def test_split_members_refuses_nonsense():
    with pytest.raises(ValueError):
        split_members(12, 2, 2)
    with pytest.raises(ValueError):
        split_members(12, 0, 0)


def test_dist_info_reads_torchrun_variables(monkeypatch):
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(name, raising=False)
    assert distributed.dist_info("cpu") == DistInfo(device="cpu") and not DistInfo().distributed
    assert distributed.init_distributed("cpu") == DistInfo(device="cpu") and not dist.is_initialized()
    monkeypatch.setenv("RANK", "3")
    monkeypatch.setenv("LOCAL_RANK", "1")
    monkeypatch.setenv("WORLD_SIZE", "4")
    info = distributed.dist_info("cpu")
    assert (info.rank, info.world_size, info.local_rank, info.is_main) == (3, 4, 1, False)
    assert info.backend == "gloo"
    if not torch.cuda.is_available():
        assert distributed.dist_info(None).device == "cpu"
        assert DistInfo(device="cuda:1").backend == "gloo"  # no CUDA: nccl is impossible
    monkeypatch.setenv("RANK", "4")
    with pytest.raises(ValueError, match="inconsistent"):
        distributed.dist_info("cpu")


# ---------------------------------------------------------------------------- train.py under torchrun


def run_train(argv, nproc: int) -> subprocess.CompletedProcess:
    """``torchrun --nproc-per-node nproc train.py argv`` on 127.0.0.1 and a free port (through
    tests/short_sim.py: train.py on the short simulation)."""
    launcher = [
        str(TORCHRUN),
        "--nnodes",
        "1",
        "--nproc-per-node",
        str(nproc),
        "--master-addr",
        "127.0.0.1",
        "--master-port",
        str(free_port()),
    ]
    env = dict(os.environ, WARPFALL_COMMIT="test", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(name, None)
    done = subprocess.run(
        [*launcher, str(short_sim.SCRIPT), *map(str, argv)],
        cwd=paths.ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done


def sequential_train(argv, monkeypatch) -> None:
    """``python train.py argv`` in this process (a single process: no torchrun variables), on the
    short simulation as :func:`run_train`."""
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")
    short_sim.use_short_sim(monkeypatch)
    assert short_sim.load_train().main([str(a) for a in argv]) == 0


def test_torchrun_all_clusters_equals_a_sequential_run(clustering_file, tmp_path, monkeypatch):
    common = ["--all-clusters", "--k", 2, "--clustering", clustering_file, "--iterations", 1, *CPU]
    parallel = run_train([*common, "--run-dir", tmp_path / "parallel"], nproc=WORLD)
    assert "train[rank 1]: members [1] of 2" in parallel.stdout + parallel.stderr
    sequential = tmp_path / "sequential"
    sequential_train([*common, "--run-dir", sequential], monkeypatch)
    manifest = json.loads((tmp_path / "parallel" / "policies" / "manifest.json").read_text())
    assert manifest == {"k": 2, "members": {"0": "cluster_0.pt", "1": "cluster_1.pt"}}
    for member in range(2):
        assert (tmp_path / "parallel" / "policies" / f"cluster_{member}.pt").is_file()
        got = read_checkpoint(tmp_path / "parallel" / f"cluster_{member}" / "model_0.pt")["model_state_dict"]
        want = read_checkpoint(sequential / f"cluster_{member}" / "model_0.pt")["model_state_dict"]
        assert got.keys() == want.keys()
        assert all(torch.equal(got[key], want[key]) for key in want), f"member {member} differs"


def test_torchrun_single_mode_is_data_parallel(tmp_path):
    run = tmp_path / "single"
    run_train(["--mode", "single", "--iterations", 1, "--run-dir", run, *CPU], nproc=WORLD)
    config = json.loads((run / "config.json").read_text())
    assert config["world_size"] == WORLD and config["env"]["seed"] == 1
    assert [p.name for p in run.glob("model_*.pt")] == ["model_0.pt"]
    assert len(list(run.glob("events.out.tfevents.*"))) == 1  # rank 0's writer only
    assert (run / "policy.pt").is_file() and (run / "policy_file.pt").is_file()
