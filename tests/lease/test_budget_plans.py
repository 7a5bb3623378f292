"""The extra plans of the budget tools (lease/budget/plans.py): a regime's and a seed's members and
single policy, their names, flags and budgets (hand-checked at s = 0.25: 75 and 1300), the student
plan's four runs and the fine-tune's wait for its student (kept in the store until it starts), bad
names refused, and a regime plan's save -> unpack -> restore that leaves the nominal study's store
alone. Fake runs: no training."""

from __future__ import annotations

import io
import json
import shutil
import tarfile
from pathlib import Path

import pytest
from test_budget import clusters_json, fake_policy, fake_run

from lease.budget.__main__ import main as budget_main
from lease.budget.plan import BudgetError, Progress, processes, study_plan, train_command, units
from lease.budget.plans import parse_plan
from lease.budget.status import format_status
from lease.budget.store import device_progress, restore, save, unpack

REGIME = "regimes/coupled_ball/"
REGIME_MEMBERS = [f"{REGIME}multi/cluster_{m}" for m in range(12)]


@pytest.fixture
def repo(tmp_path, monkeypatch):
    """A repository with the nominal clustering (k = 12) and coupled_ball's (k = 3), as cwd."""
    (tmp_path / "results" / "regimes" / "coupled_ball").mkdir(parents=True)
    clusters_json(tmp_path / "results" / "clusters.json", 12)
    clusters_json(tmp_path / "results" / "regimes" / "coupled_ball" / "clusters.json", 12)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_a_regime_plan_is_its_members_and_single_policy_at_the_scaled_budget(repo):
    plan = parse_plan("regime:coupled_ball").runs(0.25)
    assert [r.name for r in plan] == [*REGIME_MEMBERS, f"{REGIME}single"]
    assert [r.iterations for r in plan] == [75] * 12 + [1300]  # round(300 / 4), round(5200 / 4)
    assert [r.policy for r in plan[:2]] == [f"{REGIME}multi/cluster_0.pt", f"{REGIME}multi/cluster_1.pt"]
    assert plan[-1].policy == f"{REGIME}single.pt"
    assert [u for u, _ in units(plan)] == ["members", f"{REGIME}single"]
    members = " ".join(train_command(plan[:12], started=True))
    assert members == (
        "python train.py --all-clusters --concurrent --iterations 75 "
        "--run-dir runs/regimes/coupled_ball/multi --policy-out runs/policies/regimes/coupled_ball/multi "
        "--save-interval 10 --clustering "
        "results/regimes/coupled_ball/clusters.json --snapshots 0.25,0.5,0.75 --regime coupled_ball"
    )
    assert " ".join(train_command([plan[-1]], started=False)) == (
        "python train.py --mode single --iterations 1300 --run-dir runs/regimes/coupled_ball/single "
        "--policy-out runs/policies/regimes/coupled_ball/single.pt --save-interval 10 --clustering "
        "results/regimes/coupled_ball/clusters.json --snapshots 0.25,0.5,0.75 --regime coupled_ball"
    )
    # a resume reads the regime from the stored config.json: the plan's total, its policy file
    assert " ".join(train_command([plan[-1]], started=True)) == (
        "python train.py --resume runs/regimes/coupled_ball/single --iterations 1300 --save-interval 10 "
        "--policy-out runs/policies/regimes/coupled_ball/single.pt --snapshots 0.25,0.5,0.75"
    )
    assert [
        r.iterations for r in parse_plan("regime:push").runs(1.0, repo / "results" / "clusters.json")
    ] == ([300] * 12 + [5200])
    # the study's plan is today's (tests/lease/test_budget.py checks it in full)
    assert parse_plan("study").runs(0.25) == study_plan(0.25, Path("results/clusters.json"))


