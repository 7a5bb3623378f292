"""The study's budget tools (lease/budget): the plan, the checkpoint store's round trip,
the status on a fake store (hand-worked), a resume from a stored checkpoint, and the baselines'
unit trained together, resumed and taken apart (tiny CPU runs on the short simulation of
tests/short_sim.py)."""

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

from lease.budget import plan as budget_plan
from lease.budget.__main__ import main as budget_main
from lease.budget.plan import (
    BudgetError,
    Progress,
    baselines_apart,
    check_fraction,
    processes,
    study_plan,
    train_command,
    units,
)
from lease.budget.status import format_status, policy_header
from lease.budget.store import device_progress, pack_bytes, restore, save, unpack, unpack_bytes
from warpfall import paths
from warpfall.io import file_sha256

MEMBERS = [f"multi/cluster_{m}" for m in range(12)]
BASELINES = ["single_cluster_info", "single", "curriculum"]
MOTIVATING = ["motivating/single_j1", "motivating/single_j4"]


def clusters_json(path: Path, medium: int) -> Path:
    """A clusters.json with what the plan reads: ``medium`` members, large k = 4, small k = 52."""
    data = {
        "metadata": {"chosen_sizes": {"large": 4, "medium": medium, "small": 52}},
        "clusterings": {
            "4": {"highest_force_cluster": 3},
            str(medium): {"highest_force_cluster": 1},
            "52": {"highest_force_cluster": 17},
        },
    }
    path.write_text(json.dumps(data))
    return path


@pytest.fixture
def clusters(tmp_path):
    """The paper's sizes: 12 members (k = 12), large k = 4, small k = 52."""
    return clusters_json(tmp_path / "clusters.json", 12)


def test_plan_scales_every_budget_alike(clusters):
    full = {r.name: r for r in study_plan(1.0, clusters)}
    assert list(full) == [*MEMBERS, "t3_large", "t3_small", *MOTIVATING, *BASELINES]
    assert [full[n].iterations for n in full] == [300] * 12 + [300, 300] + [500] * 2 + [5200] * 3
    assert [full[n].curriculum_max_iterations for n in BASELINES] == [1200] * 3  # all three carry it
    assert full["t3_small"].flags[:4] == ("--cluster", "17", "--k", "52")
    quarter = {r.name: r for r in study_plan(0.25, clusters)}  # 75 : 1300 keeps 12 x 300 : 5200
    assert [quarter[n].iterations for n in quarter] == [75] * 12 + [75, 75] + [125] * 2 + [1300] * 3
    assert quarter["curriculum"].curriculum_max_iterations == 300  # 1200 / 4
    assert budget_plan.scaled(300, 0.45) == 135 and budget_plan.scaled(5, 0.5) == 3  # halves round up
    assert [u for u, _ in units(study_plan(1.0, clusters))] == [
        "members",
        "t3_large",
        "t3_small",
        "motivating",
        "baselines",
    ]
    # §IV-D's two in one simulation: one command starts and continues both
    motivating = [quarter[n] for n in MOTIVATING]
    for started in (False, True):
        assert " ".join(train_command(motivating, started)) == (
            "python train.py --motivating --iterations 125 --run-dir runs/motivating --policy-out "
            "runs/policies/motivating --save-interval 10 --clustering results/clusters.json "
            "--snapshots 0.25,0.5,0.75"
        )
    assert [r.policy for r in motivating] == ["motivating/single_j1.pt", "motivating/single_j4.pt"]
    for bad in (0.2, 1.5, float("nan")):
        with pytest.raises(BudgetError, match="--fraction"):
            check_fraction(bad)
    # the unit: the three in one simulation, the same command for a fresh start and a continuation
    together = [quarter[n] for n in BASELINES]
    for started in (False, True):
        assert " ".join(train_command(together, started)) == (
            "python train.py --baselines --iterations 1300 --curriculum-max-iterations 300 --run-dir runs "
            "--policy-out runs/policies --save-interval 10 --clustering results/clusters.json "
            "--snapshots 0.25,0.5,0.75"
        )
    # one baseline alone (where the three cannot go on together): its own start, or its resume
    resumed = train_command([full["single"]], started=True)
    assert resumed[2:6] == ["--resume", "runs/single", "--iterations", "5200"]
    assert " ".join(train_command([quarter["single"]], started=False)) == (
        "python train.py --mode single --curriculum-max-iterations 300 --iterations 1300 --run-dir "
        "runs/single --policy-out runs/policies/single.pt --save-interval 10 "
        "--clustering results/clusters.json --snapshots 0.25,0.5,0.75"
    )
    # another k: --baselines would name its run single_cluster_info_k2, so the three are units
    other = study_plan(1.0, clusters_json(clusters.parent / "k2.json", 2))
    assert [u for u, _ in units(other)] == ["members", "t3_large", "t3_small", "motivating", *BASELINES]
    assert train_command([other[6]], started=False)[2:4] == ["--mode", "single-cluster-info"]


