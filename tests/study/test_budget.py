"""The study's budget tools (warpfall/study/budget): the plan, the checkpoint store's round trip,
the status on a fake store (hand-worked), and a resume from a stored checkpoint (a tiny CPU run)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.tensorboard import SummaryWriter

from warpfall import paths
from warpfall.study.budget import plan as budget_plan
from warpfall.study.budget.__main__ import main as budget_main
from warpfall.study.budget.plan import BudgetError, check_fraction, study_plan, train_command, units
from warpfall.study.budget.status import format_status, policy_header
from warpfall.study.budget.store import pack_bytes, restore, save, unpack, unpack_bytes


@pytest.fixture
def clusters(tmp_path):
    """A clusters.json with what the plan reads: 2 members (k = 2), large k = 4, small k = 52."""
    path = tmp_path / "clusters.json"
    data = {
        "metadata": {"chosen_sizes": {"large": 4, "medium": 2, "small": 52}},
        "clusterings": {
            "4": {"highest_force_cluster": 3},
            "2": {"highest_force_cluster": 1},
            "52": {"highest_force_cluster": 17},
        },
    }
    path.write_text(json.dumps(data))
    return path


def test_plan_scales_every_budget_alike(clusters):
    full = {r.name: r for r in study_plan(1.0, clusters)}
    assert list(full) == [
        "multi/cluster_0",
        "multi/cluster_1",
        "single_cluster_info",
        "single",
        "curriculum",
        "t3_large",
        "t3_small",
    ]
    assert [full[n].iterations for n in full] == [300, 300, 5200, 5200, 5200, 300, 300]
    assert (
        full["curriculum"].flags[full["curriculum"].flags.index("--curriculum-max-iterations") + 1] == "1200"
    )
    assert full["t3_small"].flags[:4] == ("--cluster", "17", "--k", "52")
    quarter = {r.name: r for r in study_plan(0.25, clusters)}  # 75 : 1300 keeps 2 x 300 : 5200
    assert [quarter[n].iterations for n in quarter] == [75, 75, 1300, 1300, 1300, 75, 75]
    assert "300" in quarter["curriculum"].flags  # 1200 / 4
    assert budget_plan.scaled(300, 0.45) == 135 and budget_plan.scaled(5, 0.5) == 3  # halves round up
    assert [u for u, _ in units(study_plan(1.0, clusters))][:2] == ["members", "single_cluster_info"]
    for bad in (0.2, 1.5, float("nan")):
        with pytest.raises(BudgetError, match="--fraction"):
            check_fraction(bad)
    resumed = train_command([full["single"]], started=True)
    assert resumed[2:6] == ["--resume", "runs/single", "--iterations", "5200"]
    assert train_command([full["single"]], started=False)[2:4] == ["--mode", "single"]


def test_packed_checkpoint_round_trip_and_corruption():
    rng = np.random.default_rng(0)
    weights = rng.normal(0, 0.05, 100_001).astype(np.float32).tobytes() + b"xyz"  # not a multiple of 4
    packed = pack_bytes(weights)
    assert unpack_bytes(packed) == weights
    assert len(packed) < 0.95 * len(weights)  # the exponent plane compresses
    broken = bytearray(packed)
    broken[-100] ^= 0xFF
    with pytest.raises(BudgetError, match="corrupt|SHA-256"):
        unpack_bytes(bytes(broken), "model_9.pt.bsz")
    with pytest.raises(BudgetError, match="not a packed checkpoint"):
        unpack_bytes(b"PK\x03\x04" + weights[:100])


def fake_run(runs: Path, name: str, iterations: int, checkpoints: list[int], rates: list[float]) -> Path:
    """A run folder as train.py leaves it: config.json, model_<it>.pt (random bytes), events with
    ``Perf/collection_s`` = 0.75 rate and ``Perf/learning_s`` = 0.25 rate per iteration."""
    folder = runs / name
    folder.mkdir(parents=True)
    config = {
        "train_args": {"iterations": iterations, "num_envs": 4096},
        "provenance": {"device_name": "H100"},
    }
    (folder / "config.json").write_text(json.dumps(config))
    for it in checkpoints:
        (folder / f"model_{it}.pt").write_bytes(np.random.default_rng(it).bytes(4000))
    writer = SummaryWriter(log_dir=str(folder))
    for step, rate in enumerate(rates):
        writer.add_scalar("Perf/collection_s", 0.75 * rate, step)
        writer.add_scalar("Perf/learning_s", 0.25 * rate, step)
    writer.close()
    return folder


def fake_policy(path: Path, iterations: int, num_envs: int = 4096) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "format": "warpfall-policy",
            "actor_state_dict": {"actor.0.weight": torch.zeros(2, 2)},
            "iteration": iterations - 1,
            "run_config": {"train_args": {"num_envs": num_envs, "iterations": iterations}},
        },
        path,
    )


def test_save_unpack_restore_keeps_only_the_latest_checkpoint(clusters, tmp_path):
    plan = study_plan(1.0, clusters)
    runs, out, repo = tmp_path / "runs", tmp_path / "out", tmp_path / "repo"
    # single: unfinished, checkpoints 9 and 19; rates 1..30 s: the last 20 iterations average 20.5 s
    single = fake_run(runs, "single", 5200, [9, 19], [float(i) for i in range(1, 31)])
    fake_run(runs, "t3_large", 300, [290, 299], [1.0])  # finished: its final checkpoint and policy file
    fake_policy(runs / "policies" / "table_iii" / "large.pt", 300)
    (repo / "checkpoints" / "t3_large").mkdir(parents=True)  # the store held it while unfinished
    (repo / "checkpoints" / "t3_large" / "config.json").write_text("{}")
    (runs / "logs").mkdir()
    (runs / "logs" / "single.log").write_text("train: single ...\n")

    manifest = save(plan, runs, out, 1.0)
    assert manifest["runs"]["single"] == {"state": "stored", "iteration": 19, "iterations": 5200}
    assert manifest["runs"]["t3_large"]["state"] == "finished"
    assert manifest["runs"]["curriculum"]["state"] == "absent"
    assert [p["runs"] for p in manifest["parts"]] == [["single"]]

    lines = unpack(out, repo, medium_cluster=None)
    assert "single: stored (20 iterations)" in lines and "t3_large: finished (300 iterations)" in lines
    stored = repo / "checkpoints" / "single"
    assert sorted(p.name for p in stored.iterdir() if "tfevents" not in p.name) == [
        "config.json",
        "model_19.pt.bsz",
        "progress.json",
    ]
    progress = json.loads((stored / "progress.json").read_text())
    assert progress["iterations_reached"] == 20 and progress["device"] == "H100"
    assert progress["seconds_per_iteration"] == pytest.approx(20.5)  # mean of 11..30
    assert not (repo / "checkpoints" / "t3_large").exists()  # done: out of the store
    assert policy_header(repo / "policies" / "table_iii" / "large.pt")["iteration"] == 299
    assert (repo / "results" / "training_runs" / "t3_large" / "config.json").is_file()
    assert (repo / "results" / "training_runs" / "logs" / "single.log").is_file()

    device = tmp_path / "device_runs"
    assert restore(repo / "checkpoints", device) == ["single: restored at iteration 19"]
    assert (device / "single" / "model_19.pt").read_bytes() == (single / "model_19.pt").read_bytes()
    assert not (device / "single" / "model_9.pt").exists()
    for ev in single.glob("events.out.tfevents.*"):
        assert (device / "single" / ev.name).read_bytes() == ev.read_bytes()
    assert "kept" in restore(repo / "checkpoints", device)[0]  # a warm machine's runs/ is not replaced

    (single / "model_29.pt").write_bytes(b"later")  # the next call: only the latest stays in the store
    save(plan, runs, out, 1.0)
    unpack(out, repo)
    assert sorted(p.name for p in stored.glob("model_*")) == ["model_29.pt.bsz"]


def test_status_on_a_fake_store_hand_worked(clusters, tmp_path):
    """2 members stored at 50 of 300 iterations, 3 s each measured: 250 x 6 s = 25 min; single stored
    at 1000 of 5200, 2 s measured: 4200 x 2 s = 2 h 20 min; single_cluster_info and curriculum new at
    the bench's 1.2 s: 5200 x 1.2 = 1 h 44 min each; t3_large done; t3_small new: 300 x 1.2 = 6 min.
    In all 1500 + 8400 + 6240 + 6240 + 360 = 22740 s = 6 h 19 min."""
    store, policies = tmp_path / "checkpoints", tmp_path / "policies"
    for name, it, total, rate in (
        ("multi/cluster_0", 49, 300, 3.0),
        ("multi/cluster_1", 49, 300, 3.0),
        ("single", 999, 5200, 2.0),
    ):
        (store / name).mkdir(parents=True)
        (store / name / "config.json").write_text(json.dumps({"train_args": {"iterations": total}}))
        (store / name / f"model_{it}.pt.bsz").write_bytes(pack_bytes(b"ckpt"))
        (store / name / "progress.json").write_text(json.dumps({"seconds_per_iteration": rate}))
    fake_policy(policies / "table_iii" / "large.pt", 300)
    fake_policy(policies / "single_cluster_info.pt", 161)  # a shorter run: trained anew
    bench = tmp_path / "bench.json"
    bench.write_text(
        json.dumps([{"worlds": 1024, "ppo_iteration_s": 0.5}, {"worlds": 4096, "ppo_iteration_s": 1.2}])
    )
    text = format_status(study_plan(1.0, clusters), store, policies, bench, 1.0, "abc1234")
    assert "| multi/cluster_0 | member 0 | stored, unfinished | 50 / 300 | 3.00 |  |" in text
    assert "| members together | 2 x 4096 worlds, one simulation | | | 6.00 (measured) | 25 min |" in text
    assert (
        "| single | single, no cluster information | stored, unfinished | 1000 / 5200 | "
        "2.00 (measured) | 2 h 20 min |" in text
    )
    assert (
        "| single_cluster_info | single, cluster information | not started | 0 / 5200 | "
        "1.20 (bench) | 1 h 44 min |" in text
    )
    assert (
        "| t3_large | Table III large: k = 4, cluster 3 | done | 300 / 300 | 1.20 (bench) | 0 min |" in text
    )
    assert (
        "| t3_small | Table III small: k = 52, cluster 17 | not started | 0 / 300 | 1.20 (bench) | 6 min |"
        in text
    )
    assert "single_cluster_info.pt is from a run of 161 iterations: trained anew" in text
    assert "GPU time left: 6 h 19 min" in text
    assert "DEADLINE=$((S + 540)) FRACTION=1 bash scripts/gpu_train.sh abc1234 study" in text
    assert "--all-clusters --concurrent --iterations 300" in text  # the members come first

    shutil.rmtree(store / "multi")  # no member stored: 2 x 1.2 s / 1.47 (one simulation) per iteration
    text = format_status(study_plan(1.0, clusters), store, policies, bench, 1.0, "abc1234")
    assert "| members together | 2 x 4096 worlds, one simulation | | | 1.63 (bench) | 8 min |" in text


def test_status_cli_is_fast_and_needs_no_warp_or_torch(clusters, tmp_path):
    code = (
        "import sys; from warpfall.study.budget.__main__ import main; "
        f"main(['status', '--clustering', {str(clusters)!r}, '--store', {str(tmp_path)!r}]); "
        "assert 'warp' not in sys.modules and 'torch' not in sys.modules, 'imported'"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=paths.ROOT, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert "GPU time left:" in done.stdout and "multi/cluster_1" in done.stdout
    assert budget_main(["status", "--fraction", "0.1", "--clustering", str(clusters)]) == 2


def test_a_run_resumed_from_the_store_continues_as_from_its_own_checkpoint(clusters, tmp_path, monkeypatch):
    """1 iteration of a tiny CPU run, saved to the store, unpacked and restored elsewhere; both
    copies resumed for 1 more iteration give bit-identical networks, optimisers and logged losses.
    (Against 2 iterations straight the worlds differ: FallEnv restarts its episodes on resume, with
    seed + iteration; the runner's exact continuation is tests/ppo/test_ppo_resume.py's.)"""
    import importlib.util

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from warpfall.ppo import read_checkpoint

    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")
    spec = importlib.util.spec_from_file_location("train", paths.ROOT / "train.py")
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    cpu = ["--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]
    runs, repo, device = tmp_path / "runs", tmp_path / "repo", tmp_path / "device"
    assert train.main(["--mode", "single", "--iterations", "1", "--run-dir", str(runs / "single"), *cpu]) == 0
    save(study_plan(1.0, clusters), runs, tmp_path / "out", 1.0)
    unpack(tmp_path / "out", repo)
    restore(repo / "checkpoints", device)
    for run in (runs / "single", device / "single"):
        assert train.main(["--resume", str(run), "--iterations", "2"]) == 0
    a, b = (read_checkpoint(r / "single" / "model_1.pt") for r in (runs, device))
    assert a["iteration"] == b["iteration"] == 1
    for key in ("model_state_dict", "optimizer_state_dict"):
        flat_a, flat_b = _flatten(a[key]), _flatten(b[key])
        assert flat_a.keys() == flat_b.keys()
        for name in flat_a:
            assert torch.equal(torch.as_tensor(flat_a[name]), torch.as_tensor(flat_b[name])), (key, name)
    assert "obs_normalizer.count" in _flatten(a["model_state_dict"])  # the normalisers are compared too
    assert torch.equal(a["rng_state"]["torch"], b["rng_state"]["torch"])
    logged = []
    for r in (runs, device):
        acc = EventAccumulator(str(r / "single"))
        acc.Reload()
        logged.append(
            {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in ("Loss/value", "Loss/surrogate")}
        )
    assert logged[0] == logged[1] and [s for s, _ in logged[0]["Loss/value"]] == [0, 1]


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        elif isinstance(v, (torch.Tensor, int, float)):
            out[f"{prefix}{k}"] = v
    return out


def test_commands_skip_finished_units_and_resume_started_ones(clusters, tmp_path, capsys):
    runs = tmp_path / "runs"
    fake_run(runs, "single", 1300, [9], [1.0])  # started: resumed with the plan's total
    fake_run(runs, "t3_large", 75, [74], [1.0])  # finished at s = 0.25: skipped
    fake_policy(runs / "policies" / "table_iii" / "large.pt", 75)
    argv = ["commands", "--fraction", "0.25", "--clustering", str(clusters), "--runs", str(runs)]
    assert budget_main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == [
        "members",
        "single_cluster_info",
        "single",
        "curriculum",
        "t3_small",
    ]
    assert lines[2] == (
        "single python train.py --resume runs/single --iterations 1300 --save-interval 10 "
        "--policy-out runs/policies/single.pt"
    )
    assert "--mode curriculum --curriculum-max-iterations 300 --iterations 1300" in lines[3]