def test_a_seed_plan_trains_with_its_seed_on_the_nominal_clustering(repo, capsys):
    plan = parse_plan("seed:2").runs(0.25)
    assert [r.name for r in plan] == [
        *(f"seeds/seed2/multi/cluster_{m}" for m in range(12)),
        "seeds/seed2/single",
    ]
    assert [r.iterations for r in plan] == [75] * 12 + [1300]
    for run in (plan[0], plan[-1]):
        flags = " ".join(run.flags)
        assert "--clustering results/clusters.json" in flags and flags.endswith("--seed 2")
        assert "--regime" not in flags
    assert "--run-dir runs/seeds/seed2/single --policy-out runs/policies/seeds/seed2/single.pt" in " ".join(
        plan[-1].flags
    )
    assert budget_main(["commands", "--fraction", "0.25", "--plan", "seed:3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == ["seeds_seed3_members", "seeds_seed3_single"]
    assert "--run-dir runs/seeds/seed3/multi" in lines[0] and lines[0].endswith("--seed 3")


@pytest.mark.parametrize(
    "name, why",
    [
        ("regime:nominal", "the nominal regime is the study itself"),
        ("regime:windy", "accepted: study, regime:coupled_ball, regime:weak_arms, regime:push, seed:<N>"),
        ("students", "seed:<N> (an integer other than 1), student"),
        ("student:robust", ", student"),
        ("seed:1", "seed 1 is the study's own"),
        ("seed:two", "an integer other than 1"),
        ("seeds:2", "accepted:"),
        ("", "accepted:"),
    ],
)
def test_bad_plan_names_are_refused_naming_the_accepted_ones(repo, capsys, name, why):
    with pytest.raises(BudgetError, match=f"--plan {name!r} is not a plan") as err:
        parse_plan(name)
    assert why in str(err.value)
    assert budget_main(["commands", "--fraction", "0.25", "--plan", name]) == 2
    assert why in capsys.readouterr().err


def test_a_regime_without_its_clustering_names_the_call_that_makes_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(
        BudgetError, match=r"no clustering of regime weak_arms here yet.*PLAN=regime:weak_arms"
    ):
        parse_plan("regime:weak_arms").runs(0.25)


def members_finished(runs: Path, prefix: str, its: int) -> None:
    """The 12 members of ``prefix`` finished on the device: checkpoints, policy files, manifest."""
    for m in range(12):
        fake_run(runs, f"{prefix}multi/cluster_{m}", its, [its - 1], [1.0])
        fake_policy(runs / "policies" / f"{prefix}multi" / f"cluster_{m}.pt", its)
    (runs / "policies" / f"{prefix}multi" / "manifest.json").write_text('{"members": 12}')


def test_a_regime_plan_round_trip_leaves_the_nominal_store_alone(repo, tmp_path):
    regime = parse_plan("regime:coupled_ball")
    study, plan = parse_plan("study"), regime.runs(0.25)
    # the nominal study's store here: single stored, t3_large finished in an earlier lease
    device, out = tmp_path / "device", tmp_path / "out"
    fake_run(device, "single", 1300, [99], [1.0])
    save(study.runs(0.25), device, out, 0.25)
    unpack(out, repo)
    (repo / "checkpoints" / "finished.json").write_text(
        json.dumps({"t3_large": {"iterations": 75, "fraction": 0.25}})
    )
    nominal = {p: p.read_bytes() for p in (repo / "checkpoints" / "single").iterdir()}
    finished = json.loads((repo / "checkpoints" / "finished.json").read_text())

    # the regime's call: members finished, single at iteration 49; the nominal run is there too
    members_finished(device, REGIME, 75)
    fake_run(device, f"{REGIME}single", 1300, [49], [1.0])
    (device / "logs").mkdir()
    for log in ("members.log", "regimes_coupled_ball_members.log", "regimes_coupled_ball_single.log"):
        (device / "logs" / log).write_text(log)
    out2 = tmp_path / "out2"
    out2.mkdir()
    (out2 / "regime_coupled_ball_freefall.tgz").write_bytes(b"x" * 1000)  # counted, kept
    manifest = save(plan, device, out2, 0.25, regime)
    assert manifest["plan"] == "regime:coupled_ball" and list(manifest["runs"]) == [r.name for r in plan]
    assert [p["runs"] for p in manifest["parts"]] == [[f"{REGIME}single"]]
    with tarfile.open(fileobj=io.BytesIO((out2 / "done.tgz").read_bytes())) as tar:
        names = set(tar.getnames())
    assert f"policies/{REGIME}multi/manifest.json" in names and "policies/multi/manifest.json" not in names
    assert {n for n in names if n.startswith("logs/")} == {
        "logs/regimes_coupled_ball_members.log",
        "logs/regimes_coupled_ball_single.log",
    }

    lines = unpack(out2, repo, medium_cluster=1)  # no Table III copy for a regime's members
    assert f"{REGIME}single: stored (50 iterations)" in lines
    assert not (repo / "policies" / "table_iii").exists()
    assert {p: p.read_bytes() for p in (repo / "checkpoints" / "single").iterdir()} == nominal
    for m in range(12):
        assert (repo / "policies" / f"{REGIME}multi" / f"cluster_{m}.pt").is_file()
        assert (
            repo / "results" / "training_runs" / f"{REGIME}multi" / f"cluster_{m}" / "config.json"
        ).is_file()
    assert (repo / "policies" / f"{REGIME}multi" / "manifest.json").is_file()
    assert not (repo / "policies" / "multi").exists()
    now = json.loads((repo / "checkpoints" / "finished.json").read_text())
    assert now == {**finished, **{n: {"iterations": 75, "fraction": 0.25} for n in REGIME_MEMBERS}}
    assert (repo / "checkpoints" / REGIME / "single" / "model_49.pt.bsz").is_file()

    # the next call of each plan restores only its own runs; the members are not trained again
    fresh = tmp_path / "fresh"
    assert [line.split(":")[0] for line in restore(repo / "checkpoints", fresh, regime)] == [
        "finished.json",
        f"{REGIME}single",
    ]
    assert not (fresh / "single").exists()
    progress = device_progress(plan, fresh)
    assert all(progress[n] == Progress("done") for n in REGIME_MEMBERS)
    assert progress[f"{REGIME}single"].state == "started" and progress[f"{REGIME}single"].last == 49
    other = tmp_path / "other"
    assert [line.split(":")[0] for line in restore(repo / "checkpoints", other, study)] == [
        "finished.json",
        "single",
    ]

    # unpack says which plan the files are of; a wrong --plan is refused before anything changes
    assert budget_main(["unpack", str(out2), "--repo", str(repo), "--plan", "study"]) == 2
    assert budget_main(["unpack", str(out2), "--repo", str(repo), "--plan", "regime:coupled_ball"]) == 0
    # a manifest naming another plan's run is refused
    bad = json.loads((out2 / "study.json").read_text())
    bad["runs"]["single"] = bad["runs"].pop(f"{REGIME}single")
    (out2 / "study.json").write_text(json.dumps(bad))
    with pytest.raises(BudgetError, match="lists runs of another plan"):
        unpack(out2, repo)


def test_status_of_a_regime_plan_gives_its_call_and_then_its_table_iv(repo, tmp_path):
    regime = parse_plan("regime:coupled_ball")
    bench = tmp_path / "bench.json"
    bench.write_text(
        json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.0, "members": 12, "members_iteration_s": 6.0}])
    )
    store, policies = repo / "checkpoints", repo / "policies"
    text = format_status(regime.runs(0.25), store, policies, bench, 0.25, "abc1234", named=regime)
    assert text.startswith("plan regime:coupled_ball at 0.25 of the paper's budget")
    assert "PLAN=regime:coupled_ball bash scripts/gpu_train.sh abc1234 study" in text
    assert "GPU time left: 29 min" in text  # 75 x 6 s + 1300 x 1 s = 1750 s
    for m in range(12):
        fake_policy(policies / f"{REGIME}multi" / f"cluster_{m}.pt", 75)
    fake_policy(policies / f"{REGIME}single.pt", 1300)
    text = format_status(regime.runs(0.25), store, policies, bench, 0.25, "abc1234", named=regime)
    assert "every run of plan regime:coupled_ball is done" in text
    assert (
        "python evaluate.py --all-poses --regime coupled_ball --episodes 20 "
        '--method "Multi-policy with clustering=policies/regimes/coupled_ball/multi" '
        '--method "Single-policy w/o clustering information=policies/regimes/coupled_ball/single.pt"'
    ) in text