def test_baselines_go_apart_only_where_baselines_cannot_continue_the_three(clusters):
    """--baselines starts the three anew or resumes them all at one checkpoint with the plan's cap;
    every other state trains each alone (hand-worked, s = 0.25: cap 300)."""
    plan = study_plan(0.25, clusters)
    runs = [r for r in plan if r.unit == "baselines"]
    new, done = Progress("new"), Progress("done", 1299)

    def at(last, cap=300):
        return Progress("started", last, cap)

    cases = [
        ([new, new, new], ""),
        ([at(99), at(99), at(99)], ""),
        ([at(99), at(99), Progress("started", 99, None)], ""),  # no stored cap known: not refused
        ([done, done, done], ""),
        ([at(99), new, new], "only single_cluster_info started"),  # a store of the one-by-one plan
        (
            [at(99), at(99), at(89)],
            "at different checkpoints (single_cluster_info 99, single 99, curriculum 89)",
        ),
        ([done, at(99), at(99)], "single_cluster_info finished"),  # not in runs/: --baselines retrains it
        ([at(99), at(99, 1200), at(99)], "stored --curriculum-max-iterations single 1200, not 300"),
        ([at(-1), at(-1), at(-1)], "a started run has no checkpoint"),
    ]
    for progress, why in cases:
        assert baselines_apart(runs, progress) == why, progress
    rest = {r.name: Progress("done", r.iterations - 1) for r in plan if r.unit != "baselines"}
    together = processes(plan, {**rest, **dict(zip(BASELINES, [at(99)] * 3, strict=True))})
    assert [(n, [r.name for r in rs], started) for n, rs, started in together] == [
        ("baselines", BASELINES, True)
    ]
    apart = processes(plan, {**rest, **dict(zip(BASELINES, [done, at(99), new], strict=True))})
    assert [(n, started) for n, _, started in apart] == [("single", True), ("curriculum", False)]
    assert " ".join(train_command(*apart[0][1:])) == (
        "python train.py --resume runs/single --iterations 1300 --save-interval 10 "
        "--policy-out runs/policies/single.pt --snapshots 0.25,0.5,0.75"
    )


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


def fake_policy(
    path: Path, iterations: int, num_envs: int = 4096, joint_torque: str | None = "total"
) -> None:
    """A policy file header of a run of ``iterations``; ``joint_torque`` None: a run saved before the
    total joint torque (its env record has no such key)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    env = {} if joint_torque is None else {"joint_torque": joint_torque}
    torch.save(
        {
            "format": "warpfall-policy",
            "actor_state_dict": {"actor.0.weight": torch.zeros(2, 2)},
            "iteration": iterations - 1,
            "run_config": {"train_args": {"num_envs": num_envs, "iterations": iterations}, "env": env},
        },
        path,
    )


def test_a_policy_of_the_legacy_damage_term_is_trained_anew(clusters, tmp_path):
    from lease.budget.status import run_status

    plan = {r.name: r for r in study_plan(1.0, clusters)}
    policies = tmp_path / "policies"
    fake_policy(policies / "single.pt", 5200, joint_torque=None)
    fake_policy(policies / "curriculum.pt", 5200)
    old = run_status(plan["single"], tmp_path / "store", policies)
    assert old.state == "new" and "'drive' joint term" in old.note
    assert run_status(plan["curriculum"], tmp_path / "store", policies).state == "done"


def fake_finished_study(policies: Path) -> None:
    """Every run of the s = 1 plan's policy file under ``policies``, at its full budget."""
    for name in MEMBERS:
        fake_policy(policies / f"{name}.pt", 300)
    for name in ("large", "small"):
        fake_policy(policies / "table_iii" / f"{name}.pt", 300)
    for name in MOTIVATING:
        fake_policy(policies / f"{name}.pt", 500)
    for name in BASELINES:
        fake_policy(policies / f"{name}.pt", 5200)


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
    assert manifest["runs"]["single"] == {
        "state": "stored",
        "iteration": 19,
        "iterations": 5200,
        "policy": "single.pt",
        "snapshots": {},
    }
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
    finished = json.loads((repo / "checkpoints" / "finished.json").read_text())
    assert finished == {"t3_large": {"iterations": 300, "fraction": 1.0}}  # the device has no policies/

    device = tmp_path / "device_runs"
    assert restore(repo / "checkpoints", device) == [
        "finished.json: 1 finished in earlier leases",
        "single: restored at iteration 19",
    ]
    assert json.loads((device / "study_finished.json").read_text()) == finished
    progress = device_progress(plan, device)  # what `commands` trains: not t3_large again
    assert progress["t3_large"] == Progress("done") and progress["single"].state == "started"
    assert (device / "single" / "model_19.pt").read_bytes() == (single / "model_19.pt").read_bytes()
    assert not (device / "single" / "model_9.pt").exists()
    for ev in single.glob("events.out.tfevents.*"):
        assert (device / "single" / ev.name).read_bytes() == ev.read_bytes()
    assert "kept" in restore(repo / "checkpoints", device)[1]  # a warm machine's runs/ is not replaced

    (single / "model_29.pt").write_bytes(b"later")  # the next call: only the latest stays in the store
    save(plan, runs, out, 1.0)
    unpack(out, repo)
    assert sorted(p.name for p in stored.glob("model_*")) == ["model_29.pt.bsz"]
    assert json.loads((repo / "checkpoints" / "finished.json").read_text()) == finished  # kept


def test_unpack_with_an_archive_keeps_what_it_replaces(clusters, tmp_path):
    """A retrained run's policy and training record replace the committed ones only after these
    moved to policies/<archive>/ and results/<archive>/training_runs/; a second replacement keeps
    the first archived version."""
    plan = study_plan(1.0, clusters)
    runs, out, repo = tmp_path / "runs", tmp_path / "out", tmp_path / "repo"
    fake_run(runs, "t3_large", 300, [290, 299], [1.0])
    fake_policy(runs / "policies" / "table_iii" / "large.pt", 300)
    old = repo / "policies" / "table_iii" / "large.pt"
    fake_policy(old, 75)
    record = repo / "results" / "training_runs" / "t3_large"
    record.mkdir(parents=True)
    (record / "config.json").write_text('{"old": true}')
    save(plan, runs, out, 1.0)
    lines = unpack(out, repo, archive="legacy")
    assert "policies/table_iii/large.pt: kept as policies/legacy/table_iii/large.pt" in lines
    assert policy_header(repo / "policies" / "legacy" / "table_iii" / "large.pt")["iteration"] == 74
    assert policy_header(old)["iteration"] == 299
    kept = repo / "results" / "legacy" / "training_runs" / "t3_large" / "config.json"
    assert json.loads(kept.read_text()) == {"old": True}
    assert json.loads((record / "config.json").read_text()) != {"old": True}
    unpack(out, repo, archive="legacy")  # again: the archive keeps the first version
    assert policy_header(repo / "policies" / "legacy" / "table_iii" / "large.pt")["iteration"] == 74


def store_run(store, name, it, total, rate, together=None, cap=None):
    """A stored run as ``unpack`` leaves it: checkpoint ``it`` of ``total``, ``rate`` s measured;
    ``together``: its config's ``concurrent`` members (trained by a unit), ``cap``: its stored
    ``curriculum_max_iterations``."""
    (store / name).mkdir(parents=True)
    config = {"train_args": {"iterations": total}}
    if cap is not None:
        config["train_args"]["curriculum_max_iterations"] = cap
    if together is not None:
        config["concurrent"] = {"members": together, "block": 0, "member": 0}
    (store / name / "config.json").write_text(json.dumps(config))
    (store / name / f"model_{it}.pt.bsz").write_bytes(pack_bytes(b"ckpt"))
    (store / name / "progress.json").write_text(json.dumps({"seconds_per_iteration": rate}))


def test_status_on_a_store_of_the_one_by_one_plan_hand_worked(clusters, tmp_path):
    """A store of the one-by-one plan: 12 members at 50 of 300 iterations, 0.5 s each measured:
    250 x 6 s = 25 min; single alone at 1000 of 5200, 2 s measured, the other two baselines new:
    --baselines cannot resume one and start two, so each goes alone: single 4200 x 2 s = 2 h 20 min,
    single_cluster_info and curriculum at the bench's 1.2 s (not its 2.5 s of the three together):
    5200 x 1.2 = 1 h 44 min each; t3_large done; t3_small new: 300 x 1.2 = 6 min; §IV-D's two new,
    in one simulation: 500 x 2 x 1.2 / 1.47 = 816.3 s = 14 min.
    In all 1500 + 8400 + 6240 + 6240 + 360 + 816.3 = 23556.3 s = 6 h 33 min, 43.6 calls of 540 s."""
    store, policies = tmp_path / "checkpoints", tmp_path / "policies"
    for name in MEMBERS:
        store_run(store, name, 49, 300, 0.5, together=12)
    store_run(store, "single", 999, 5200, 2.0)
    fake_policy(policies / "table_iii" / "large.pt", 300)
    fake_policy(policies / "single_cluster_info.pt", 161)  # a shorter run: trained anew
    bench = tmp_path / "bench.json"
    rows = [{"worlds": 1024, "ppo_iteration_s": 0.5}, {"worlds": 4096, "ppo_iteration_s": 1.2}]
    bench.write_text(json.dumps([rows[0], {**rows[1], "baselines_iteration_s": 2.5}]))
    text = format_status(study_plan(1.0, clusters), store, policies, bench, 1.0, "abc1234")
    assert "| multi/cluster_0 | member 0 | stored, unfinished | 50 / 300 | 0.50 |  |" in text
    assert "| members together | 12 x 4096 worlds, one simulation | | | 6.00 (measured) | 25 min |" in text
    assert (
        "| single | single, no cluster information | stored, unfinished | 1000 / 5200 | "
        "2.00 (measured) | 2 h 20 min |" in text
    )
    assert (
        "| single_cluster_info | single, cluster information | not started | 0 / 5200 | "
        "1.20 (bench) | 1 h 44 min |" in text
    )
    assert "| 0 / 5200 | 1.20 (bench) | 1 h 44 min |" in text.split("| curriculum |")[1]
    assert "| baselines together |" not in text
    assert (
        "- baselines: trained one by one (only single started): `train.py --baselines` cannot go on" in text
    )
    assert (
        "| t3_large | Table III large: k = 4, cluster 3 | done | 300 / 300 | 1.20 (bench) | 0 min |" in text
    )
    assert (
        "| t3_small | Table III small: k = 52, cluster 17 | not started | 0 / 300 | 1.20 (bench) | 6 min |"
        in text
    )
    assert "single_cluster_info.pt is from a run of 161 iterations: trained anew" in text
    assert (
        "next: members: iterations 50..299; t3_small: iterations 0..299; motivating: iterations 0..499 ..."
        in text
    )
    assert "| motivating together | 2 x 4096 worlds, one simulation | | | 1.63 (bench) | 14 min |" in text
    assert "GPU time left: 6 h 33 min (43.6 calls" in text
    assert "DEADLINE=$((S + 540)) FRACTION=1 bash scripts/gpu_train.sh abc1234 study" in text
    assert "--all-clusters --concurrent --iterations 300" in text  # the members come first