STUDENT = ["student/student", "student/student_ft", "student/student_robust", "student/single_robust"]


def test_the_student_plan_is_the_students_their_fine_tune_and_a_robust_single_policy(repo, capsys):
    plan = parse_plan("student").runs(0.25)
    assert [r.name for r in plan] == STUDENT
    assert [u for u, _ in units(plan)] == STUDENT  # each a process of its own
    assert [r.iterations for r in plan] == [75, 75, 75, 1300]  # round(300 / 4) x 3, round(5200 / 4)
    assert [r.iterations for r in parse_plan("student").runs(1.0)] == [300, 300, 300, 5200]
    assert [r.policy for r in plan] == [f"{n}.pt" for n in STUDENT]
    assert [r.ppo for r in plan] == [False, True, False, True]  # the students keep no snapshots
    assert [r.after for r in plan] == ["", "student/student", "", ""]  # the fine-tune's student
    commands = [" ".join(train_command([r], started=False)) for r in plan]
    assert commands == [
        "python train.py --distill policies/multi --iterations 75 --run-dir runs/student/student "
        "--policy-out runs/policies/student/student.pt --save-interval 10 --clustering results/clusters.json",
        # the student's scenario, env, clustering and seed: --finetune refuses them as flags
        "python train.py --finetune runs/student/student --iterations 75 --run-dir runs/student/student_ft "
        "--policy-out runs/policies/student/student_ft.pt --save-interval 10 --snapshots 0.25,0.5,0.75",
        "python train.py --distill policies/multi --randomize robust --iterations 75 --run-dir "
        "runs/student/student_robust --policy-out runs/policies/student/student_robust.pt --save-interval 10 "
        "--clustering results/clusters.json",
        "python train.py --mode single --randomize robust --iterations 1300 --run-dir "
        "runs/student/single_robust --policy-out runs/policies/student/single_robust.pt --save-interval 10 "
        "--clustering results/clusters.json --snapshots 0.25,0.5,0.75",
    ]
    # a resume: the plan's total and policy file; snapshots only for a PPO run
    assert " ".join(train_command([plan[0]], started=True)) == (
        "python train.py --resume runs/student/student --iterations 75 --save-interval 10 "
        "--policy-out runs/policies/student/student.pt"
    )
    assert " ".join(train_command([plan[1]], started=True)).endswith(
        "--policy-out runs/policies/student/student_ft.pt --snapshots 0.25,0.5,0.75"
    )
    # the stage's TRAIN_FLAGS (--graph-update by default) go to the PPO runs only
    assert (
        budget_main(["commands", "--fraction", "0.25", "--plan", "student", "--train-flags=--graph-update"])
        == 0
    )
    lines = capsys.readouterr().out.splitlines()
    flags = ["", " --graph-update", "", " --graph-update"]  # the PPO runs only
    assert lines == [
        f"{n.replace('/', '_')} {c}{f}" for n, c, f in zip(STUDENT, commands, flags, strict=True)
    ]