def test_status_counts_the_benchs_members_rate_hand_worked(clusters, tmp_path):
    """A bench with ``--members 12`` gives the members' rate itself: 300 x 6.5 s = 1950 s = 32 min
    (not 12 x 1.2 s / 1.47 = 9.80 s); a bench of 2 members is not the study's set: 9.80 s again."""
    store, policies = tmp_path / "checkpoints", tmp_path / "policies"
    bench = tmp_path / "bench.json"
    row = {"worlds": 4096, "ppo_iteration_s": 1.2, "members": 12, "members_iteration_s": 6.5}
    bench.write_text(json.dumps([row]))
    plan = study_plan(1.0, clusters)
    text = format_status(plan, store, policies, bench, 1.0, "abc1234")
    assert "| members together | 12 x 4096 worlds, one simulation | | | 6.50 (bench) | 32 min |" in text
    assert "members together 6.500 s (its members_iteration_s)" in text
    bench.write_text(json.dumps([{**row, "members": 2}]))
    text = format_status(plan, store, policies, bench, 1.0, "abc1234")
    assert "| members together | 12 x 4096 worlds, one simulation | | | 9.80 (bench) | 49 min |" in text
    assert "members together 1.47x faster than one by one" in text


def test_status_of_the_baselines_unit_hand_worked(clusters, tmp_path):
    """The three stored by --baselines at 1000 of 5200, 0.8 s each measured (their shares of one
    simulation): 4200 x 2.4 s = 2 h 48 min; no member stored: 12 x 1.2 s / 1.47 = 9.80 s per
    iteration, 300 x 9.80 = 2938.8 s = 49 min; t3_large and §IV-D done; t3_small 360 s. In all
    13378.8 s = 3 h 43 min; with the members and t3_small done 10080 s = 2 h 48 min, the baselines
    next. Not stored: the
    bench's 2.5 s of the three together, 5200 x 2.5 = 13000 s = 3 h 37 min, or without it 3 x 1.2 s,
    18720 s = 5 h 12 min. At different checkpoints each goes alone at the bench's 1.2 s (their shares
    are no lone rate): 4200 x 1.2 = 5040 s = 1 h 24 min, 4210 x 1.2 = 5052 s = 1 h 24 min."""
    store, policies = tmp_path / "checkpoints", tmp_path / "policies"
    for name in BASELINES:
        store_run(store, name, 999, 5200, 0.8, together=3, cap=1200)
    fake_policy(policies / "table_iii" / "large.pt", 300)
    for name in MOTIVATING:
        fake_policy(policies / f"{name}.pt", 500)
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.2}]))
    plan = study_plan(1.0, clusters)
    text = format_status(plan, store, policies, bench, 1.0, "abc1234")
    assert "| single | single, no cluster information | stored, unfinished | 1000 / 5200 | 0.80 |  |" in text
    assert (
        "| baselines together | 3 x 4096 worlds, one simulation | | | 2.40 (measured) | 2 h 48 min |" in text
    )
    assert "| members together | 12 x 4096 worlds, one simulation | | | 9.80 (bench) | 49 min |" in text
    assert (
        "next: members: iterations 0..299; t3_small: iterations 0..299; baselines: iterations 1000..5199\n"
        in text
    )
    assert "GPU time left: 3 h 43 min (24.8 calls" in text
    assert "the three baselines together 3 x 1.200 s (it has no baselines_iteration_s) per iteration" in text
    assert "Notes:" not in text
    assert "the last unit" not in text  # members and t3_small first: no evaluation yet

    for name in MEMBERS:
        fake_policy(policies / f"{name}.pt", 300)
    fake_policy(policies / "table_iii" / "small.pt", 300)
    text = format_status(plan, store, policies, bench, 1.0, "abc1234")
    assert "| members together | 12 x 4096 worlds, one simulation | | | 9.80 (bench) | 0 min |" in text
    assert "next: baselines: iterations 1000..5199\n" in text
    assert (
        "  its train.py command: python train.py --baselines --iterations 5200 --curriculum-max-iterations "
        "1200 --run-dir runs --policy-out runs/policies --save-interval 10 "
        "--clustering results/clusters.json --snapshots 0.25,0.5,0.75\n" in text
    )
    assert "GPU time left: 2 h 48 min (18.7 calls" in text
    assert "the last unit: after the boot, `python -m lease.device_tree slim study-evaluate`" in text
    assert "EVALUATE=20 before `bash`" in text

    shutil.rmtree(store)  # none stored: the bench's rate of the three together, else 3 x one run's
    bench.write_text(json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.2, "baselines_iteration_s": 2.5}]))
    text = format_status(plan, store, policies, bench, 1.0, "abc1234")
    assert "| baselines together | 3 x 4096 worlds, one simulation | | | 2.50 (bench) | 3 h 37 min |" in text
    assert "the three baselines together 2.500 s (its baselines_iteration_s) per iteration" in text
    bench.write_text(json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.2, "baselines_iteration_s": None}]))
    text = format_status(plan, store, policies, bench, 1.0, "abc1234")
    assert (
        "| baselines together | 3 x 4096 worlds, one simulation | | | 3.60 (3 x bench) | 5 h 12 min |" in text
    )

    for name, it in zip(BASELINES, (999, 999, 989), strict=True):  # e.g. one checkpoint lost
        store_run(store, name, it, 5200, 0.8, together=3, cap=1200)
    text = format_status(plan, store, policies, bench, 1.0, "abc1234")
    assert "| stored, unfinished | 1000 / 5200 | 1.20 (bench) | 1 h 24 min |" in text
    assert (
        "| stored, unfinished | 990 / 5200 | 1.20 (bench) | 1 h 24 min |" in text.split("| curriculum |")[1]
    )
    assert (
        "trained one by one (at different checkpoints (single_cluster_info 999, single 999, curriculum 989))"
        in text
    )
    assert (
        "next: single_cluster_info: iterations 1000..5199; single: iterations 1000..5199; curriculum:" in text
    )
    assert "its train.py command: python train.py --resume runs/single_cluster_info --iterations 5200" in text


def test_status_gives_the_training_mcf_trend_of_stored_runs_hand_worked(clusters, tmp_path):
    """A stored run's two leases of events (as ``save`` compresses them): Mcf 2000 - 10 i over
    iterations 0..49, then 1000 + 4 (i - 50) over 50..99. The last 50 are the second lease's, a
    line of slope +4 N / iteration without residual: mean 1000 + 4 x 24.5 = 1098 N, interval
    [+4, +4], rising. A stored run without events gets no line."""
    import lzma

    from torch.utils.tensorboard import SummaryWriter

    store, policies = tmp_path / "checkpoints", tmp_path / "policies"
    for name in BASELINES:
        store_run(store, name, 99, 5200, 0.8, together=3, cap=1200)
    for lease, (steps, mcf) in enumerate(
        [(range(50), lambda i: 2000 - 10 * i), (range(50, 100), lambda i: 1000 + 4 * (i - 50))]
    ):
        logdir = tmp_path / f"lease{lease}"
        with SummaryWriter(str(logdir)) as w:
            for i in steps:
                w.add_scalar("Episode/mcf", mcf(i), i)
        (event,) = logdir.glob("events.out.tfevents.*")
        (store / "single" / f"events.out.tfevents.{lease}.xz").write_bytes(lzma.compress(event.read_bytes()))
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.2}]))
    text = format_status(study_plan(1.0, clusters), store, policies, bench, 1.0, "abc1234")
    assert "- single: 1.098 kN over 50..99, +4.00 [+4.00, +4.00] N / iteration (rising)\n" in text
    assert "- curriculum:" not in text and "- single_cluster_info:" not in text