def test_the_fine_tune_waits_for_its_student(repo):
    plan = parse_plan("student").runs(0.25)
    new = {r.name: Progress("new") for r in plan}
    order = [name for name, _, _ in processes(plan, new)]
    assert order.index("student/student") < order.index("student/student_ft")
    started = {**new, "student/student": Progress("started", 39)}
    assert [(n, s) for n, _, s in processes(plan, started)][:2] == [
        ("student/student", True),
        ("student/student_ft", False),
    ]
    done = {**new, "student/student": Progress("done", 74)}
    assert [n for n, _, _ in processes(plan, done)] == STUDENT[1:]


def test_a_finished_student_stays_in_the_store_until_its_fine_tune_has_a_checkpoint(repo, tmp_path, capsys):
    named = parse_plan("student")
    plan = named.runs(0.25)
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps([{"worlds": 4096, "ppo_iteration_s": 1.0}]))
    store, policies = repo / "checkpoints", repo / "policies"
    text = format_status(plan, store, policies, bench, 0.25, "abc1234", named=named)
    assert text.startswith("plan student at 0.25 of the paper's budget")
    assert "GPU time left: 25 min" in text  # (75 + 75 + 75 + 1300) x 1 s = 1525 s
    assert "PLAN=student bash scripts/gpu_train.sh abc1234 study" in text
    assert "here: python -m lease.device_tree slim study:student" in text

    # the call: the student finished (policy file written), the call ended before its fine-tune began
    device, out = tmp_path / "device", tmp_path / "out"
    fake_run(device, "student/student", 75, [74], [1.0])
    fake_policy(device / "policies" / "student" / "student.pt", 75)
    manifest = save(plan, device, out, 0.25, named)
    assert manifest["plan"] == "student" and manifest["runs"]["student/student"]["state"] == "stored"
    assert [p["runs"] for p in manifest["parts"]] == [["student/student"]]
    with tarfile.open(out / "done.tgz") as tar:
        assert not [n for n in tar.getnames() if n.startswith("policies/")]
    assert unpack(out, repo) == ["student/student: stored (75 iterations)"]
    assert (store / "student" / "student" / "model_74.pt.bsz").is_file()
    assert not (store / "finished.json").exists()
    text = format_status(plan, store, policies, bench, 0.25, "abc1234", named=named)
    assert "| student/student | student of policies/multi (DAgger) | stored, unfinished | 75 / 75 |" in text
    assert (
        "- student/student: finished, kept in the store at its last checkpoint until student/student_ft"
        in text
    )
    assert "next: student/student_ft: iterations 0..74; student/student_robust" in text
    assert "its train.py command: python train.py --finetune runs/student/student " in text
    assert "GPU time left: 24 min" in text  # 1450 s

    # the next call, on a fresh machine: the student's --resume writes its policy file, then the fine-tune
    fresh = tmp_path / "fresh"
    assert restore(store, fresh, named) == ["student/student: restored at iteration 74"]
    assert (fresh / "student" / "student" / "model_74.pt").is_file()
    argv = ["commands", "--fraction", "0.25", "--plan", "student", "--runs", str(fresh)]
    assert budget_main([*argv, "--train-flags=--graph-update"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:2] == [
        "student_student python train.py --resume runs/student/student --iterations 75 --save-interval 10 "
        "--policy-out runs/policies/student/student.pt",
        "student_student_ft python train.py --finetune runs/student/student --iterations 75 --run-dir "
        "runs/student/student_ft --policy-out runs/policies/student/student_ft.pt --save-interval 10 "
        "--snapshots 0.25,0.5,0.75 --graph-update",
    ]
    # once the fine-tune has a checkpoint, the student is a finished run: its folder leaves the store
    fake_policy(fresh / "policies" / "student" / "student.pt", 75)
    fake_run(fresh, "student/student_ft", 75, [9], [1.0])
    out2 = tmp_path / "out2"
    manifest = save(plan, fresh, out2, 0.25, named)
    assert manifest["runs"]["student/student"]["state"] == "finished"
    assert [p["runs"] for p in manifest["parts"]] == [["student/student_ft"]]
    lines = unpack(out2, repo)
    assert (
        "student/student: finished (75 iterations)" in lines
        and "student/student_ft: stored (10 iterations)" in lines
    )
    assert not (store / "student" / "student").exists() and (policies / "student" / "student.pt").is_file()
    assert json.loads((store / "finished.json").read_text()) == {
        "student/student": {"iterations": 75, "fraction": 0.25}
    }
    # the study's call restores none of it
    assert restore(store, tmp_path / "study", parse_plan("study")) == [
        "finished.json: 1 finished in earlier leases"
    ]

    # every run done: its Table IV
    for name, its in zip(STUDENT, (75, 75, 75, 1300), strict=True):
        fake_policy(policies / f"{name}.pt", its)
    shutil.rmtree(store / "student")
    text = format_status(plan, store, policies, bench, 0.25, "abc1234", named=named)
    assert "every run of plan student is done" in text
    assert (
        "python evaluate.py --all-poses --out results/student --episodes 20 "
        '--method "Student (DAgger of the multi-policy)=policies/student/student.pt" '
        '--method "Student, PPO fine-tuned=policies/student/student_ft.pt" '
        '--method "Student, randomised (robust)=policies/student/student_robust.pt" '
        '--method "Single-policy w/o clustering information, randomised (robust)='
        'policies/student/single_robust.pt" --no-progress'
    ) in text


def fake_teachers(folder: Path, k: int = 2) -> None:
    """A k-member multi-policy of constant-action actors (a small network): the student's teachers."""
    import torch
    from torch import nn

    from warpfall.ppo import PolicyConfig, TrainConfig
    from warpfall.ppo.model import EmpiricalNormalization, mlp
    from warpfall.study.protocol.methods import POLICY_FORMAT

    folder.mkdir(parents=True)
    for c in range(k):
        holder = nn.Module()
        holder.obs_normalizer, holder.actor = EmpiricalNormalization(52), mlp(52, (8,), 14, "elu")
        with torch.no_grad():
            holder.actor[-1].weight.zero_()
            holder.actor[-1].bias.fill_(0.5 - c)
        data = {
            "format": POLICY_FORMAT,
            "actor_state_dict": holder.state_dict(),
            "num_obs": 52,
            "num_actions": 14,
            "config": TrainConfig(policy=PolicyConfig(hidden_dims=(8,))).to_dict(),
            "iteration": 0,
        }
        torch.save(data, folder / f"cluster_{c}.pt")
    members = {str(c): f"cluster_{c}.pt" for c in range(k)}
    (folder / "manifest.json").write_text(json.dumps({"k": k, "members": members}))


@pytest.mark.usefixtures("short_sim", "no_git")
def test_the_fine_tune_starts_on_the_next_machine_from_the_stored_student(
    clustering_file, tmp_path, monkeypatch, capsys
):
    """The plan's own commands on the CPU (8 worlds, 1 iteration a run): the student finishes in one
    call, which ends before its fine-tune; through the store, a fresh machine's `--resume` of the
    student only writes its policy file and the fine-tune starts from the restored checkpoint."""
    import dataclasses
    import importlib.util

    from warpfall import paths

    spec = importlib.util.spec_from_file_location("train", paths.ROOT / "train.py")
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    cpu = ["--device", "cpu", "--num-envs", "8", "--mini-batch-size", "48", "--iterations", "1"]
    named = parse_plan("student")
    here, device, fresh = tmp_path / "here", tmp_path / "device", tmp_path / "fresh"
    fake_teachers(here / "policies" / "multi")  # committed: the same files on every machine
    for machine in (here, device, fresh):
        (machine / "results").mkdir(parents=True)
        shutil.copy2(clustering_file, machine / "results" / "clusters.json")
        if machine != here:
            shutil.copytree(here / "policies" / "multi", machine / "policies" / "multi")
    plan = [
        dataclasses.replace(r, iterations=1) for r in named.runs(0.25, here / "results" / "clusters.json")
    ]
    student, finetune = plan[:2]

    def run(argv: list[str]) -> str:
        code = train.main([*argv[2:], *cpu])
        out = capsys.readouterr()
        assert code == 0, out.out + out.err
        return out.out + out.err

    monkeypatch.chdir(device)
    run(train_command([student], started=False))
    assert Path("runs/policies/student/student.pt").is_file()
    save(plan, Path("runs"), tmp_path / "out", 0.25, named)  # the call ends before the fine-tune
    unpack(tmp_path / "out", here)
    assert (here / "checkpoints" / "student" / "student" / "model_0.pt.bsz").is_file()

    monkeypatch.chdir(fresh)  # the next lease: a fresh machine
    restore(here / "checkpoints", Path("runs"), named)
    progress = device_progress(plan, Path("runs"))
    assert (progress[student.name].state, progress[student.name].last) == ("started", 0)
    todo = processes(plan, progress)
    assert [(n, s) for n, _, s in todo[:2]] == [(student.name, True), (finetune.name, False)]
    out = run(train_command([student], started=True))
    assert "has finished its 1 iterations" in out and Path("runs/policies/student/student.pt").is_file()
    out = run(train_command([finetune], started=False))
    assert "starting from the student runs/student/student/model_0.pt" in out
    config = json.loads(Path("runs/student/student_ft/config.json").read_text())
    assert config["finetune"]["run_dir"] == "runs/student/student"
    manifest = save(plan, Path("runs"), tmp_path / "out2", 0.25, named)
    assert {n: manifest["runs"][n]["state"] for n in (student.name, finetune.name)} == {
        student.name: "finished",
        finetune.name: "finished",
    }
    unpack(tmp_path / "out2", here)
    assert not (here / "checkpoints" / "student" / "student").exists()
    assert (here / "policies" / "student" / "student_ft.pt").is_file()