def test_status_cli_is_fast_and_needs_no_warp_or_torch(clusters, tmp_path):
    code = (
        "import sys; from lease.budget.__main__ import main; "
        f"main(['status', '--clustering', {str(clusters)!r}, '--store', {str(tmp_path)!r}]); "
        "assert 'warp' not in sys.modules and 'torch' not in sys.modules, 'imported'"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=paths.ROOT, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert "GPU time left:" in done.stdout and "multi/cluster_1" in done.stdout
    assert budget_main(["status", "--fraction", "0.1", "--clustering", str(clusters)]) == 2


@pytest.mark.usefixtures("short_sim")
def test_a_run_resumed_from_the_store_continues_as_from_its_own_checkpoint(clusters, tmp_path, monkeypatch):
    """1 iteration of a tiny CPU run (tests/short_sim.py), saved to the store, unpacked and restored
    elsewhere; both copies resumed for 1 more iteration give bit-identical networks, optimisers and
    logged losses.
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
    fake_run(runs, "t3_large", 75, [74], [1.0])  # finished at s = 0.25 in runs/: skipped
    fake_policy(runs / "policies" / "table_iii" / "large.pt", 75)
    runs.joinpath("study_finished.json").write_text(  # the members finished in an earlier lease
        json.dumps({name: {"iterations": 75, "fraction": 0.25} for name in MEMBERS})
    )
    argv = ["commands", "--fraction", "0.25", "--clustering", str(clusters), "--runs", str(runs)]
    assert budget_main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        "t3_small python train.py --cluster 17 --k 52 --iterations 75 --run-dir runs/t3_small --policy-out "
        "runs/policies/table_iii/small.pt --save-interval 10 --clustering results/clusters.json "
        "--snapshots 0.25,0.5,0.75",
        "motivating python train.py --motivating --iterations 125 --run-dir runs/motivating --policy-out "
        "runs/policies/motivating --save-interval 10 --clustering results/clusters.json "
        "--snapshots 0.25,0.5,0.75",
        "baselines python train.py --baselines --iterations 1300 --curriculum-max-iterations 300 --run-dir "
        "runs --policy-out runs/policies --save-interval 10 --clustering results/clusters.json "
        "--snapshots 0.25,0.5,0.75",
    ]
    assert budget_main([*argv[:2], "1", *argv[3:]]) == 0  # 75 iterations are not the 300 of s = 1
    assert capsys.readouterr().out.startswith("members python train.py --all-clusters --concurrent")

    fake_run(runs, "single", 1300, [9], [1.0])  # single started alone (the one-by-one plan)
    assert budget_main(argv) == 0
    out = capsys.readouterr()
    assert "commands: the baselines one by one: only single started" in out.err
    lines = out.out.splitlines()
    assert [line.split()[0] for line in lines] == [
        "t3_small",
        "motivating",
        "single_cluster_info",
        "single",
        "curriculum",
    ]
    assert lines[3] == (
        "single python train.py --resume runs/single --iterations 1300 --save-interval 10 "
        "--policy-out runs/policies/single.pt --snapshots 0.25,0.5,0.75"
    )
    assert "--mode curriculum --curriculum-max-iterations 300 --iterations 1300" in lines[4]


def _two_machines(tmp_path, monkeypatch):
    """``(train.py as a module, its CPU flags, here, device, the plan at s = 0.25)``: two folders
    that each hold results/clusters.json, for the plan's commands run on the CPU (4 worlds a run)."""
    import importlib.util

    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")
    spec = importlib.util.spec_from_file_location("train", paths.ROOT / "train.py")
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    cpu = ["--device", "cpu", "--num-envs", "4", "--mini-batch-size", "24"]
    here, device = tmp_path / "here", tmp_path / "device"
    for machine in (here, device):
        (machine / "results").mkdir(parents=True)
        shutil.copy2(paths.ROOT / "results" / "clusters.json", machine / "results" / "clusters.json")
    return train, cpu, here, device, study_plan(0.25, paths.ROOT / "results" / "clusters.json")


@pytest.mark.usefixtures("short_sim")
def test_the_baselines_unit_goes_on_together_across_leases_and_apart_where_it_must(
    tmp_path, monkeypatch, capsys
):
    """The plan's commands on the CPU (4 worlds a run, 1 iteration a call): the unit starts the three
    in runs/<name>; through the store to a fresh machine the same command resumes them together;
    with one a checkpoint behind, each is resumed alone until they stand together again; a run
    whose stored curriculum cap is not the plan's (a one-by-one start) is refused by --baselines,
    so the plan takes them apart."""
    import shlex

    train, cpu, here, device, plan = _two_machines(tmp_path, monkeypatch)

    def commands() -> tuple[dict[str, list[str]], str]:
        assert budget_main(["commands", "--fraction", "0.25"]) == 0
        out = capsys.readouterr()
        return {line.split()[0]: shlex.split(line)[1:] for line in out.out.splitlines()}, out.err

    def run(argv: list[str], iterations: int) -> str:
        code = train.main([*argv[2:], *cpu, "--iterations", str(iterations)])
        out = capsys.readouterr()
        assert code == 0, out.out + out.err
        return out.out + out.err

    monkeypatch.chdir(here)
    todo, _ = commands()
    first = todo["baselines"]
    out = run(first, 1)  # the first call, cut after iteration 0
    assert "3 baselines concurrently (single_cluster_info, single, curriculum)" in out
    save(plan, Path("runs"), tmp_path / "out", 0.25)
    unpack(tmp_path / "out", tmp_path / "repo")
    assert {
        n for n in BASELINES if (tmp_path / "repo" / "checkpoints" / n / "model_0.pt.bsz").is_file()
    } == set(BASELINES)

    monkeypatch.chdir(device)  # the next lease: a fresh machine
    restore(tmp_path / "repo" / "checkpoints", Path("runs"))
    todo, why = commands()
    assert why == "" and todo["baselines"] == first  # a continuation is the same command
    out = run(todo["baselines"], 2)
    assert "3 baselines concurrently" in out and "iterations 1..1" in out
    for name in BASELINES:
        config = json.loads(Path("runs", name, "config.json").read_text())
        assert config["concurrent"] == {
            "members": 3,
            "block": BASELINES.index(name),
            "member": BASELINES.index(name),
        }
        assert Path("runs", name, "model_1.pt").is_file()

    Path("runs/curriculum/model_1.pt").unlink()  # one a checkpoint behind: each goes alone
    todo, why = commands()
    assert "at different checkpoints (single_cluster_info 1, single 1, curriculum 0)" in why
    assert "baselines" not in todo and todo["curriculum"][2:4] == ["--resume", "runs/curriculum"]
    run(todo["curriculum"], 2)
    todo, why = commands()
    assert why == "" and "baselines" in todo  # together again

    config = json.loads(Path("runs/single/config.json").read_text())
    config["train_args"]["curriculum_max_iterations"] = 1200  # as the one-by-one plan started it
    Path("runs/single/config.json").write_text(json.dumps(config))
    code = train.main([*todo["baselines"][2:], *cpu, "--iterations", "3"])
    assert code == 2 and "--curriculum-max-iterations 300 (stored: 1200)" in capsys.readouterr().err
    todo, why = commands()
    assert "stored --curriculum-max-iterations single 1200, not 300" in why
    assert [n for n in todo if n in BASELINES] == BASELINES


@pytest.mark.usefixtures("short_sim")
def test_the_motivating_unit_goes_through_the_store_to_another_machine(tmp_path, monkeypatch, capsys):
    """§IV-D's unit on the CPU (4 worlds a run): its command starts single_j1 and single_j4 in one
    simulation under runs/motivating; stored and restored on a fresh machine, the same command
    continues both from their checkpoint."""
    import shlex

    train, cpu, here, device, plan = _two_machines(tmp_path, monkeypatch)
    finished = {name: {"iterations": 75, "fraction": 0.25} for name in [*MEMBERS, "t3_large", "t3_small"]}

    def motivating_command() -> list[str]:
        Path("runs").mkdir(exist_ok=True)
        Path("runs/study_finished.json").write_text(json.dumps(finished))  # the units before it
        assert budget_main(["commands", "--fraction", "0.25"]) == 0
        first = capsys.readouterr().out.splitlines()[0]
        assert first.split()[0] == "motivating"
        return shlex.split(first)[1:]

    def run(argv: list[str], iterations: int) -> None:
        code = train.main([*argv[2:], *cpu, "--iterations", str(iterations)])
        out = capsys.readouterr()
        assert code == 0, out.out + out.err

    monkeypatch.chdir(here)
    first = motivating_command()
    run(first, 1)
    assert {p.name for p in Path("runs/motivating").iterdir()} >= {"single_j1", "single_j4"}
    save(plan, Path("runs"), tmp_path / "out", 0.25)
    unpack(tmp_path / "out", tmp_path / "repo")
    for name in MOTIVATING:
        assert (tmp_path / "repo" / "checkpoints" / name / "model_0.pt.bsz").is_file()

    monkeypatch.chdir(device)  # the next lease: a fresh machine
    restore(tmp_path / "repo" / "checkpoints", Path("runs"))
    assert motivating_command() == first  # a continuation is the same command
    run(first, 2)
    for name in MOTIVATING:
        assert Path("runs", name, "model_1.pt").is_file()
        assert json.loads(Path("runs", name, "config.json").read_text())["train_args"]["motivating"] is False


def test_status_says_whether_a_kernel_cache_is_there_to_carry(clusters, tmp_path):
    """The next-call section names the carried kernel cache: its parts and size, or how to build it."""
    store, policies, bench = tmp_path / "checkpoints", tmp_path / "policies", tmp_path / "bench.json"
    bench.write_text(json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.2}]))
    plan, kcache = study_plan(1.0, clusters), tmp_path / ".kcache"
    text = format_status(plan, store, policies, bench, 1.0, "abc1234", kcache)
    assert f"kernel cache: none in {kcache}/; build it here" in text
    assert f"python -m lease.kernel_cache build {kcache}" in text
    kcache.mkdir()
    (kcache / "kcache.tgz.part0").write_bytes(b"x" * 2**20)
    (kcache / "kcache.tgz.part1").write_bytes(b"x" * 2**19)
    text = format_status(plan, store, policies, bench, 1.0, "abc1234", kcache)
    assert f"kernel cache: 2 part(s), 1.5 MiB in {kcache}/: carry it in the call" in text
    assert "kernel cache" not in format_status(plan, store, policies, bench, 1.0, "abc1234")


def test_status_once_every_run_is_done_gives_the_evaluation_call(clusters, tmp_path):
    """Every run's policy at its full budget and no store: no next training call, but the
    evaluation's: the tree to slim, the call with the commit, the kernel cache to carry."""
    store, policies, bench = tmp_path / "checkpoints", tmp_path / "policies", tmp_path / "bench.json"
    bench.write_text(json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.2}]))
    fake_finished_study(policies)
    kcache = tmp_path / ".kcache"
    kcache.mkdir()
    (kcache / "kcache.tgz.part0").write_bytes(b"x" * 2**20)
    text = format_status(study_plan(1.0, clusters), store, policies, bench, 1.0, "abc1234", kcache)
    assert "stored, unfinished" not in text and "next call (trains" not in text
    assert "every run is done: the next call evaluates them" in text
    assert "  here: python -m lease.device_tree slim evaluate\n" in text
    assert "  call: source .devpkg/boot.sh; bash scripts/gpu_train.sh abc1234 evaluate 20\n" in text
    assert f"kernel cache: 1 part(s), 1.0 MiB in {kcache}/: carry it in the call" in text


def test_status_once_evaluated_names_the_tables_and_what_is_stale(clusters, tmp_path):
    """With every run done, ``results`` decides: each of the `evaluate` stage's six tables present
    at 20 episodes per pose with the committed policy files' SHA-256 -> "evaluated" and the report
    command; a table at 10 episodes, of a replaced file or missing -> the evaluation call, naming it."""
    store, policies, bench = tmp_path / "checkpoints", tmp_path / "policies", tmp_path / "bench.json"
    results = tmp_path / "results"
    bench.write_text(json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.2}]))
    fake_finished_study(policies)

    def meta(rel: str, source: str, episodes: int = 20, digest: str | None = None) -> None:
        (results / rel).parent.mkdir(parents=True, exist_ok=True)
        sha = digest or file_sha256(policies / source)
        doc = {
            "command": f"evaluate {rel}",
            "commit": "c0ffee1",
            "device_name": "GPU X",
            "date_utc": "D",
            "episodes": episodes,
            "sources": {"m": [f"runs/policies/{source}"]},
            "sources_sha256": {"m": [sha]},
        }
        (results / rel).write_text(json.dumps(doc))

    def status() -> str:
        return format_status(study_plan(1.0, clusters), store, policies, bench, 1.0, "abc1234", None, results)

    text = status()  # nothing evaluated yet: all six named
    assert "every run is done: the next call evaluates them" in text
    assert "not yet evaluated: Table IV (no table_iv.meta.json), Table III, large (no " in text
    assert "§IV-D, four joints (no motivating/j4/table_iv.meta.json)\n" in text
    meta("table_iv.meta.json", "single.pt")
    for group in ("large", "medium", "small"):
        meta(f"table_iii_{group}.meta.json", "table_iii/large.pt")
    meta("motivating/j1/table_iv.meta.json", "motivating/single_j1.pt")
    meta("motivating/j4/table_iv.meta.json", "motivating/single_j4.pt", episodes=10)
    text = status()
    assert "not yet evaluated: §IV-D, four joints (10 episodes per pose)\n" in text
    meta("motivating/j4/table_iv.meta.json", "motivating/single_j4.pt", digest="0" * 64)
    assert "not yet evaluated: §IV-D, four joints (of other policy files)\n" in status()
    meta("motivating/j4/table_iv.meta.json", "motivating/single_j4.pt")
    text = status()
    assert (
        "every run is done and evaluated: Tables IV and III and §IV-D of the committed policies at 20 "
        in text
    )
    assert "(evaluate table_iv.meta.json at c0ffee1 on GPU X, D)" in text
    assert f"  here: python scripts/make_report.py --runs {results}/training_runs --results {results}" in text
    assert "gpu_train.sh abc1234 evaluate" not in text
    # a table whose policy file is not under policies/ (here: no table_iii/medium.pt) is not of them
    meta("table_iii_medium.meta.json", "table_iii/large.pt")
    doc = json.loads((results / "table_iii_medium.meta.json").read_text())
    doc["sources"]["m"] = ["runs/policies/table_iii/medium.pt"]
    (results / "table_iii_medium.meta.json").write_text(json.dumps(doc))
    assert "not yet evaluated: Table III, medium (of other policy files)\n" in status()
